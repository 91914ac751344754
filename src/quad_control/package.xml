<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>quad_control</name>
  <version>0.1.0</version>
  <description>
    Attitude and altitude references, the BSTC, BSMC and PID controllers for a quadrotor,
    metrics and the bag analysis CLI, as thin rclpy nodes around a numpy/numba core.
  </description>
  <maintainer email="maintainers@quad-bstc.org">Quad BSTC maintainers</maintainer>
  <license>Apache-2.0</license>

  <depend>quad_interfaces</depend>
  <exec_depend>quad_common</exec_depend>
  <!-- The controller, reference and recorder nodes and the analysis never import quad_sim
       (test/core/test_import_structure.py, test/ros/test_without_quad_sim.py); the
       in-process runner and the drivers on it (study, robustness, sweep, tuning, composed,
       experiments) build the plant. QUAD_CONTROLLER_ONLY=1 at build/rosdep time leaves the
       simulator out, e.g. on a vehicle. -->
  <exec_depend condition="$QUAD_CONTROLLER_ONLY != 1">quad_sim</exec_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Not declared, no rosdep key exists (rosdistro rosdep/python.yaml): dask and distributed
       (the dask backend of quad_control.parallel only, imported lazily). pip installs them from
       requirements/python.txt; docs/deployment.md, Packages. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
