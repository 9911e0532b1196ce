"""Offline studies on the models, without ROS transport: the controller comparison and the
model report."""
