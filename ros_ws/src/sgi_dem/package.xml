<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sgi_dem</name>
  <version>0.1.0</version>
  <description>Quasi-2D DEM of the SGI scene: engine, scene, bed, intruder, bladder, the engine-level trial, calibration and the LAMMPS cross-check scene. Imports nothing of the workspace but sgi_common.</description>
  <maintainer email="sgi-lab@example.org">SGI lab</maintainer>
  <license>Apache-2.0</license>

  <depend>sgi_common</depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
