<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mtd_bringup</name>
  <version>0.1.0</version>
  <description>The mtd command line: sim, experiments, launch, replay, report, bandwidth.</description>
  <maintainer email="maintainers@mtd-project.org">mtd maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>mtd_core</exec_depend>
  <exec_depend>mtd_interfaces</exec_depend>
  <exec_depend>mtd_world</exec_depend>
  <exec_depend>mtd_sensor_agent</exec_depend>
  <exec_depend>mtd_evaluator</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
