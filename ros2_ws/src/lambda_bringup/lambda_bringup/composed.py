"""`ros2 run lambda_bringup composed`: simulator and controller in one process, one executor.

ROS 2's composition for this stack: the two nodes of the 1 kHz loop share one process and one
executor thread, so a state sample reaches the controller and its command reaches the simulator
without crossing a process boundary or waiting for the other process to be scheduled. Parameters
as for the separate executables (one parameter file with `simulator:` and `controller:`
sections; per-node overrides as `-p simulator:watchdog_timeout:=0.01`); the simulator's executor and
process options (cpu_affinity, nice, gc_mode) apply to the process.
"""
from __future__ import annotations

from lambda_common.process import run_node
from lambda_controller.controller_node import ControllerNode
from lambda_robot_sim.simulator_node import SimulatorNode


def main(argv=None) -> int:
    return run_node([SimulatorNode, ControllerNode], argv)


if __name__ == '__main__':
    raise SystemExit(main())
