"""The in-process control loop node (the default deployment)."""
