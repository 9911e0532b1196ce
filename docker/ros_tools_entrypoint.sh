#!/bin/bash
# The ros_tools image: ROS 2 Jazzy and the stack's messages, then the given command
# (ros2 topic/bag/..., rviz2).
set -e
source /opt/ros/jazzy/setup.bash
source /ws/install/setup.bash
exec "$@"
