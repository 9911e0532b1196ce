"""Controller and trajectory nodes: thin ROS wrappers of lambda_control."""
