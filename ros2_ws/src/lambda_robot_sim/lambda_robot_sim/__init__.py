"""The simulator node: the simulated robot of lambda_hardware over ROS (the hardware stand-in)."""
