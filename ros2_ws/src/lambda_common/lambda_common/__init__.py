"""What every node and tool of the lambda robot stack shares at run time (needs rclpy).

``topics``: topic, service and action names and their QoS; ``node``: the node base class and
declared parameters; ``process``: executors, process options and the common main();
``stamps``: ROS time stamps <-> seconds.
"""
