"""The robot behind one interface: the simulated plant (a real robot's driver would implement the
same methods). ROS-free.

A driver offers two views of the robot: ``measure()``, what its sensors report (the only input
of the controllers), and ``sample()``, the true state (ground truth: for evaluation, recording
and the oracle estimator of research comparisons; a real robot has it only through an external
measurement).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from lambda_dynamics.exact_plant import ExactPlant
from lambda_dynamics.fe_beam import THETA
from lambda_dynamics.model import LambdaModel, LoopClosureError
from lambda_dynamics.parameters import RobotParameters
from lambda_dynamics.simulation import FixedStepIntegrator, PlantFault

from .sensors import SensorLayout, SensorModel, SensorReading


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
    """What the simulator node (and a real robot's driver) offers: the newest sensor reading
    and true sample, one period of motion under a force command, a reset, and the arms' shape
    for visualization."""

    elastic_arm: np.ndarray          # arm (1 or 2) of each elastic coordinate, in q order
    shape_model: LambdaModel         # whose shape functions the elastic coordinates refer to
    sensor_layout: SensorLayout      # the sensors measure() reports
    description: str                 # one line for the log

    def measure(self) -> SensorReading: ...
    def sample(self) -> RobotSample: ...
    def step(self, force, period: float) -> RobotSample: ...
    def reset(self, sled_position=None) -> RobotSample: ...
    def deformed_arms(self, points: int = 12) -> list[np.ndarray]: ...
    def close(self) -> None: ...


PLANT_MODELS = ('exact', 'ffrf')


def simulated_robot(params: RobotParameters, plant_model: str = 'exact') -> RobotDriver:
    """The simulated robot with the given plant: 'exact' (geometrically exact beams, drives,
    friction: the hardware stand-in) or 'ffrf' (the floating-frame plant configuration, fast).
    The exact plant keeps its Newton Jacobian across periods in real time too: a period that
    updates it costs about 250 us more, which fits the period, and the others half as much as
    recomputing it every period (docs/realtime.md)."""
    if plant_model == 'exact':
        return ExactRobot(params)
    if plant_model == 'ffrf':
        return SimulatedRobot(params)
    raise ValueError(f"unknown plant model '{plant_model}' (known: {', '.join(PLANT_MODELS)})")


def check_limit_switches(params: RobotParameters, sled_position, time: float) -> None:
    """The rail's limit switches: a sled beyond the travel stops the robot (PlantFault), as a
    real rail's switches cut the drives before its end stops; the state stays where they
    tripped."""
    lo, hi = params.travel
    for k in (0, 1):
        s = float(sled_position[k])
        if not lo <= s <= hi:
            raise PlantFault(f'limit switch: sled {k + 1} at {s:.4f} m left the rail travel '
                             f'[{lo}, {hi}] m at t = {time:.3f} s')


def _check_travel(params: RobotParameters, sled_position) -> tuple:
    s = tuple(params.home) if sled_position is None else tuple(float(v) for v in sled_position)
    lo, hi = params.travel
    if len(s) != 2 or not all(lo <= v <= hi for v in s):
        raise ValueError(f'sled positions {list(s)} outside the rail travel [{lo}, {hi}]')
    return s


class SimulatedRobot:
    """The ffrf plant model integrated at its fixed step; ``step`` advances one period."""

    def __init__(self, params: RobotParameters, config: str = 'plant'):
        self.model = self.shape_model = LambdaModel(params, config)
        self.integrator = FixedStepIntegrator(self.model)
        self.elastic_arm = self.model.elastic_arm()
        self.description = f'ffrf plant, {self.model.n} coordinates'
        self._force = (0.0, 0.0)
        self._arm_lines = None
        m = self.model
        self.sensor_layout = layout = SensorLayout.from_parameters(params)
        self.sensors = SensorModel(layout, params.control_period, params.gravity)
        self._strain_map = layout.strain_matrix(m)          # (G, n - 4)
        self._tip_slope = m.arm1.shapes[m.arm1.fe.dof(m.arm1.length, THETA)]   # (n1,)
        self._sense(reset=True)

    def _sense(self, reset: bool = False) -> None:
        """The sample and the sensor reading of the integrator's state (once per step: both
        are read every period)."""
        q, it = self.integrator.q, self.integrator
        strain = self._strain_map @ q[4:]
        if reset:
            self.sensors.reset(strain)
        tip, tip_velocity = self.model.tip_state(q, it.qd)
        self._sample = RobotSample(time=it.time, q=q, qd=it.qd, tip=tip,
                                   tip_velocity=tip_velocity, applied_force=self._force)
        self._reading = self.sensors.sample(
            it.time, q[:2], strain, self._force, tip_velocity,
            float(q[2] + self._tip_slope @ q[self.model.eta1]))

    def measure(self) -> SensorReading:
        return self._reading

    def sample(self) -> RobotSample:
        return self._sample

    def step(self, force, period: float) -> RobotSample:
        """Advance by ``period`` with ``force`` held; raises PlantFault on numerical failure or
        when a sled leaves the rail travel."""
        self.integrator.advance(force, period)
        self._force = (float(force[0]), float(force[1]))
        self._sense()
        check_limit_switches(self.model.params, self._sample.q, self._sample.time)
        return self._sample

    def reset(self, sled_position=None) -> RobotSample:
        """Rest at home or at the given sled positions (undeformed; no input, no gravity
        deflection solved here). Raises ValueError if the loop cannot close there."""
        q_i = np.zeros(self.model.n_independent)
        q_i[:2] = _check_travel(self.model.params, sled_position)
        self.integrator.reset(q_i)
        self._force = (0.0, 0.0)
        self._sense(reset=True)
        return self._sample

    def deformed_arms(self, points: int = 12) -> list[np.ndarray]:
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
        q = self.integrator.q
        out = []
        for i_s, i_b, sl, x, shape_u, shape_w in self._arm_lines[1]:
            u = x + shape_u @ q[sl]
            w = shape_w @ q[sl]
            c, s = np.cos(q[i_b]), np.sin(q[i_b])
            out.append(np.column_stack([q[i_s] + c * u - s * w, s * u + c * w]))
        return out

    def close(self) -> None:
        """Nothing to release."""


class ExactRobot:
    """The geometrically exact plant (``lambda_dynamics.exact_plant``) with its drives and
    friction; the sample's elastic coordinates are its deflection on the ffrf plant's shapes."""

    def __init__(self, params: RobotParameters, keep_jacobian: bool = True):
        self.sensor_layout = layout = SensorLayout.from_parameters(params)
        # the plant reports the gauges' curvature with every state, in the layout's order
        self.plant = ExactPlant(params, keep_jacobian=keep_jacobian,
                                curvature_points=zip(layout.gauge_arm, layout.gauge_x))
        self.shape_model = self.plant.reference
        self.elastic_arm = self.plant.elastic_arm
        self.description = (f'exact plant, {self.plant.n1} + {self.plant.n2} beam elements, '
                            f"drives {'on' if self.plant.drives else 'off'}, friction "
                            f"{'on' if self.plant.friction else 'off'}")
        self.sensors = SensorModel(layout, params.control_period, params.gravity)
        self._read()
        self._sense(reset=True)

    def _sense(self, reset: bool = False) -> None:
        strain = self.sensor_layout.half_thickness * self._curvature
        if reset:
            self.sensors.reset(strain)
        s = self._sample
        tip_angle = self.plant.tip_angle() if self.sensor_layout.accelerometer else 0.0
        self._reading = self.sensors.sample(s.time, s.q[:2], strain, s.applied_force,
                                            s.tip_velocity, tip_angle)

    def measure(self) -> SensorReading:
        return self._reading

    def _read(self) -> None:
        """The plant's state into the sample and the gauges' curvature (1/m)."""
        s = self.plant.state()
        self._sample = RobotSample(time=s.time, q=s.q, qd=s.qd, tip=s.tip,
                                   tip_velocity=s.tip_velocity, applied_force=s.applied_force)
        self._curvature = s.curvature

    def sample(self) -> RobotSample:
        return self._sample

    def step(self, force, period: float) -> RobotSample:
        """Advance by ``period`` with the force command held at the drives; PlantFault when the
        solver fails or a sled leaves the rail travel."""
        self.plant.advance(force, period)
        self._read()
        self._sense()
        check_limit_switches(self.plant.params, self._sample.q, self._sample.time)
        return self._sample

    def reset(self, sled_position=None) -> RobotSample:
        s = _check_travel(self.plant.params, sled_position)
        try:
            self.plant.reset(s)
        except LoopClosureError as error:
            raise ValueError(str(error)) from None
        self._read()
        self._sense(reset=True)
        return self._sample

    def deformed_arms(self, points: int = 12) -> list[np.ndarray]:
        return self.plant.centerlines(points)

    def close(self) -> None:
        self.plant.close()


__all__ = ['PLANT_MODELS', 'ExactRobot', 'PlantFault', 'RobotDriver', 'RobotSample',
           'SensorReading', 'SimulatedRobot', 'check_limit_switches', 'simulated_robot']
