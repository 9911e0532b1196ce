# The stack's nodes, one service each, on one network, and the real ROS 2 tools beside them
# (README, "Container"). Every container has the same ROS_DOMAIN_ID; the discovery range is
# SUBNET: each container is a host of its own on the network (tools/env.sh's default,
# LOCALHOST, would keep them apart).
#   docker compose -f docker/compose.yaml up simulator controller trajectory recorder
#   docker compose -f docker/compose.yaml run --rm ros_tools ros2 topic list
x-ros: &ros
  environment:
    ROS_DOMAIN_ID: "42"
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
  networks: [ros]
x-node: &node
  <<: *ros
  build:
    context: ..
    dockerfile: docker/Dockerfile
    target: stack
  image: lambda-robot:latest
  volumes:
    - ../results:/lambda/results

services:
  simulator:
    <<: *node
    command: ["ros2", "run", "lambda_robot_sim", "simulator", "--ros-args", "--params-file",
              "/lambda/ros2_ws/install/lambda_bringup/share/lambda_bringup/config/lambda.yaml"]
  controller:
    <<: *node
    command: ["ros2", "run", "lambda_controller", "controller", "--ros-args", "--params-file",
              "/lambda/ros2_ws/install/lambda_bringup/share/lambda_bringup/config/lambda.yaml"]
  trajectory:
    <<: *node
    command: ["ros2", "run", "lambda_controller", "trajectory", "--ros-args", "--params-file",
              "/lambda/ros2_ws/install/lambda_bringup/share/lambda_bringup/config/lambda.yaml"]
  recorder:
    <<: *node
    command: ["ros2", "run", "lambda_recording", "record", "--ros-args", "--params-file",
              "/lambda/ros2_ws/install/lambda_bringup/share/lambda_bringup/config/lambda.yaml",
              "-p", "output:=/lambda/results/container_run.mcap"]
  # the real ros2 CLI, rosbag2 and rviz2 (official ros:jazzy image, the stack's messages built);
  # started on demand: `docker compose run --rm ros_tools ros2 ...`
  ros_tools:
    <<: *ros
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: ros_tools
    image: lambda-robot-ros-tools:latest
    profiles: [tools]
    volumes:
      - ../results:/results
      - /tmp/.X11-unix:/tmp/.X11-unix     # rviz2 on the host's X display
    command: ["bash"]

networks:
  ros: {}
