<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gait_bringup</name>
  <version>0.1.0</version>
  <description>Launch file and YAML parameters for the gait node graph.</description>
  <maintainer email="gait-mpc@example.org">gait-mpc team</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>gait_contract</exec_depend>
  <exec_depend>gait_mocap</exec_depend>
  <exec_depend>gait_reference</exec_depend>
  <exec_depend>gait_mpc</exec_depend>
  <exec_depend>gait_plant</exec_depend>
  <exec_depend>gait_record</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
