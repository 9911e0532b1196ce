"""The package's executables (setup.py's console scripts), with signals taken from the first
moment (lambda_common.early)."""
from lambda_common.early import guarded

simulator = guarded('lambda_robot_sim.simulator_node')
