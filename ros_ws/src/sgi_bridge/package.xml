<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sgi_bridge</name>
  <version>0.1.0</version>
  <description>Bridge between the smart granular intruder ESP32 (HTTP telemetry, pump) and ROS 2; firmware client and device emulators.</description>
  <maintainer email="sgi-lab@example.org">SGI lab</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>sgi_common</depend>
  <depend>ament_index_python</depend>
  <depend>builtin_interfaces</depend>
  <depend>rcl_interfaces</depend>
  <depend>sensor_msgs</depend>
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>diagnostic_msgs</depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-requests</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
