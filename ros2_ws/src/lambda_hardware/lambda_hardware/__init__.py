"""The robot's side of the loop, ROS-free: the ``RobotDriver`` interface and the simulated robot
behind it (``driver``), command supervision with hold, saturation and watchdog (``supervisor``)
and the loop's timing statistics (``loop_monitor``)."""
