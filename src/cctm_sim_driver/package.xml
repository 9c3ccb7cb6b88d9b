<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cctm_sim_driver</name>
  <version>0.1.0</version>
  <description>Simulated hardware for the cctm continuum arm: pressure regulator and fiducial camera simulators, and a bringup that starts them with the model nodes.</description>
  <maintainer email="maintainers@users.noreply.github.com">cctm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>cctm_model</exec_depend>
  <exec_depend>cctm_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
