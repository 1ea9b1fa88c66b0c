<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flex_instrument_sim</name>
  <version>0.1.0</version>
  <description>
    Virtual plant of a flexible endoscopic surgical instrument sliding in an endoscope's access
    channel (Khatait et al., IMECE 2011): SPACAR planar beams in a rigid tube of lines, arcs and
    Bezier curves, three-region nodal contact, Coulomb and Stribeck friction.
  </description>
  <maintainer email="maintainers@users.noreply.flexinstrumentsim.example">flex_instrument_sim maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <!-- mcap (the Python reader/writer) has no rosdep key: it comes from PyPI (setup.py) -->
  <!-- nor has ruckig's Python module (ros-jazzy-ruckig is the C++ library): PyPI (setup.py) -->
  <!-- dask[distributed] (sweeps, the paper study) comes from PyPI too (setup.py) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
