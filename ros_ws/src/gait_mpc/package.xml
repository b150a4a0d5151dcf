<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gait_mpc</name>
  <version>0.1.0</version>
  <description>End-point nonlinear MPC (CasADi) standing in for the central nervous system, and its node.</description>
  <maintainer email="gait-mpc@example.org">gait-mpc team</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>gait_contract</exec_depend>
  <exec_depend>gait_model</exec_depend>
  <exec_depend>gait_reference</exec_depend>
  <exec_depend>gait_plant</exec_depend>
  <exec_depend>gait_mocap</exec_depend>
  <exec_depend>gait_ros</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
