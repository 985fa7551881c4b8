<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sgi_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the SGI lab and sim graphs: launch files, the sgi_lab supervisor, the optional Foxglove live view.</description>
  <maintainer email="sgi-lab@example.org">SGI lab</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>sgi_common</depend>
  <depend>sensor_msgs</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <!-- The nodes the launch files start, and ros2 launch itself (apt: ros-jazzy-ros2launch) -->
  <exec_depend>sgi_bridge</exec_depend>
  <exec_depend>sgi_control</exec_depend>
  <exec_depend>sgi_recording</exec_depend>
  <exec_depend>sgi_release</exec_depend>
  <exec_depend>sgi_sim</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <!-- From PyPI, optional (no rosdep key; requirements-lab.txt installs it): foxglove-sdk -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
