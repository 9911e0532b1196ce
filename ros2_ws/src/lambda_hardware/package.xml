<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lambda_hardware</name>
  <version>0.1.0</version>
  <description>ROS-free hardware side: the RobotDriver interface, the simulated robot behind it, command supervision (hold, saturation, watchdog) and loop monitoring.</description>
  <maintainer email="maintainers@lambda-robot.example.org">Lambda robot maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>lambda_dynamics</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
