<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sgi_sim</name>
  <version>0.1.0</version>
  <description>The simulated intruder: plant, sim clock, IMU model, the node that takes the real intruder's place, the simulated graph trial and sim campaigns.</description>
  <maintainer email="sgi-lab@example.org">SGI lab</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>sgi_bridge</depend>
  <depend>sgi_common</depend>
  <depend>sgi_dem</depend>
  <depend>sgi_control</depend>
  <depend>sgi_release</depend>
  <depend>ament_index_python</depend>
  <depend>builtin_interfaces</depend>
  <depend>rcl_interfaces</depend>
  <depend>sensor_msgs</depend>
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>rosgraph_msgs</depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <!-- From PyPI (no rosdep key; requirements.txt pins it): lammps (benchmark and tests only) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
