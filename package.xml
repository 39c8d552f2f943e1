<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>orientation_planner</name>
  <version>0.1.0</version>
  <description>
    Smooth pose trajectories through timed waypoints: position paths (line, arc, helix,
    spline) plus orientation by cubic-spline interpolation of Euler parameters (Hoang, Hai,
    Phong, JST 35(2), 2025), served at a fixed rate and recorded to MCAP.
  </description>
  <maintainer email="dev@orientation-planner.invalid">orientation_planner developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every module the package imports at run time, by its rosdep key (test_package.py). -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <!-- No rosdep key: mcap (the PyPI package mcap, which brings lz4 with it) has none in
       rosdep's python.yaml; install it with pip: requirements.txt pins it. -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>rosgraph_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
