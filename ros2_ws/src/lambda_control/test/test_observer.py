"""The observer (extended Kalman filter on the robot's sensors): estimation accuracy on both
paths against the exact plant, convergence from a wrong elastic state, the sleds' disturbance
forces (a constant load, twice the friction, the compensation on the line), failed sensors,
health, and the closed loop of every law with the observer in it."""
import dataclasses

import numpy as np
import pytest

from lambda_control import assembly
from lambda_control.closed_loop import run_closed_loop
from lambda_control.control_laws import FEEDBACK_LAWS
from lambda_control.estimation import KalmanObserver, ObserverSettings, make_observer
from lambda_control.settings import load_controller_config
from lambda_dynamics.linear_analysis import modal_projection
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import simulated_robot
from lambda_hardware.sensors import SensorLayout, SensorReading
from lambda_hardware.supervisor import WATCHDOG_RAMP_TIME, WATCHDOG_TIMEOUT, CommandSupervisor

PARAMS = default_parameters()
CONFIG = load_controller_config()
SETTINGS = ObserverSettings.from_config(CONFIG)


def control(name, reduced, gains, estimator='ekf'):
    """The controller of law ``name`` (with the oracle, the observer beside it)."""
    return assembly.build(PARAMS, name, estimator, CONFIG, reduced=reduced, gains=gains,
                          shadow_observer=True)


class FaultySensors:
    """A robot whose sensor readings are corrupted from sample ``start`` on by ``fault``
    (reading, k) -> reading; everything else is the robot's."""

    def __init__(self, robot, fault, start):
        self._robot, self._fault, self._start, self._k = robot, fault, start, 0

    def __getattr__(self, name):
        return getattr(self._robot, name)

    def reset(self, *args, **kwargs):
        self._k = 0
        return self._robot.reset(*args, **kwargs)

    def step(self, force, period):
        self._k += 1
        return self._robot.step(force, period)

    def measure(self):
        reading = self._robot.measure()
        if self._k < self._start:
            return reading
        return self._fault(reading, self._k)


def with_strain(reading, strain):
    return dataclasses.replace(reading, strain=np.asarray(strain, dtype=float))


class ExtraForce:
    """A robot with a constant extra force ``extra`` (2,) N on its sleds while ``on``, which
    its drives do not report (an unmodelled load, or a drive constant off); everything else
    is the robot's."""

    def __init__(self, robot, extra):
        self._robot, self.extra, self.on = robot, np.asarray(extra, dtype=float), False

    def __getattr__(self, name):
        return getattr(self._robot, name)

    def step(self, force, period):
        return self._robot.step(np.asarray(force, dtype=float) + self._extra(), period)

    def measure(self):
        reading = self._robot.measure()
        return dataclasses.replace(reading, drive_force=reading.drive_force - self._extra())

    def _extra(self):
        return self.extra if self.on else 0.0


FRICTION = ('sleds.friction.viscous', 'sleds.friction.coulomb', 'sleds.friction.static')


def with_compensation(on: bool) -> dict:
    """controllers.yaml with observer.disturbance_compensation ``on``."""
    return {**CONFIG, 'observer': {**CONFIG['observer'], 'disturbance_compensation': on}}


# --- accuracy ---------------------------------------------------------------------------------

