<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lambda_recording</name>
  <version>0.1.0</version>
  <description>Recorder and player of MCAP files in the rosbag2 layout, and the analysis of recorded runs.</description>
  <maintainer email="maintainers@lambda-robot.example.org">Lambda robot maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>lambda_msgs</exec_depend>
  <exec_depend>lambda_common</exec_depend>
  <exec_depend>lambda_control</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the analysis's tables; pyarrow (Parquet) from pip: requirements.txt -->
  <exec_depend>python3-pandas</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
