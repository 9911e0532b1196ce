"""Offline closed loop: simulated robot, reduced-model controller, no ROS transport, deterministic.

The robot (the simulator's driver: the exact or the ffrf plant) is stepped period by period;
the controller samples it through the modal projection onto the reduced coordinates, and the
command computed from sample k acts from step k + delay on (zero-order hold), as over ROS.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from lambda_dynamics.linear_analysis import modal_projection
from lambda_dynamics.model import LambdaModel
from lambda_hardware.driver import RobotDriver

from .control_laws import ControlLaw
from .inversion import FeedforwardTrajectory
from .metrics import run_metrics
from .reference import ReferenceBuffer


@dataclass(frozen=True)
class MeasurementNoise:
    """Standard deviations of white measurement noise on the reduced state (SI units)."""

    sled_position: float = 0.0
    sled_velocity: float = 0.0
    elastic_position: float = 0.0
    elastic_velocity: float = 0.0
    seed: int = 0


@dataclass
class ClosedLoopRun:
    """Time series of one run (arrays over samples) and its metrics."""

    law: str
    path: str
    t: np.ndarray
    tip: np.ndarray
    tip_desired: np.ndarray
    deflection: np.ndarray
    deflection_desired: np.ndarray
    force: np.ndarray
    force_ff: np.ndarray
    saturated: np.ndarray
    elastic: np.ndarray             # measured reduced elastic coordinate(s)
    elastic_desired: np.ndarray
    phase: np.ndarray
    fallbacks: int
    compute_time_us: np.ndarray
    metrics: dict = field(default_factory=dict)


def run_closed_loop(robot: RobotDriver, reduced: LambdaModel, law: ControlLaw,
                    traj: FeedforwardTrajectory, noise: MeasurementNoise | None = None,
                    path_name: str = '') -> ClosedLoopRun:
    """Run ``law`` on the simulated ``robot`` (any RobotDriver: the exact or the ffrf plant)
    along ``traj`` over the whole horizon, at the robot's control period and command delay
    (robot.yaml, control:); the feedforward terms are taken ``feedforward_lead`` ahead, the
    middle of the interval the command acts on. The robot starts at rest at the trajectory's
    first sled positions.
    """
    params = robot.shape_model.params
    period, delay_samples = params.control_period, params.command_delay_samples
    lead = params.feedforward_lead
    P = modal_projection(robot.shape_model, reduced)
    n_r = reduced.n_independent
    robot.reset(traj.q_i[0, :2])
    refs = ReferenceBuffer.from_trajectory(traj)
    rng = np.random.default_rng(noise.seed) if noise else None
    sigma = None
    if noise:
        sigma = np.array([noise.sled_position] * 2 + [noise.elastic_position] * (n_r - 2)
                         + [noise.sled_velocity] * 2 + [noise.elastic_velocity] * (n_r - 2))
    N = len(traj)
    out = {k: np.zeros((N, 2)) for k in ('tip', 'force', 'force_ff')}
    saturated = np.zeros(N, dtype=bool)
    elastic = np.zeros((N, n_r - 2))
    compute = np.zeros(N)
    poses = np.zeros((N, 4))           # [s1, s2, beta1, beta2] of the robot
    pending = [tuple(traj.force[0])] * delay_samples
    fallbacks = 0
    for k in range(N):
        s = robot.sample()
        poses[k] = s.q[:4]
        out['tip'][k] = s.tip
        q_r = np.concatenate([s.q[:2], P @ s.q[4:]])
        qd_r = np.concatenate([s.qd[:2], P @ s.qd[4:]])
        if rng is not None:
            x = np.concatenate([q_r, qd_r]) + sigma * rng.standard_normal(2 * n_r)
            q_r, qd_r = x[:n_r], x[n_r:]
        elastic[k] = q_r[2:]
        ref, _ = refs.at(traj.t[k], lead)
        t0 = time.perf_counter()
        cmd = law.compute(q_r, qd_r, ref)
        compute[k] = (time.perf_counter() - t0) * 1e6
        fallbacks += bool(cmd.fallback_reason)
        pending.append(cmd.force)
        applied = pending.pop(0)
        out['force'][k] = applied
        out['force_ff'][k] = traj.force[k]
        saturated[k] = cmd.saturated
        if k < N - 1:
            robot.step(applied, period)
    pose_d = np.column_stack([traj.q_i[:, :2], traj.beta])
    run = ClosedLoopRun(law=law.name, path=path_name, t=traj.t, tip=out['tip'],
                        tip_desired=traj.tip,
                        deflection=out['tip'] - reduced.rigid_tip_position(poses),
                        deflection_desired=traj.tip - reduced.rigid_tip_position(pose_d),
                        force=out['force'],
                        force_ff=out['force_ff'], saturated=saturated, elastic=elastic,
                        elastic_desired=traj.q_i[:, 2:], phase=traj.phase, fallbacks=fallbacks,
                        compute_time_us=compute)
    run.metrics = run_metrics(reduced, run.t, run.tip, run.tip_desired, poses, pose_d, run.force,
                              run.phase)
    return run
