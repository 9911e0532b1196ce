"""Feedforward by stable inversion: equations of motion, constraints, boundary conditions,
convergence, benefit over the rigid feedforward, infeasible requests, caching."""
import math

import numpy as np
import pytest

from lambda_control.inversion import (
    FeedforwardTrajectory,
    InfeasiblePathError,
    ServoInverse,
    compute_feedforward,
    rigid_feedforward,
    stable_inversion,
)
from lambda_control.paths import load_path_config, make_path
from lambda_dynamics.parameters import default_parameters
from lambda_dynamics.simulation import FixedStepIntegrator

RATE = default_parameters().control_rate   # Hz, the robot's sampling of the feedforward


@pytest.fixture(scope='module')
def home_tip(reduced):
    return reduced.tip_position(reduced.home()[0])


@pytest.fixture(scope='module', params=['line', 'eight'])
def solved(request, reduced, home_tip):
    path = make_path(request.param, home_tip, sample_rate=RATE)
    return path, stable_inversion(reduced, path)


def test_internal_dynamics_are_unstable_and_solved_as_bvp(solved):
    _, traj = solved
    assert 'stable inversion' in traj.meta['method']
    for end in ('start', 'end'):
        eig = np.array(traj.meta['internal_eigenvalues'][end])
        assert (eig[:, 0] > 0).sum() == 1 and (eig[:, 0] < 0).sum() == 1   # real saddle pair
        assert np.all(np.abs(eig[:, 1]) < 1e-9)


def test_equations_of_motion_hold_along_the_trajectory(solved, reduced):
    _, traj = solved
    scale = max(1.0, np.abs(traj.force).max())
    worst_eom = worst_loop = 0.0
    for k in range(0, len(traj), 7):
        d = reduced.loop_free(traj.q_i[k], traj.qd_i[k], traj.beta[k])
        residual = d.mass @ traj.qdd_i[k] - d.force - d.input_matrix @ traj.force[k]
        worst_eom = max(worst_eom, np.abs(residual).max())
        worst_loop = max(worst_loop, np.abs(reduced.constraint(d.q)).max())
        np.testing.assert_allclose(d.q[2:4], traj.beta[k], atol=1e-12)
    assert worst_eom < 1e-6 * scale
    assert worst_loop < 1e-10


def test_servo_constraint_holds(solved, reduced):
    path, traj = solved
    y, yd, _ = path.evaluate(traj.t)
    worst = max(np.abs(reduced.tip_position(np.r_[traj.q_i[k, :2], traj.beta[k],
                                                  traj.q_i[k, 2:]]) - y[:, k]).max()
                for k in range(0, len(traj), 5))
    assert worst < 1e-9
    k = len(traj) // 3
    q, qd = reduced.complete(traj.q_i[k], traj.qd_i[k], traj.beta[k])
    np.testing.assert_allclose(reduced.tip_velocity(q, qd), yd[:, k], atol=1e-9)


def test_samples_are_consistent_derivatives(solved):
    _, traj = solved
    dt = traj.t[1] - traj.t[0]
    # central differences of the 1 kHz samples against the stored derivatives (away from the
    # fast boundary layers the difference is O(dt^2))
    fd = (traj.q_i[2:] - traj.q_i[:-2]) / (2 * dt)
    assert np.abs(fd - traj.qd_i[1:-1]).max() < 2e-3 * np.abs(traj.qd_i).max() + 1e-9


def test_boundary_conditions_rest_at_both_ends(solved):
    _, traj = solved
    assert traj.meta['boundary_residual'] < 1e-9
    for k in (0, -1):
        assert np.abs(traj.qd_i[k]).max() < 1e-4     # internal state on the manifolds ~ at rest
        assert np.abs(traj.q_i[k, 2]) < 1e-5
    np.testing.assert_allclose(traj.tip[0], traj.tip[-1] if traj.meta['path']['kind'] == 'eight'
                               else traj.tip[0], atol=1e-12)


def test_solution_converges_under_tolerance_refinement(solved, reduced, home_tip):
    path, traj = solved
    config = load_path_config()
    config['bvp_tolerance'] = 1e-8
    fine = stable_inversion(reduced, make_path(path.name, home_tip, config=config,
                                               sample_rate=RATE))
    scale_u = np.abs(fine.force).max()
    assert np.abs(fine.force - traj.force).max() < 0.01 * scale_u
    q_scale = np.abs(fine.q_i[:, 2]).max()
    assert np.abs(fine.q_i[:, 2] - traj.q_i[:, 2]).max() < 0.01 * q_scale


