<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sgi_analysis</name>
  <version>0.1.0</version>
  <description>ROS-free analysis of recorded SGI trials: metrics, campaign aggregates, figures, the report and what-if replays of the controller rule.</description>
  <maintainer email="sgi-lab@example.org">SGI lab</maintainer>
  <license>Apache-2.0</license>

  <depend>sgi_common</depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- python3-zstandard and python3-lz4: keys of ../../rosdep.yaml (rosdistro has none) -->
  <exec_depend>python3-zstandard</exec_depend>
  <!-- mcap reads lz4-compressed chunks with it -->
  <exec_depend>python3-lz4</exec_depend>
  <!-- From PyPI (no rosdep key; requirements-lab.txt installs them): mcap, mcap-ros2-support -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
