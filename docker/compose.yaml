# One service per node on a shared network (DDS discovery between containers on that network).
# Untested here (no Docker engine on the development machines): a mirror of the README's steps.
x-node: &node
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: lambda-robot:latest
  environment:
    ROS_DOMAIN_ID: "42"
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
  networks: [ros]
  volumes:
    - ../results:/ws/results

services:
  simulator:
    <<: *node
    command: ["ros2", "run", "lambda_robot_sim", "simulator", "--ros-args", "--params-file",
              "/ws/install/lambda_bringup/share/lambda_bringup/config/lambda.yaml"]
  controller:
    <<: *node
    command: ["ros2", "run", "lambda_controller", "controller", "--ros-args", "--params-file",
              "/ws/install/lambda_bringup/share/lambda_bringup/config/lambda.yaml"]
  trajectory:
    <<: *node
    command: ["ros2", "run", "lambda_controller", "trajectory", "--ros-args", "--params-file",
              "/ws/install/lambda_bringup/share/lambda_bringup/config/lambda.yaml"]
  recorder:
    <<: *node
    command: ["ros2", "run", "lambda_recording", "record", "--ros-args", "--params-file",
              "/ws/install/lambda_bringup/share/lambda_bringup/config/lambda.yaml",
              "-p", "output:=/ws/results/container_run.mcap"]

networks:
  ros: {}
