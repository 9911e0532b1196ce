"""Which processes and nodes make up each deployment of the stack: one table that the experiment
runner, the tests and the bench read (ROS-free).

Every deployment runs the same robot behind the same topics; they differ in where the control
loop runs. Beside the robot's processes, every run has the recorder and the trajectory node.
"""
from __future__ import annotations

from dataclasses import dataclass

#: process name -> (package, executable) of ``ros2 run``
EXECUTABLES = {
    'control_loop': ('lambda_control_loop', 'control_loop'),
    'simulator': ('lambda_robot_sim', 'simulator'),
    'controller': ('lambda_controller', 'controller'),
    'simulator+controller': ('lambda_bringup', 'composed'),
    'trajectory': ('lambda_controller', 'trajectory'),
    'recorder': ('lambda_recording', 'record'),
    'live_view': ('lambda_bringup', 'live_view'),
}


@dataclass(frozen=True)
class Deployment:
    """name; description; managed: (node, process) of every managed node in activation order
    (the robot before its controller); controller_over_topics: the controller reads the robot's
    state over topics (False: in the robot's own loop thread)."""

    name: str
    description: str
    managed: tuple[tuple[str, str], ...]
    controller_over_topics: bool

    @property
    def processes(self) -> tuple[str, ...]:
        """The processes that run the robot and its controller, in start order."""
        return tuple(dict.fromkeys(process for _, process in self.managed))

    @property
    def controller_process(self) -> str:
        """The process of the controller (the last managed node): stopped first, so that it
        brings the robot to rest while the robot and the recorder still run."""
        return self.managed[-1][1]


DEPLOYMENTS = {d.name: d for d in (
    Deployment('loop', 'driver, observer and law in one real-time thread (the default)',
               (('control_loop', 'control_loop'),), False),
    Deployment('separate', 'simulator and controller as two processes over topics',
               (('simulator', 'simulator'), ('controller', 'controller')), True),
    Deployment('composed', 'simulator and controller nodes in one process, one executor',
               (('simulator', 'simulator+controller'),
                ('controller', 'simulator+controller')), True),
)}
DEFAULT_DEPLOYMENT = 'loop'
