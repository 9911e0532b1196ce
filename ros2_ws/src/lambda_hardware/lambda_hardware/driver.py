"""The robot behind one interface: the simulated plant (a real robot's driver would implement the
same methods). ROS-free."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import RobotParameters
from lambda_dynamics.simulation import FixedStepIntegrator, PlantFault


@dataclass
class RobotSample:
    """One consistent sample (SI units; see lambda_msgs/RobotState)."""

    time: float
    q: np.ndarray            # [s1, s2, beta1, beta2, elastic...]
    qd: np.ndarray
    tip: np.ndarray
    tip_velocity: np.ndarray
    applied_force: tuple


class RobotDriver(Protocol):
    elastic_arm: np.ndarray

    def sample(self) -> RobotSample: ...
    def step(self, force, period: float) -> RobotSample: ...
    def reset(self, sled_position=None) -> RobotSample: ...


class SimulatedRobot:
    """The plant model integrated at its fixed step; ``step`` advances one control period."""

    def __init__(self, params: RobotParameters, config: str = 'plant'):
        self.model = LambdaModel(params, config)
        self.integrator = FixedStepIntegrator(self.model)
        self.elastic_arm = self.model.elastic_arm()
        self._force = (0.0, 0.0)
        self._arm_lines = None

    def sample(self) -> RobotSample:
        m, it = self.model, self.integrator
        tip, tip_velocity = m.tip_state(it.q, it.qd)
        return RobotSample(time=it.time, q=it.q, qd=it.qd, tip=tip, tip_velocity=tip_velocity,
                           applied_force=self._force)

    def step(self, force, period: float) -> RobotSample:
        """Advance by ``period`` with ``force`` held; raises PlantFault on numerical failure."""
        self.integrator.advance(force, period)
        self._force = (float(force[0]), float(force[1]))
        return self.sample()

    def reset(self, sled_position=None) -> RobotSample:
        """Rest at home or at the given sled positions (undeformed; no input, no gravity
        deflection solved here). Raises ValueError if the loop cannot close there."""
        q_i = np.zeros(self.model.n_independent)
        q_i[:2] = self.model.params.home if sled_position is None else sled_position
        lo, hi = self.model.params.travel
        if not all(lo <= s <= hi for s in q_i[:2]):
            raise ValueError(f'sled positions {list(q_i[:2])} outside the rail travel [{lo}, {hi}]')
        self.integrator.reset(q_i)
        self._force = (0.0, 0.0)
        return self.sample()

    def deformed_arms(self, q, points: int = 12) -> list[np.ndarray]:
        """Deformed centre lines of both arms, each (points, 2), for visualization."""
        if self._arm_lines is None or self._arm_lines[0] != points:
            # the modal interpolation at fixed points is constant: built once (1.5 ms)
            lines = []
            for arm, i_s, i_b, sl in ((self.model.arm1, 0, 2, self.model.eta1),
                                      (self.model.arm2, 1, 3, self.model.eta2)):
                x = np.linspace(0.0, arm.length, points)
                n_u, n_w = arm.fe.interpolation(x)
                lines.append((i_s, i_b, sl, x, n_u @ arm.shapes, n_w @ arm.shapes))
            self._arm_lines = (points, lines)
        out = []
        for i_s, i_b, sl, x, shape_u, shape_w in self._arm_lines[1]:
            u = x + shape_u @ q[sl]
            w = shape_w @ q[sl]
            c, s = np.cos(q[i_b]), np.sin(q[i_b])
            out.append(np.column_stack([q[i_s] + c * u - s * w, s * u + c * w]))
        return out

__all__ = ['RobotDriver', 'RobotSample', 'SimulatedRobot', 'PlantFault']