def tip_error_with_sled_feedback(model, traj, kp=2000.0, kd=100.0):
    """Reduced model, feedback on the sleds only, zero-order hold at the sample rate."""
    sim = FixedStepIntegrator(model, q_i=traj.q_i[0], qd_i=traj.qd_i[0])
    dt = traj.t[1] - traj.t[0]
    err = []
    for k in range(len(traj) - 1):
        e = sim.q_i[:2] - traj.q_i[k, :2]
        ed = sim.qd_i[:2] - traj.qd_i[k, :2]
        sim.advance(traj.force[k] - kp * e - kd * ed, dt)
        err.append(np.linalg.norm(model.tip_position(sim.q) - traj.tip[k + 1]))
    return np.sqrt(np.mean(np.square(err)))


def test_flexible_feedforward_beats_the_rigid_one(reduced, home_tip):
    ratios = {}
    for name in ('line', 'eight'):
        path = make_path(name, home_tip, sample_rate=RATE)
        flexible = tip_error_with_sled_feedback(reduced, stable_inversion(reduced, path))
        naive = tip_error_with_sled_feedback(reduced, rigid_feedforward(reduced, path))
        ratios[name] = naive / flexible
    assert min(ratios.values()) > 10, ratios


@pytest.mark.parametrize('override, reason', [
    ({'length': 0.6}, 'rail travel|out of reach|cannot reach|singular'),
    ({'direction_deg': 90.0, 'length': 0.12}, 'out of reach|singular'),
])
def test_infeasible_paths_are_refused_naming_the_sample(reduced, home_tip, override, reason):
    with pytest.raises(InfeasiblePathError, match=rf"path 'line' infeasible at sample \d+ "
                                                  rf'\(t = [\d.]+ s\): .*({reason})'):
        stable_inversion(reduced, make_path('line', home_tip, override, sample_rate=RATE))


def test_too_fast_path_needs_more_force_than_the_limits(reduced, home_tip):
    with pytest.raises(InfeasiblePathError, match='force limit'):
        stable_inversion(reduced, make_path('eight', home_tip, {'duration': 0.8}, sample_rate=RATE))


def test_singular_pose_is_refused(reduced, home_tip):
    # straight down towards the rail until the arms align
    with pytest.raises(InfeasiblePathError, match='singular|out of reach|cannot reach'):
        stable_inversion(reduced, make_path('line', home_tip,
                                            {'direction_deg': -90.0, 'length': 0.59},
                                            sample_rate=RATE))


def test_save_load_and_cache(tmp_path, reduced, home_tip):
    path = make_path('line', home_tip, sample_rate=RATE)
    first = compute_feedforward(reduced, path, cache_dir=tmp_path)
    files = list(tmp_path.glob('*.npz'))
    assert len(files) == 1
    again = compute_feedforward(reduced, path, cache_dir=tmp_path)
    assert again.meta['key'] == first.meta['key']
    np.testing.assert_array_equal(again.force, first.force)
    other = compute_feedforward(reduced, make_path('line', home_tip, {'length': 0.1},
                                                   sample_rate=RATE), cache_dir=tmp_path)
    assert other.meta['key'] != first.meta['key'] and len(list(tmp_path.glob('*.npz'))) == 2
    loaded = FeedforwardTrajectory.load(files[0])
    assert loaded.meta['fields']['force'].endswith('(N)')
    files[0].write_bytes(b'not a trajectory')
    with pytest.raises(ValueError, match='not a feedforward trajectory'):
        FeedforwardTrajectory.load(files[0])
    recomputed = compute_feedforward(reduced, path, cache_dir=tmp_path)   # bad cache: recompute
    np.testing.assert_allclose(recomputed.force, first.force)


def test_servo_inverse_round_trip(reduced):
    servo = ServoInverse(reduced)
    q, _ = reduced.home()
    q[4] = 0.01
    y = reduced.tip_position(q)[:, None]
    q_i, beta, problems = servo.configuration(y, np.array([[0.01]]))
    np.testing.assert_allclose(q_i[:, 0], q[reduced.independent], atol=1e-12)
    np.testing.assert_allclose(beta[:, 0], q[2:4], atol=1e-12)
    assert not any(mask.any() for mask in problems.values())
    assert math.isclose(servo.output_gain(beta, q_i[2:])[0], 0.577, rel_tol=0.05)
