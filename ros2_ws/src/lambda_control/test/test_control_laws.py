"""Control laws: zero feedback on the reference, closed loop against the plant, saturation,
fallbacks, determinism, stability of the designed gains along both paths, the registry of the
laws (and the docs' table of it)."""
import dataclasses
import pathlib

import numpy as np
import pytest
import scipy.optimize

from lambda_control import assembly
from lambda_control.closed_loop import run_closed_loop
from lambda_control.control_laws import (
    FEEDBACK_LAWS,
    LAWS,
    REGISTRY,
    ControlLaw,
    Gains,
    LawSpec,
    Reference,
    Structure,
    Weighting,
    law_spec,
)
from lambda_control.controller import Mode
from lambda_control.estimation import Estimate, ObserverSettings, OracleEstimator, make_observer
from lambda_control.gain_design import design_gains, sampled_closed_loop, stability_along
from lambda_control.inversion import rigid_feedforward, stable_inversion
from lambda_control.paths import make_path
from lambda_control.settings import load_controller_config
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import SimulatedRobot

CONFIG = load_controller_config()
FORCE_LIMIT = default_parameters().force_limit   # N


def control(name, reduced, gains):
    """The controller of law ``name`` on the reduced model (the observer in the loop)."""
    return assembly.build(reduced.params, name, 'ekf', CONFIG, reduced=reduced, gains=gains)


@pytest.fixture(scope='module')
def models():
    p = default_parameters()
    return LambdaModel(p, 'plant'), LambdaModel(p, 'reduced')


@pytest.fixture(scope='module')
def ffrf_robot():
    return SimulatedRobot(default_parameters())


@pytest.fixture(scope='module')
def gains(models):
    return design_gains(models[1], CONFIG)


@pytest.fixture(scope='module')
def trajectories(models):
    reduced = models[1]
    tip = reduced.tip_position(reduced.home()[0])
    out = {}
    for name in ('line', 'eight'):
        path = make_path(name, tip, sample_rate=reduced.params.control_rate)
        out[name] = (stable_inversion(reduced, path), rigid_feedforward(reduced, path))
    return out


@pytest.mark.parametrize('law', LAWS)
def test_zero_error_gives_the_feedforward(law, models, gains, trajectories):
    reduced = models[1]
    controller = ControlLaw(law, reduced, gains, force_limit=1e9)
    traj = trajectories['eight'][0]
    for k in range(0, len(traj), 97):
        ref = Reference(q=traj.q_i[k], qd=traj.qd_i[k], qdd=traj.qdd_i[k],
                        force_ff=traj.force[k])
        out = controller.compute(traj.q_i[k], traj.qd_i[k], ref)
        np.testing.assert_allclose(out.force, traj.force[k], atol=1e-9)
        assert not out.saturated and out.fallback_reason == ''


@pytest.mark.parametrize('law, weighting', [('r-nlc', 'identity'), ('nlc', 'inverse inertia'),
                                             ('r-nlc-lqr', 'identity'),
                                             ('nlc-lqr', 'inverse inertia')])
def test_the_laws_are_one_family_of_weighted_left_inverses(law, weighting, models, gains):
    """u = (B^T W B)^-1 B^T W (M v - f) - u_ad, evaluated with numpy from the loop-free form
    at an off-reference state, equals the law's closed-form command."""
    reduced = models[1]
    q_d = reduced.home()[0][reduced.independent]
    ref = Reference(q=q_d, qd=np.zeros(3), qdd=np.array([0.3, -0.2, 0.5]),
                    force_ff=np.zeros(2))
    q, qd = q_d + [0.002, -0.001, 0.0005], np.array([0.01, 0.02, -0.03])
    d = reduced.loop_free(q, qd)
    M, f, B = d.mass, d.force, d.input_matrix
    e, ed = q - ref.q, qd - ref.qd
    v = ref.qdd - np.asarray(gains.kp) * e - np.asarray(gains.kd) * ed
    W = np.eye(3) if weighting == 'identity' else np.linalg.inv(M)
    u = np.linalg.solve(B.T @ W @ B, B.T @ W @ (M @ v - f))
    ad = {'r-nlc-lqr': gains.active_damping, 'nlc-lqr': gains.active_damping_nlc}.get(law)
    if ad is not None:
        u -= np.asarray(ad) @ np.array([e[2], ed[2]])
    out = ControlLaw(law, reduced, gains, force_limit=1e9).compute(q, qd, ref)
    np.testing.assert_allclose(out.force, u, rtol=1e-9, atol=1e-9)
    if law == 'nlc':       # the inertia weighting drops every elastic gain
        other = Gains(kp=(*gains.kp[:2], 0.0), kd=(*gains.kd[:2], 0.0), pd_kp=gains.pd_kp,
                      pd_kd=gains.pd_kd)
        again = ControlLaw(law, reduced, other, force_limit=1e9).compute(q, qd, ref)
        np.testing.assert_allclose(again.force, out.force, rtol=1e-12)


