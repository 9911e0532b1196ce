<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lambda_control_loop</name>
  <version>0.1.0</version>
  <description>The in-process control loop node: robot driver, estimator and control law in one real-time thread, ROS at the edges (like ros2_control).</description>
  <maintainer email="maintainers@lambda-robot.example.org">Lambda robot maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>lambda_common</exec_depend>
  <exec_depend>lambda_control</exec_depend>
  <exec_depend>lambda_dynamics</exec_depend>
  <exec_depend>lambda_hardware</exec_depend>
  <exec_depend>lambda_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