@pytest.mark.parametrize('path', ['line', 'eight'])
@pytest.mark.slow
def test_observer_alone_on_both_paths(path, reduced, gains, trajectories):
    """The observer beside the oracle-driven loop (so its errors do not act back on the motion),
    default sensors, exact plant."""
    traj = trajectories[path]
    run = run_closed_loop(simulated_robot(PARAMS, 'exact'),
                          control('r-nlc', reduced, gains, 'oracle'), traj, path_name=path)
    est = run.metrics['estimation']
    peak = float(np.abs(run.elastic_true[:, 0]).max())
    print(f'\n{path}: arm-1 elastic coordinate peak {1e3 * peak:.2f} mm; estimation error '
          f"RMS {est['elastic_rms_mm']:.3f} mm, max {est['elastic_max_mm']:.3f} mm; tip from "
          f"the estimate RMS {est['tip_rms_mm']:.3f} mm, max {est['tip_max_mm']:.3f} mm; "
          f'windowed NIS per measurement max {run.nis_mean.max():.2f}')
    assert run.observer_healthy and run.observer_failed_gauges == ()
    # the elastic coordinate within a few percent of its peak, everywhere on the path
    assert est['elastic_rms_mm'] < 0.02 * 1e3 * peak
    assert est['elastic_max_mm'] < 0.1 * 1e3 * peak
    # consistent: innovations about as large as the filter predicts, far from the health limit
    assert 0.2 < np.median(run.nis_mean[len(run.nis_mean) // 4:]) < 2.0
    assert run.nis_mean.max() < SETTINGS.nis_limit / 2


def test_converges_from_a_wrong_elastic_state(reduced, trajectories):
    """Two observers on the same readings along the eight (exact plant), one started at the
    true state and one 5 mm off in the elastic coordinate: 0.2 s later they agree to 1 % of the
    initial error (what is left of that error), and both follow the true coordinate."""
    traj = trajectories['eight']
    robot = simulated_robot(PARAMS, 'exact')
    P = modal_projection(robot.shape_model, reduced)
    right, wrong = make_observer(reduced), make_observer(reduced)
    robot.reset(traj.q_i[0, :2])
    for observer in (right, wrong):
        observer.reset(traj.q_i[0, :2])
    while not right.ready:
        for observer in (right, wrong):
            observer.step(robot.measure(), (0.0, 0.0))
        robot.step((0.0, 0.0), PARAMS.control_period)
    true = (P @ robot.sample().q[4:])[0]
    right.reset(robot.measure().sled_position, [true])
    wrong.reset(robot.measure().sled_position, [true + 0.005])
    gap, error, force = [], [], (0.0, 0.0)
    for k in range(1000):
        reading = robot.measure()
        a, b = right.step(reading, force), wrong.step(reading, force)
        gap.append(abs(b.q[2] - a.q[2]))
        error.append(abs(b.q[2] - (P @ robot.sample().q[4:])[0]))
        force = tuple(traj.force[k])
        robot.step(force, PARAMS.control_period)
    gap, error = 1e3 * np.array(gap), 1e3 * np.array(error)
    settle = int(0.2 / PARAMS.control_period)
    print(f'\nstarted 5 mm off: {gap[0]:.3f} mm left after the first update, '
          f'{gap[settle:].max():.4f} mm after 0.2 s; error to the true coordinate after 0.2 s '
          f'max {error[settle:].max():.3f} mm')
    assert right.healthy and wrong.healthy
    assert gap[settle:].max() < 0.05            # mm: 1 % of the initial error
    assert error[settle:].max() < 1.0           # mm: the observer's own accuracy on the eight


# --- the sleds' disturbance forces --------------------------------------------------------------

def hold_under_a_load(reduced, gains, compensation: bool, extra, seconds: float = 1.0):
    """r-nlc holding the sleds of the ffrf plant (no friction) at rest after the tare, a
    constant load ``extra`` (N) on the sleds from then on: the estimates' d_hat (N, 2) and the
    sleds' offsets from the hold (N, 2) m, one row per sample."""
    stack = assembly.build(PARAMS, 'r-nlc', 'ekf', with_compensation(compensation),
                           reduced=reduced, gains=gains)
    robot = ExtraForce(simulated_robot(PARAMS, 'ffrf'), extra)
    start = reduced.home()[0][:2]
    robot.reset(start)
    stack.controller.reset()
    stack.controller.activate()
    stack.estimator.reset(start)
    supervisor = CommandSupervisor.for_robot(PARAMS, WATCHDOG_TIMEOUT, WATCHDOG_RAMP_TIME)
    loop = stack.control_loop(robot, supervisor, clock_mode='lockstep')
    for _ in range(SETTINGS.tare_samples + 100):         # the tare, then 0.1 s of hold
        loop.step()
        loop.take_records(0.0)
    assert stack.estimator.ready and stack.controller.hold is not None
    robot.on = True
    d_hat, offset = [], []
    for _ in range(round(seconds / PARAMS.control_period)):
        record = loop.step()
        loop.take_records(0.0)
        assert record.estimate.healthy
        d_hat.append(np.array(record.estimate.d_hat))
        offset.append(record.sample.q[:2] - stack.controller.hold)
    return np.array(d_hat), np.array(offset)


@pytest.mark.parametrize('compensation', [True, False])
def test_the_disturbance_state_converges_to_a_constant_force(compensation, reduced, gains):
    """A constant unreported load of 1 N on sled 1 and -0.5 N on sled 2, from rest: d_hat's
    mean over every 50 ms from 20 ms after the step on is within 0.02 N of the load, each
    sample within 0.3 N (the estimate's noise at rest is about 0.07 N RMS), with the
    compensation on or off. With it on the hold rejects the load (the sleds back within 20 um
    after 0.2 s); off, the sleds' PD leaves the load over its stiffness (0.3 and 0.15 mm)."""
    extra = np.array([1.0, -0.5])
    d_hat, offset = hold_under_a_load(reduced, gains, compensation, extra)
    windows = np.array([d_hat[k:k + 50].mean(axis=0) for k in range(20, len(d_hat) - 49, 50)])
    print(f'\ncompensation {compensation}: d_hat after 20 ms, 50 ms windows: largest error '
          f'{np.abs(windows - extra).max():.4f} N; samples: {np.abs(d_hat[20:] - extra).max():.3f} '
          f'N; noise after 0.5 s {d_hat[500:].std(axis=0)} N RMS; sleds after 0.2 s within '
          f'{1e6 * np.abs(offset[200:]).max(axis=0)} um')
    assert np.abs(windows - extra).max() < 0.02
    assert np.abs(d_hat[20:] - extra).max() < 0.3
    if compensation:
        assert np.abs(offset[200:]).max() < 20e-6
    else:
        stiffness = np.array(gains.pd_kp)                # the sleds' PD, N/m
        np.testing.assert_allclose(offset[200:].mean(axis=0), extra / stiffness, rtol=0.1)


@pytest.mark.slow
def test_twice_the_friction_keeps_the_filter_consistent(reduced, gains, trajectories):
    """Sled friction x2 (the drawn robots whose filter declared itself inconsistent on the
    eight before the disturbance state): every law on both paths, exact plant, compensation on
    and off, with the windowed NIS far from its limit; with the compensation r-nlc's line
    within 0.15 mm RMS."""
    params = PARAMS.with_overrides({key: 2.0 * PARAMS.value(key) for key in FRICTION})
    print('\nfriction x2\n| path | law | compensation | RMS (mm) | max (mm) | NIS max |')
    for path in ('line', 'eight'):
        for name in FEEDBACK_LAWS:
            for compensation in (True, False):
                stack = assembly.build(PARAMS, name, 'ekf', with_compensation(compensation),
                                       reduced=reduced, gains=gains)
                run = run_closed_loop(simulated_robot(params, 'exact'), stack,
                                      trajectories[path], path_name=path)
                m = run.metrics
                print(f"| {path} | {name} | {'on' if compensation else 'off'} | "
                      f"{m['rms_error_mm']:.3f} | {m['max_error_mm']:.3f} | "
                      f'{run.nis_mean.max():.2f} |')
                assert run.observer_healthy and run.nis_mean.max() < SETTINGS.nis_limit / 2
                if (name, path, compensation) == ('r-nlc', 'line', True):
                    assert m['rms_error_mm'] < 0.15


@pytest.mark.slow
def test_the_compensation_on_every_law_and_path(reduced, gains, trajectories):
    """Every feedback law on both paths, exact plant, observer in the loop, compensation on and
    off, and on on the plant without friction (the table in docs/controllers.md). Line: with it
    every law is within 15 % of the same law without friction and below 0.15 mm RMS; without it
    friction costs 5x that. Eight (its error is the reduced model's geometry): with it every
    law is within 1 % of the same law without friction, the compensation changes the RMS by
    less than 3 % and lowers the max error."""
    frictionless = PARAMS.with_overrides({'exact_plant.friction': False})
    rows = {}
    print('\n| path | law | compensation | RMS (mm) | max (mm) | oscillation (mm) | residual '
          '(mm) | peak F (N) | NIS max |')
    for path in ('line', 'eight'):
        for name in FEEDBACK_LAWS:
            for case, params, compensation in (('on', PARAMS, True), ('off', PARAMS, False),
                                               ('no friction', frictionless, True)):
                stack = assembly.build(PARAMS, name, 'ekf', with_compensation(compensation),
                                       reduced=reduced, gains=gains)
                run = run_closed_loop(simulated_robot(params, 'exact'), stack,
                                      trajectories[path], path_name=path)
                m = rows[path, name, case] = run.metrics
                print(f"| {path} | {name} | {case} | {m['rms_error_mm']:.3f} | "
                      f"{m['max_error_mm']:.3f} | {m['max_oscillation_mm']:.3f} | "
                      f"{m['residual_vibration_mm']:.3f} | {m['peak_force_n']:.1f} | "
                      f'{run.nis_mean.max():.2f} |')
                assert run.observer_healthy
    for name in FEEDBACK_LAWS:
        on, off, floor = (rows['line', name, case]['rms_error_mm']
                          for case in ('on', 'off', 'no friction'))
        assert on < 0.15 and on < 1.15 * floor and off > 5 * on, name
        on, off, floor = (rows['eight', name, case] for case in ('on', 'off', 'no friction'))
        assert on['rms_error_mm'] == pytest.approx(floor['rms_error_mm'], rel=0.01), name
        assert on['rms_error_mm'] == pytest.approx(off['rms_error_mm'], rel=0.03), name
        assert on['max_error_mm'] < off['max_error_mm'], name


# --- sensor faults and health -------------------------------------------------------------------

GAUGE = 1           # arm 1 at 40 %: the most sensitive gauge
FAULTS = {
    'stuck': lambda r, k: with_strain(r, np.where(np.arange(r.strain.size) == GAUGE, 1e-5,
                                                  r.strain)),
    'nan': lambda r, k: with_strain(r, np.where(np.arange(r.strain.size) == GAUGE, np.nan,
                                                r.strain)),
    'jump': lambda r, k: with_strain(r, r.strain + 1e-3 * (np.arange(r.strain.size) == GAUGE)),
}


@pytest.fixture(scope='module')
def fault_free(reduced, gains, trajectories):
    return run_closed_loop(simulated_robot(PARAMS, 'ffrf'), control('r-nlc', reduced, gains),
                           trajectories['line'])


@pytest.mark.parametrize('fault', sorted(FAULTS))
def test_a_failed_gauge_is_taken_out(fault, reduced, gains, trajectories, fault_free):
    """From 1 s into the line (in motion) one gauge is stuck, NaN, or jumps by 1000 microstrain:
    the observer takes it out and the loop goes on with the others."""
    robot = FaultySensors(simulated_robot(PARAMS, 'ffrf'), FAULTS[fault], start=1200)
    run = run_closed_loop(robot, control('r-nlc', reduced, gains), trajectories['line'])
    assert run.observer_healthy
    assert run.observer_failed_gauges == (GAUGE,)
    assert np.all(np.isfinite(run.force)) and np.abs(run.force).max() <= PARAMS.force_limit
    print(f"\n{fault}: tip RMS {run.metrics['rms_error_mm']:.3f} mm (fault-free "
          f"{fault_free.metrics['rms_error_mm']:.3f}), elastic estimation error max "
          f"{run.metrics['estimation']['elastic_max_mm']:.3f} mm (fault-free "
          f"{fault_free.metrics['estimation']['elastic_max_mm']:.3f})")
    assert run.metrics['rms_error_mm'] < 2.0 * fault_free.metrics['rms_error_mm'] + 0.05
    # without the most sensitive gauge the estimate leans on the one near the base joint,
    # where the higher modes' strain is largest: worse, still a fraction of the 11 mm peak
    assert run.metrics['estimation']['elastic_max_mm'] < 2.5


def test_every_gauge_failing_stops_the_loop(reduced, gains, trajectories):
    robot = FaultySensors(simulated_robot(PARAMS, 'ffrf'),
                          lambda r, k: with_strain(r, np.full(r.strain.size, np.nan)), start=1200)
    with pytest.raises(RuntimeError, match='elastic state is not observable'):
        run_closed_loop(robot, control('r-nlc', reduced, gains), trajectories['line'])


def test_encoder_failure_stops_the_loop(reduced, gains, trajectories):
    def dead(r, k):
        return dataclasses.replace(r, sled_position=np.array([np.nan, r.sled_position[1]]))
    robot = FaultySensors(simulated_robot(PARAMS, 'ffrf'), dead, start=1200)
    with pytest.raises(RuntimeError, match='no valid encoder reading'):
        run_closed_loop(robot, control('r-nlc', reduced, gains), trajectories['line'])


def test_an_inconsistent_filter_is_detected(reduced, gains, trajectories):
    """Encoders far noisier than the filter assumes (0.1 mm instead of 1 um steps): every
    innovation is too large for its covariance, the windowed NIS leaves its bound."""
    rng = np.random.default_rng(3)

    def noisy(r, k):
        return dataclasses.replace(r, sled_position=r.sled_position
                                   + 1e-4 * rng.standard_normal(2))
    robot = FaultySensors(simulated_robot(PARAMS, 'ffrf'), noisy, start=1200)
    with pytest.raises(RuntimeError, match='inconsistent filter'):
        run_closed_loop(robot, control('r-nlc', reduced, gains), trajectories['line'])


def test_bad_readings_are_refused_with_a_reason(reduced):
    observer = make_observer(reduced)
    short = SensorReading(time=0.0, sled_position=np.zeros(2), strain=np.zeros(2),
                          acceleration=np.zeros(0), drive_force=np.zeros(2))
    estimate = observer.step(short, (0.0, 0.0))
    assert not estimate.healthy and 'wrong size' in estimate.reason
    assert np.all(np.isfinite(estimate.q)) and np.all(np.isfinite(estimate.qd))


def test_a_failed_model_evaluation_stops_the_filter_with_the_reason(reduced):
    """A drive force no robot has throws the predicted sleds metres apart: the next
    prediction's loop solve fails, and the filter turns unhealthy naming it."""
    robot = simulated_robot(PARAMS, 'ffrf')
    observer = make_observer(reduced)
    while not observer.ready:
        robot.step((0.0, 0.0), PARAMS.control_period)
        observer.step(robot.measure(), (0.0, 0.0))
    estimates = []
    for _ in range(2):
        robot.step((0.0, 0.0), PARAMS.control_period)
        estimates.append(observer.step(robot.measure(), (1e8, -1e8)))
    assert estimates[0].healthy
    assert not estimates[1].healthy
    assert estimates[1].reason.startswith('model evaluation failed: Newton did not close the loop')


def test_the_tare_waits_for_the_robot_to_rest(reduced):
    robot = simulated_robot(PARAMS, 'ffrf')
    observer = make_observer(reduced)
    for k in range(2 * SETTINGS.tare_samples):       # sled 1 oscillating by 20 um
        robot.step((0.0, 0.0), PARAMS.control_period)
        reading = robot.measure()
        moved = dataclasses.replace(
            reading, sled_position=reading.sled_position + [2e-5 * np.sin(0.1 * k), 0])
        observer.step(moved, (0.0, 0.0))
    assert not observer.ready
    for _ in range(SETTINGS.tare_samples + 1):     # (the first one restarts the tare)
        robot.step((0.0, 0.0), PARAMS.control_period)
        observer.step(robot.measure(), (0.0, 0.0))
    assert observer.ready
    # the offsets are the gauges' own (drawn by the sensor model), to the noise's precision
    used = list(observer.gauges)
    np.testing.assert_allclose(np.array(observer.offsets)[used], robot.sensors.offsets[used],
                               atol=4 * PARAMS.sensors['strain_gauges']['noise']
                               / np.sqrt(SETTINGS.tare_samples))


def test_the_tare_finishes_with_noisier_gauges_than_specified(reduced):
    """The rest check measures the noise from the readings: three times the specified noise
    is still rest."""
    robot = simulated_robot(PARAMS.with_overrides({'sensors.strain_gauges.noise': 6e-6}), 'ffrf')
    observer = make_observer(reduced)
    for _ in range(SETTINGS.tare_samples + 1):
        robot.step((0.0, 0.0), PARAMS.control_period)
        observer.step(robot.measure())
    assert observer.ready and observer.healthy


def test_settings_are_checked():
    bad = {'observer': {**CONFIG['observer'], 'gate': -1.0}}
    with pytest.raises(ValueError, match='observer.gate'):
        ObserverSettings.from_config(bad)
    with pytest.raises(ValueError, match=r'observer\.gian: unknown key'):
        ObserverSettings.from_config({'observer': {**CONFIG['observer'], 'gian': 1}})
    with pytest.raises(ValueError, match=r'observer\.tare_samples: missing'):
        ObserverSettings.from_config({'observer': {}})


def test_unused_gauges_are_named(reduced):
    """The reduced model has no arm-2 coordinate: arm 2's gauge has nothing to measure."""
    observer = KalmanObserver(reduced, SensorLayout.from_parameters(PARAMS), SETTINGS,
                              PARAMS.control_period)
    assert observer.gauges == (0, 1, 2) and observer.unused_gauges == (3,)


def test_the_linearized_filter_is_the_running_filter_in_steady_state(reduced):
    """``linearized`` (the linear analysis's observer) gives the covariance the running filter
    settles at, at rest with ideal readings: the same transition, Q, R and gauge rows."""
    layout = dataclasses.replace(SensorLayout.from_parameters(PARAMS), ideal=True)
    observer = KalmanObserver(reduced, layout, SETTINGS, PARAMS.control_period)
    q = reduced.home()[0][reduced.independent]
    observer.reset(q[:2])
    rest = SensorReading(time=0.0, sled_position=q[:2], strain=np.zeros(layout.n_gauges),
                         acceleration=np.zeros(0), drive_force=np.zeros(2))
    for k in range(SETTINGS.tare_samples + 3000):
        estimate = observer.step(dataclasses.replace(rest, time=k * PARAMS.control_period))
    assert estimate.healthy and observer.ready
    lin = observer.linearized(q)
    scale = np.sqrt(np.diag(lin.covariance))
    # relative to the standard deviations: position and velocity variances differ by 1e6
    np.testing.assert_allclose(observer.P / np.outer(scale, scale),
                               lin.covariance / np.outer(scale, scale), atol=1e-5)
    # the estimate follows the encoders within their quantization, the gauges by a fraction,
    # and each sled's disturbance force its encoder (N per m of innovation)
    assert lin.gain[0, 0] > 0.8 and 0.0 < lin.gain[2, 2:].max()
    assert np.sqrt(lin.covariance[0, 0]) < np.sqrt(observer.r_encoder)
    n_q = 2 * observer.n_i
    assert np.all(np.diag(lin.gain[n_q:, :2]) > 1e5)


# --- the closed loop with the observer --------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize('path', ['line', 'eight'])
@pytest.mark.parametrize('name', FEEDBACK_LAWS)
def test_every_law_is_stable_with_the_observer(name, path, reduced, gains, trajectories):
    """Exact plant, default sensors, observer in the loop: every law follows both paths, and
    its tracking is close to the same law with the oracle's true state."""
    traj = trajectories[path]
    runs = {est: run_closed_loop(simulated_robot(PARAMS, 'exact'),
                                 control(name, reduced, gains, est), traj, path_name=path)
            for est in ('ekf', 'oracle')}
    ekf, oracle = runs['ekf'].metrics, runs['oracle'].metrics
    print(f"\n{name} {path}: RMS / max tip error ekf {ekf['rms_error_mm']:.3f} / "
          f"{ekf['max_error_mm']:.3f} mm, oracle {oracle['rms_error_mm']:.3f} / "
          f"{oracle['max_error_mm']:.3f} mm")
    assert runs['ekf'].observer_healthy
    assert np.all(np.isfinite(runs['ekf'].force))
    assert ekf['residual_vibration_mm'] < 2.0 * oracle['residual_vibration_mm'] + 0.1
    assert ekf['rms_error_mm'] < 1.5 * oracle['rms_error_mm'] + 0.1