def test_feedback_acts_against_the_error(models, gains):
    reduced = models[1]
    q = reduced.home()[0][reduced.independent]
    zero = np.zeros(3)
    ref = Reference(q=q, qd=zero, qdd=zero, force_ff=np.zeros(2))
    for law in FEEDBACK_LAWS:
        out = ControlLaw(law, reduced, gains, FORCE_LIMIT).compute(q + [0.001, 0, 0], zero, ref)
        assert out.force[0] < 0, law        # sled 1 too far in +x: pushed back
    ff = ControlLaw('ff', reduced, gains, FORCE_LIMIT)
    assert ff.compute(q + [0.001, 0, 0], zero, ref).force == (0.0, 0.0)   # no feedback at all


@pytest.mark.parametrize('law', LAWS)
def test_the_command_subtracts_the_estimated_disturbance_when_compensating(law, models, gains):
    """u = u_law - d_hat with disturbance_compensation on (every feedback law; ff takes no
    estimate), u_law with it off; d_hat passed, or the law's own ``disturbance`` (what the
    controller hands it from each estimate)."""
    reduced = models[1]
    q_d = reduced.home()[0][reduced.independent]
    ref = Reference(q=q_d, qd=np.zeros(3), qdd=np.array([0.3, -0.2, 0.5]),
                    force_ff=np.array([1.0, -2.0]))
    q, qd = q_d + [0.002, -0.001, 0.0005], np.array([0.01, 0.02, -0.03])
    d_hat = np.array([0.7, -0.4])
    on = ControlLaw(law, reduced, gains, force_limit=1e9, disturbance_compensation=True)
    off = ControlLaw(law, reduced, gains, force_limit=1e9, disturbance_compensation=False)
    u_law = np.array(off.compute(q, qd, ref).force)
    np.testing.assert_array_equal(off.compute(q, qd, ref, d_hat).force, u_law)
    expected = u_law - d_hat if REGISTRY[law].feedback else u_law
    np.testing.assert_allclose(on.compute(q, qd, ref, d_hat).force, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(on.compute(q, qd, ref).force, u_law)     # no d_hat given
    assert on.compensates == REGISTRY[law].feedback and not off.compensates


def test_the_switch_and_the_estimate_reach_the_law(models, gains):
    """controllers.yaml's observer.disturbance_compensation (on by default) switches the
    assembled law; the controller hands each estimate's d_hat to it, so the command of a hold
    moves by -d_hat; the oracle's estimate carries none."""
    reduced = models[1]
    q = reduced.home()[0][reduced.independent]
    assert CONFIG['observer']['disturbance_compensation'] is True
    off = {**CONFIG, 'observer': {**CONFIG['observer'], 'disturbance_compensation': False}}
    forces = {}
    for name, settings in (('on', CONFIG), ('off', off)):
        for d_hat in ((0.0, 0.0), (0.5, -0.2)):
            stack = assembly.build(reduced.params, 'r-nlc', 'ekf', settings, reduced=reduced,
                                   gains=gains)
            assert stack.law.compensates == (name == 'on')
            estimate = Estimate(0.0, q, np.zeros(3), np.zeros(6), 0.0, 0.0, 5, 0, (), True,
                                True, '', q[:2], d_hat=d_hat)
            decision = stack.controller.decide(0.0, estimate)
            assert decision.mode == Mode.HOLD
            forces[name, d_hat] = np.array(decision.force)
    np.testing.assert_allclose(forces['on', (0.5, -0.2)] - forces['on', (0.0, 0.0)],
                               [-0.5, 0.2], atol=1e-12)
    np.testing.assert_array_equal(forces['off', (0.5, -0.2)], forces['off', (0.0, 0.0)])
    oracle = OracleEstimator(reduced).step(0.0, q[:2], np.zeros(2), [0.0], [0.0], [1])
    assert tuple(oracle.d_hat) == (0.0, 0.0)


def test_feedback_gains_set_at_runtime_act_from_the_next_command(models, gains):
    """What a node's runtime kp/kd do (assembly.set_feedback_gain): pd's command moves by
    exactly the change of kp times the error; a linearizing law's by Bbar^+ Mbar's sled rows
    times it (linear in kp: twice the change, twice the move); the old gains give the old
    command back; wrong lengths, NaN and ff are refused, naming why, with nothing changed."""
    reduced = models[1]
    q = reduced.home()[0][reduced.independent]
    zero = np.zeros(3)
    ref = Reference(q=q, qd=zero, qdd=zero, force_ff=np.zeros(2))
    off = q + [0.002, -0.001, 0.0005]
    pd = ControlLaw('pd', reduced, gains, FORCE_LIMIT)
    before = pd.compute(off, zero, ref).force
    kp, kd = pd.feedback_gains()
    assert assembly.set_feedback_gain(pd, 'kp', [kp[0] + 100.0, kp[1] + 200.0]) == ''
    after = pd.compute(off, zero, ref).force
    assert after[0] - before[0] == pytest.approx(-100.0 * 0.002, abs=1e-12)
    assert after[1] - before[1] == pytest.approx(-200.0 * -0.001, abs=1e-12)
    assert pd.feedback_gains() == ([kp[0] + 100.0, kp[1] + 200.0], kd)

    law = ControlLaw('r-nlc', reduced, gains, FORCE_LIMIT)
    kp, _ = law.feedback_gains()
    u0 = np.array(law.compute(off, zero, ref).force)
    moves = []
    for scale in (1.0, 2.0):
        assert assembly.set_feedback_gain(law, 'kp', [k + scale * 10.0 for k in kp]) == ''
        moves.append(np.array(law.compute(off, zero, ref).force) - u0)
    assert np.linalg.norm(moves[0]) > 1e-3
    np.testing.assert_allclose(moves[1], 2.0 * moves[0], rtol=1e-9)
    assert assembly.set_feedback_gain(law, 'kp', kp) == ''
    np.testing.assert_allclose(law.compute(off, zero, ref).force, u0, rtol=0, atol=1e-12)

    assert assembly.set_feedback_gain(law, 'kd', [1.0]) == 'kd of r-nlc takes 3 values, got 1'
    assert 'must be finite' in assembly.set_feedback_gain(law, 'kp', [np.nan, 1.0, 1.0])
    ff = ControlLaw('ff', reduced, gains, FORCE_LIMIT)
    assert assembly.set_feedback_gain(ff, 'kp', [1.0, 1.0]) == 'ff has no feedback gains'
    assert law.feedback_gains()[0] == kp


def test_feedback_gains_from_a_node_s_parameters_are_applied_or_refused_by_key():
    values = {'robot_parameters': '', 'controller_settings': '', 'control_law': 'pd',
              'estimator': 'oracle', 'max_reference_ahead': 30.0, 'stop_time': 0.5,
              'kp': [1000.0, 2000.0], 'kd': [float('nan')]}
    stack = assembly.from_parameters(values)
    assert stack.law.feedback_gains()[0] == [1000.0, 2000.0]
    assert stack.law.feedback_gains()[1] == [float(v) for v in stack.gains.pd_kd]  # designed
    with pytest.raises(assembly.ParameterError, match="parameter 'kp': kp of pd takes 2 values"):
        assembly.from_parameters({**values, 'kp': [1.0, 2.0, 3.0]})


def test_saturation_and_fallbacks_are_reported(models, gains):
    reduced = models[1]
    q = reduced.home()[0][reduced.independent]
    zero = np.zeros(3)
    ref = Reference(q=q, qd=zero, qdd=zero, force_ff=np.zeros(2))
    law = ControlLaw('r-nlc', reduced, gains, FORCE_LIMIT)
    big = law.compute(q + [0.2, 0, 0], zero, ref)
    assert big.saturated and max(map(abs, big.force)) == FORCE_LIMIT
    nan = law.compute(q + [np.nan, 0, 0], zero, ref)
    assert nan.force == (0.0, 0.0) and nan.fallback_reason != ''
    # a pose where the loop cannot close: the model fails, the PD hold takes over
    broken = law.compute(np.array([0.0, 0.95, 0.0]), zero, ref)
    assert 'loop' in broken.fallback_reason and all(np.isfinite(broken.force))


def test_designed_gains_are_stable_along_both_paths(models, gains, trajectories):
    plant, reduced = models
    poses = [traj.q_i[k] for traj, _ in trajectories.values() for k in range(0, len(traj), 400)]
    for law in FEEDBACK_LAWS:
        result = stability_along(plant, reduced, ControlLaw(law, reduced, gains, FORCE_LIMIT),
                                 poses)
        assert result['stable'], (law, result)
    rnlc = stability_along(plant, reduced, ControlLaw('r-nlc', reduced, gains, FORCE_LIMIT),
                           poses)
    lqr = stability_along(plant, reduced, ControlLaw('r-nlc-lqr', reduced, gains, FORCE_LIMIT),
                          poses)
    nlc, nlc_lqr = (stability_along(plant, reduced, ControlLaw(name, reduced, gains, FORCE_LIMIT),
                                    poses) for name in ('nlc', 'nlc-lqr'))
    # the elastic gains of r-nlc add damping to the first mode, active damping adds more, to
    # either law
    assert rnlc['worst_first_mode_damping'] > 0.02 > nlc['worst_first_mode_damping']
    assert lqr['worst_first_mode_damping'] > rnlc['worst_first_mode_damping']
    assert nlc_lqr['worst_first_mode_damping'] > rnlc['worst_first_mode_damping']


def test_with_the_observer_every_law_is_stable_along_both_paths(models, gains, trajectories):
    """The law reading the observer's estimate (the filter linearized in steady state) on the
    plant, whose gauges see all its shape functions: stable for every law with margin, and
    the first mode as damped as with the true state."""
    plant, reduced = models
    observer = make_observer(reduced)
    poses = [traj.q_i[k] for traj, _ in trajectories.values() for k in range(0, len(traj), 400)]
    for name in FEEDBACK_LAWS:
        law = ControlLaw(name, reduced, gains, FORCE_LIMIT)
        observed = stability_along(plant, reduced, law, poses, observer=observer)
        true_state = stability_along(plant, reduced, law, poses)
        print(f"\n{name}: with the observer worst damping {observed['worst_damping']:.4f}, "
              f"first mode {observed['worst_first_mode_damping']:.4f} (true state "
              f"{true_state['worst_first_mode_damping']:.4f})")
        assert observed['stable'] and observed['worst_damping'] > 0.003, name
        assert observed['worst_first_mode_damping'] == pytest.approx(
            true_state['worst_first_mode_damping'], rel=0.05), name


def test_on_its_own_model_the_observer_keeps_the_designed_poles(models, gains):
    """Separation: with the reduced model as the plant and ideal sensors, the loop with the
    observer has the designed loop's poles, the observer's error poles and a zero per gauge
    (its filter state, ideal: none)."""
    reduced = models[1]
    observer = make_observer(reduced)
    ideal = type(observer)(reduced, dataclasses.replace(observer.layout, ideal=True),
                           observer.settings, observer.h)
    q = reduced.home()[0][reduced.independent]
    lin = ideal.linearized(q)
    error = np.linalg.eigvals(lin.transition @ (np.eye(ideal.n_x) - lin.gain @ lin.output_matrix))
    for name in FEEDBACK_LAWS:
        law = ControlLaw(name, reduced, gains, FORCE_LIMIT)
        expected = np.concatenate([sampled_closed_loop(reduced, reduced, law, q).poles, error,
                                   np.zeros(len(lin.gauges))])
        observed = sampled_closed_loop(reduced, reduced, law, q, observer=ideal).poles
        assert len(observed) == len(expected)
        distance = np.abs(observed[:, None] - expected[None, :])
        rows, cols = scipy.optimize.linear_sum_assignment(distance)
        assert distance[rows, cols].max() < 1e-4, name


def test_a_fast_elastic_estimate_destabilizes_the_active_damping(models, gains, trajectories):
    """Observation spillover, the reason for the observer's tuning (controllers.yaml): a filter
    that follows the gauges faster passes the plant's 45 Hz mode into e1', and the active
    damping of r-nlc-lqr drives that mode unstable (at the line's end; at home it is left with
    0.08 % damping); r-nlc, with its smaller elastic gains, stays stable."""
    plant, reduced = models
    fast = make_observer(reduced, dataclasses.replace(
        ObserverSettings.from_config(CONFIG), elastic_acceleration_noise=5.0,
        gauge_model_noise=1e-6))
    q = trajectories['line'][0].q_i[-1]
    period = plant.params.control_period
    lqr = sampled_closed_loop(plant, reduced, ControlLaw('r-nlc-lqr', reduced, gains,
                                                        FORCE_LIMIT), q, observer=fast)
    unstable = lqr.poles[np.abs(lqr.poles) > 1.0]
    hz = np.abs(np.log(unstable.astype(complex)) / period) / (2 * np.pi)
    assert unstable.size and np.all((hz > 40) & (hz < 50)), hz
    rnlc = sampled_closed_loop(plant, reduced, ControlLaw('r-nlc', reduced, gains, FORCE_LIMIT),
                               q, observer=fast)
    assert rnlc.spectral_radius < 1.0


def test_equal_positive_gains_do_not_damp_the_first_mode(models):
    """The naive choice the docs warn about: K_P, K_D equal on all three coordinates."""
    plant, reduced = models
    naive = Gains(kp=(1600.0,) * 3, kd=(72.0,) * 3, pd_kp=(0, 0), pd_kd=(0, 0),
                  active_damping=((0, 0), (0, 0)))
    q = reduced.home()[0][reduced.independent]
    result = stability_along(plant, reduced, ControlLaw('r-nlc', reduced, naive, FORCE_LIMIT),
                             [q])
    assert result['worst_first_mode_damping'] < 0.02


@pytest.mark.parametrize('path', ['line', 'eight'])
@pytest.mark.slow
def test_closed_loop_on_the_plant(path, models, gains, trajectories, ffrf_robot):
    plant, reduced = models
    flexible, naive = trajectories[path]
    rnlc = run_closed_loop(ffrf_robot, control('r-nlc', reduced, gains), flexible)
    pd_naive = run_closed_loop(ffrf_robot, control('pd', reduced, gains), naive)
    assert rnlc.metrics['rms_error_mm'] * 3 < pd_naive.metrics['rms_error_mm']
    for run in (rnlc, pd_naive):
        assert np.all(np.isfinite(run.force)) and np.all(np.isfinite(run.tip))
        assert np.abs(run.force).max() <= FORCE_LIMIT
        assert run.metrics['saturated_s'] == 0.0 or run.saturated.any()


@pytest.mark.slow
def test_runs_are_deterministic_with_sensor_noise(models, gains, trajectories, ffrf_robot):
    """The default sensors are noisy (seeded, robot.yaml sensors.seed): two runs are equal."""
    reduced = models[1]
    traj = trajectories['line'][0]
    a = run_closed_loop(SimulatedRobot(default_parameters()), control('r-nlc-lqr', reduced, gains),
                        traj)
    b = run_closed_loop(SimulatedRobot(default_parameters()), control('r-nlc-lqr', reduced, gains),
                        traj)
    assert a.metrics == b.metrics
    np.testing.assert_array_equal(a.force, b.force)
    other = default_parameters().with_overrides({'sensors.seed': 2})
    c = run_closed_loop(SimulatedRobot(other), control('r-nlc-lqr', reduced, gains), traj)
    assert not np.array_equal(a.force, c.force)


def test_unknown_law_is_refused(models, gains):
    with pytest.raises(ValueError, match='unknown control law'):
        ControlLaw('mpc', models[1], gains, FORCE_LIMIT)


# --- the registry -------------------------------------------------------------------------------

CONTROLLERS_DOC = pathlib.Path(__file__).resolve().parents[4] / 'docs' / 'controllers.md'


def test_the_registry_names_every_law_and_what_it_is():
    assert LAWS == ('r-nlc', 'r-nlc-lqr', 'nlc', 'nlc-lqr', 'pd', 'ff')
    assert FEEDBACK_LAWS == LAWS[:-1] and not REGISTRY['ff'].feedback
    assert {n for n in LAWS if REGISTRY[n].elastic_feedback} == {'r-nlc', 'r-nlc-lqr', 'nlc-lqr'}
    for name, spec in REGISTRY.items():
        assert spec.name == name and spec.description
        if spec.active_damping:         # its base law plus the active damping
            base = REGISTRY[spec.base]
            assert (spec.structure, spec.weighting) == (base.structure, base.weighting)
            assert spec.active_damping in Gains.__dataclass_fields__
    assert REGISTRY['nlc'].weighting is Weighting.INVERSE_INERTIA
    assert law_spec('pd') is REGISTRY['pd']
    with pytest.raises(ValueError, match="unknown control law 'mpc' .known: r-nlc, r-nlc-lqr"):
        law_spec('mpc')
    with pytest.raises(ValueError, match='weighting'):
        LawSpec('x', 'a PD law with a weighting', Structure.SLED_PD, Weighting.IDENTITY)


@pytest.mark.parametrize('law', LAWS)
def test_a_law_reads_the_gains_its_registry_entry_names(law, models, gains):
    """Every gain the entry does not name made NaN: the same command off the reference."""
    reduced = models[1]
    q_d = reduced.home()[0][reduced.independent]
    ref = Reference(q=q_d, qd=np.zeros(3), qdd=np.array([0.3, -0.2, 0.5]),
                    force_ff=np.array([0.4, -0.1]))
    q, qd = q_d + [0.002, -0.001, 0.0005], np.array([0.01, 0.02, -0.03])
    unread = {name: np.full(np.shape(getattr(gains, name)), np.nan)
              for name in ('kp', 'kd', 'pd_kp', 'pd_kd', 'active_damping', 'active_damping_nlc')
              if name not in REGISTRY[law].gains}
    full = ControlLaw(law, reduced, gains, force_limit=1e9).compute(q, qd, ref)
    partial = ControlLaw(law, reduced, dataclasses.replace(gains, **unread),
                         force_limit=1e9).compute(q, qd, ref)
    assert partial.fallback_reason == '' and partial.force == full.force


def law_table() -> list:
    """The table of the laws in docs/controllers.md, as the registry says it."""
    rows = ['| law | what it is | weighting W | elastic feedback | active damping | gains read |',
            '|---|---|---|---|---|---|']
    for spec in REGISTRY.values():
        damping = f'`{spec.active_damping}` (LQR on {spec.base}\'s loop)' \
            if spec.active_damping else '-'
        rows.append(f'| {spec.name} | {spec.description} | '
                    f"{spec.weighting.value if spec.weighting else '-'} | "
                    f"{'yes' if spec.elastic_feedback else 'no'} | {damping} | "
                    f"{', '.join(f'`{g}`' for g in spec.gains) or '-'} |")
    return rows


def test_the_documented_list_of_laws_is_the_registry():
    if not CONTROLLERS_DOC.exists():
        pytest.skip('the package outside its repository: no docs/')
    assert '\n'.join(law_table()) in CONTROLLERS_DOC.read_text(), '\n'.join(law_table())
