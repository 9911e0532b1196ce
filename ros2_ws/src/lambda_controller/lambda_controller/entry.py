"""The package's executables (setup.py's console scripts), with signals taken from the first
moment (lambda_common.early)."""
from lambda_common.early import guarded

controller = guarded('lambda_controller.controller_node')
trajectory = guarded('lambda_controller.trajectory_node')
