"""Offline closed loop: simulated robot, estimator, reduced-model controller, no ROS transport,
deterministic.

The robot (the simulator's driver: the exact or the ffrf plant) is stepped period by period;
the estimator (the observer on the robot's sensors, or the oracle on its true state) gives the
law its state, and the command computed from sample k acts from step k + delay on (zero-order
hold), as over ROS. With the observer, the robot first rests for the observer's tare (as the
controller node does after start-up) and the trajectory starts after it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from lambda_dynamics.linear_analysis import modal_projection
from lambda_dynamics.model import LambdaModel
from lambda_hardware.driver import RobotDriver
from lambda_hardware.sensors import SensorLayout

from .control_laws import ControlLaw
from .inversion import FeedforwardTrajectory
from .metrics import estimation_metrics, run_metrics
from .observer import ESTIMATORS, KalmanObserver, ObserverSettings, OracleEstimator
from .reference import ReferenceBuffer
from .settings import load_controller_config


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


def make_observer(reduced: LambdaModel,
                  settings: ObserverSettings | None = None) -> KalmanObserver:
    """The observer the controller builds: the sensors as the controller's parameter set
    (``reduced.params``) specifies them, at its control period (settings default:
    controllers.yaml, observer:). A plant whose sensors differ (noisier, other offsets) is
    observed with this nominal specification, as a real one would be."""
    settings = settings or ObserverSettings.from_config(load_controller_config())
    return KalmanObserver(reduced, SensorLayout.from_parameters(reduced.params), settings,
                          reduced.params.control_period)


def run_closed_loop(robot: RobotDriver, reduced: LambdaModel, law: ControlLaw,
                    traj: FeedforwardTrajectory, estimator: str = 'ekf',
                    observer_settings: ObserverSettings | None = None,
                    path_name: str = '') -> ClosedLoopRun:
    """Run ``law`` on the simulated ``robot`` (any RobotDriver: the exact or the ffrf plant)
    along ``traj`` over the whole horizon, at the robot's control period and command delay
    (robot.yaml, control:), with the state from ``estimator``: 'ekf' (the observer on the
    robot's sensors) or 'oracle' (the true state; the observer then runs alongside without
    acting, so its estimation errors are those of the observer alone). The feedforward terms
    are taken ``feedforward_lead`` ahead, the middle of the interval the command acts on. The
    robot starts at rest at the trajectory's first sled positions and rests there for the
    observer's tare first (both estimators, so that their runs are alike).

    Raises RuntimeError when the observer in the loop becomes unhealthy (it would stop the
    controller node).
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"unknown estimator '{estimator}' (known: {', '.join(ESTIMATORS)})")
    params = robot.shape_model.params
    period, delay_samples = params.control_period, params.command_delay_samples
    lead = params.feedforward_lead
    P = modal_projection(robot.shape_model, reduced)
    n_r = reduced.n_independent
    robot.reset(traj.q_i[0, :2])
    observer = make_observer(reduced, observer_settings)
    observer.reset(traj.q_i[0, :2])
    oracle = OracleEstimator(reduced) if estimator == 'oracle' else None
    refs = ReferenceBuffer.from_trajectory(traj)

    def estimates():
        """(the law's estimate, the observer's)"""
        seen = observer.step(robot.measure())
        if oracle is None:
            return seen, seen
        s = robot.sample()
        return oracle.step(s.time, s.q[:2], s.qd[:2], s.q[4:], s.qd[4:], robot.elastic_arm), seen

    # the tare: at rest, the law holding the start (as the controller node does)
    zero = np.zeros(n_r)
    hold = np.concatenate([traj.q_i[0, :2], np.zeros(n_r - 2)]).tolist()
    pending = [(0.0, 0.0)] * delay_samples
    for _ in range(TARE_LIMIT * observer.settings.tare_samples):
        if observer.ready:
            break
        est, _ = estimates()
        if not est.healthy:
            raise RuntimeError(f'estimator failed during the tare: {est.reason}')
        pending.append(law.safe_command(est.q.tolist(), est.qd.tolist(), hold, zero.tolist()))
        acted = pending.pop(0)
        robot.step(acted, period)
    if not observer.ready:
        raise RuntimeError(f'the observer tare did not finish in {TARE_LIMIT} windows: the '
                           'robot does not come to rest')
    pending = [tuple(traj.force[0])] * delay_samples
    N = len(traj)
    out = {k: np.zeros((N, 2)) for k in ('tip', 'force', 'force_ff', 'tip_estimated')}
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
        s = robot.sample()
        poses[k] = s.q[:4]
        out['tip'][k] = s.tip
        elastic_true[k] = P @ s.q[4:]
        t0 = time.perf_counter()
        est, seen = estimates()
        if not est.healthy:
            raise RuntimeError(f'estimator unhealthy at t = {traj.t[k]:.3f} s: {est.reason}')
        ref, _ = refs.at(traj.t[k], lead)
        cmd = law.compute(est.q, est.qd, ref)
        compute[k] = (time.perf_counter() - t0) * 1e6
        elastic[k] = est.q[2:]
        observed[k] = seen.q[2:]
        nis_mean[k] = seen.nis_mean
        q_full, _ = reduced.complete(seen.q, seen.qd, beta)
        beta = q_full[2:4]
        out['tip_estimated'][k] = reduced.tip_position(q_full)
        fallbacks += bool(cmd.fallback_reason)
        pending.append(cmd.force)
        acted = pending.pop(0)
        out['force'][k] = acted
        out['force_ff'][k] = traj.force[k]
        saturated[k] = cmd.saturated
        if k < N - 1:
            robot.step(acted, period)
    run = ClosedLoopRun(law=law.name, path=path_name, t=traj.t, tip=out['tip'],
                        tip_desired=traj.tip,
                        deflection=out['tip'] - reduced.rigid_tip_position(poses),
                        force=out['force'],
                        force_ff=out['force_ff'], saturated=saturated, elastic=elastic,
                        elastic_observed=observed, elastic_true=elastic_true,
                        elastic_desired=traj.q_i[:, 2:], tip_estimated=out['tip_estimated'],
                        nis_mean=nis_mean, observer_healthy=observer.healthy,
                        observer_failed_gauges=tuple(sorted(observer.failed)),
                        phase=traj.phase, fallbacks=fallbacks, compute_time_us=compute)
    run.metrics = run_metrics(reduced, run.t, run.tip, run.tip_desired, poses, run.force,
                              run.phase)
    run.metrics['estimation'] = estimation_metrics(run.elastic_true, run.elastic_observed,
                                                   run.tip, run.tip_estimated)
    run.metrics['estimator'] = estimator
    return run
