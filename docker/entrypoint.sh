#!/bin/bash
# Sources ROS 2 and the workspace, then runs the given command (normally `ros2 run ...`).
set -e
source /opt/ros/jazzy/setup.bash
source /ws/install/setup.bash
exec "$@"
