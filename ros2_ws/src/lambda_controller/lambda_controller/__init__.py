"""Feedforward by model inversion, control laws (ROS-free) and the controller/trajectory nodes."""
