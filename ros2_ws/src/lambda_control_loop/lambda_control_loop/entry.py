"""The package's executables (setup.py's console scripts), with signals taken from the first
moment (lambda_common.early)."""
from lambda_common.early import guarded

control_loop = guarded('lambda_control_loop.control_loop_node')
