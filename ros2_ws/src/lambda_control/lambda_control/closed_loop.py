"""Offline closed loop: the simulated robot and the controller of ``lambda_control.assembly``, run
by the deployed loop's own period (``ControlLoop.step``) in lockstep, no ROS transport,
deterministic.

The robot (the simulator's driver: the exact or the ffrf plant) is stepped period by period
with the command delay of its own parameters (the supervisor's delay line); the controller
decides on the estimate (the observer on the robot's sensors, or the oracle on its true state)
with its own, nominal parameters (lead, gains, sensors). The robot first rests for the
observer's tare (the controller holds it, as after start-up) and the trajectory is posted for
the next sample, as the trajectory node posts it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lambda_dynamics.linear_analysis import modal_projection
from lambda_hardware.driver import RobotDriver
from lambda_hardware.supervisor import WATCHDOG_RAMP_TIME, WATCHDOG_TIMEOUT, CommandSupervisor

from .assembly import ControlStack
from .control_loop import PostedReference
from .controller import Mode
from .inversion import FeedforwardTrajectory
from .metrics import estimation_metrics, run_metrics


@dataclass
class ClosedLoopRun:
    """Time series of one run (arrays over samples) and its metrics."""

    law: str
    path: str
    t: np.ndarray
    tip: np.ndarray
    tip_desired: np.ndarray
    deflection: np.ndarray
    force: np.ndarray
    force_ff: np.ndarray
    saturated: np.ndarray
    elastic: np.ndarray             # reduced elastic coordinate(s) the law used (its estimator's)
    elastic_observed: np.ndarray    # the observer's estimate (= elastic with estimator 'ekf')
    elastic_true: np.ndarray        # the true state projected onto the reduced model
    elastic_desired: np.ndarray
    tip_estimated: np.ndarray       # tip position computed from the observer's estimate
    nis_mean: np.ndarray            # the observer's windowed NIS per measurement
    observer_healthy: bool          # at the end of the run
    observer_failed_gauges: tuple   # gauges the observer took out
    phase: np.ndarray
    fallbacks: int
    compute_time_us: np.ndarray
    metrics: dict = field(default_factory=dict)


TARE_LIMIT = 20          # tare windows the robot is given to come to rest before a run


def run_closed_loop(robot: RobotDriver, stack: ControlStack, traj: FeedforwardTrajectory,
                    path_name: str = '') -> ClosedLoopRun:
    """Run ``stack`` (its law and estimator; with the oracle, build it with
    ``shadow_observer=True`` for the observer's errors) on the simulated ``robot`` (any
    RobotDriver: the exact or the ffrf plant) along ``traj`` over its whole horizon: the robot
    starts at rest at the trajectory's first sled positions and rests there for the observer's
    tare first (with either estimator, so that their runs are alike).

    Raises RuntimeError when the estimator becomes unhealthy (the controller stops).
    """
    reduced, estimator = stack.reduced, stack.estimator
    observer = estimator.observer
    period = stack.params.control_period
    P = modal_projection(robot.shape_model, reduced)
    n_r = reduced.n_independent
    robot.reset(traj.q_i[0, :2])
    stack.controller.reset()
    stack.controller.activate()
    estimator.reset(traj.q_i[0, :2])
    supervisor = CommandSupervisor.for_robot(robot.shape_model.params, WATCHDOG_TIMEOUT,
                                             WATCHDOG_RAMP_TIME)
    loop = stack.control_loop(robot, supervisor, clock_mode='lockstep')

    def step():
        record = loop.step()
        loop.take_records(0.0)           # the records are read here, not by a publisher
        if record.decision.mode == Mode.STOPPED:
            raise RuntimeError(f'{stack.controller.stop_reason} at t = {record.time:.3f} s')
        return record

    # the tare: at rest, the controller holding the start
    if observer is not None:
        for _ in range(TARE_LIMIT * observer.settings.tare_samples):
            if observer.ready:
                break
            step()
        if not observer.ready:
            raise RuntimeError(f'the observer tare did not finish in {TARE_LIMIT} windows: the '
                               'robot does not come to rest')
    N = len(traj)
    loop.post_reference(PostedReference(
        'offline', loop.ticks * period, traj.t, traj.q_i.ravel(), traj.qd_i.ravel(),
        traj.qdd_i.ravel(), traj.force.ravel(), traj.tip.ravel()))
    out = {k: np.zeros((N, 2)) for k in ('tip', 'force', 'tip_estimated')}
    saturated = np.zeros(N, dtype=bool)
    elastic = np.zeros((N, n_r - 2))
    observed = np.zeros((N, n_r - 2))
    elastic_true = np.zeros((N, n_r - 2))
    nis_mean = np.zeros(N)
    compute = np.zeros(N)
    poses = np.zeros((N, 4))           # [s1, s2, beta1, beta2] of the robot
    fallbacks = 0
    beta = None
    for k in range(N):
        record = step()
        s, est = record.sample, record.estimate
        seen = estimator.last_observed or est
        if record.decision.mode != Mode.TRACK and k < N - 1:   # (the last one acts on nothing)
            raise RuntimeError(f'the controller did not track at t = {traj.t[k]:.3f} s '
                               f'(mode {record.decision.mode.name})')
        poses[k] = s.q[:4]
        out['tip'][k] = s.tip
        elastic_true[k] = P @ s.q[4:]
        compute[k] = record.compute_s * 1e6
        elastic[k] = est.q[2:]
        observed[k] = seen.q[2:]
        nis_mean[k] = seen.nis_mean
        q_full, _ = reduced.complete(seen.q, seen.qd, beta)
        beta = q_full[2:4]
        out['tip_estimated'][k] = reduced.tip_position(q_full)
        fallbacks += bool(record.decision.fallback_reason)
        out['force'][k] = record.applied_force
        saturated[k] = record.decision.saturated
    run = ClosedLoopRun(law=stack.law.name, path=path_name, t=traj.t, tip=out['tip'],
                        tip_desired=traj.tip,
                        deflection=out['tip'] - reduced.rigid_tip_position(poses),
                        force=out['force'], force_ff=traj.force.copy(), saturated=saturated,
                        elastic=elastic, elastic_observed=observed, elastic_true=elastic_true,
                        elastic_desired=traj.q_i[:, 2:], tip_estimated=out['tip_estimated'],
                        nis_mean=nis_mean,
                        observer_healthy=observer.healthy if observer else True,
                        observer_failed_gauges=tuple(sorted(observer.failed)) if observer
                        else (),
                        phase=traj.phase, fallbacks=fallbacks, compute_time_us=compute)
    run.metrics = run_metrics(reduced, run.t, run.tip, run.tip_desired, poses, run.force,
                              run.phase)
    run.metrics['estimation'] = estimation_metrics(run.elastic_true, run.elastic_observed,
                                                   run.tip, run.tip_estimated)
    run.metrics['estimator'] = estimator.name
    return run
