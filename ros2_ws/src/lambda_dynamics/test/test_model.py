"""Multibody model: mass matrix, velocity terms, constraints and partitioning against
independent computations (material-point kinetic energy, Lagrange's equations by finite
differences, finite-difference Jacobians)."""
import math

import numpy as np
import pytest

from lambda_dynamics.linear_analysis import natural_frequencies
from lambda_dynamics.model import LambdaModel, LoopClosureError, SingularConfigurationError
from lambda_dynamics.parameters import ModelConfig, default_parameters

RNG = np.random.default_rng(1234)


@pytest.fixture(scope='module', params=['plant', 'reduced'])
def model(request):
    return LambdaModel(default_parameters(), request.param)


def random_state(model, rng=RNG):
    """An admissible configuration: sleds within travel, loop closable, away from singular."""
    while True:
        s1 = rng.uniform(-0.45, 0.3)
        s2 = s1 + rng.uniform(0.12, 0.62)
        if s2 > 0.65:
            continue
        q_i = np.concatenate(([s1, s2], rng.normal(scale=0.02, size=model.n_independent - 2)))
        qd_i = rng.normal(scale=0.5, size=model.n_independent)
        q, qd = model.complete(q_i, qd_i)
        if abs(math.sin(q[2] - q[3])) > 0.2:
            return q, qd


def material_kinetic_energy(model, q, qd):
    """Kinetic energy summed over the FE quadrature points of both arms (not the invariants)."""
    t = 0.5 * model.params.sled_mass * (qd[0] ** 2 + qd[1] ** 2)
    for arm, i_s, i_b, sl in ((model.arm1, 0, 2, model.eta1), (model.arm2, 1, 3, model.eta2)):
        x, weight, n_u, n_w = arm.fe.mass_quadrature()
        if model.arm1 is arm and model.params.tip_mass > 0:
            pu, pw = arm.fe.interpolation([arm.length])
            x = np.append(x, arm.length)
            weight = np.append(weight, model.params.tip_mass)
            n_u, n_w = np.vstack([n_u, pu]), np.vstack([n_w, pw])
        local = np.vstack([x + n_u @ arm.shapes @ q[sl], n_w @ arm.shapes @ q[sl]])
        local_rate = np.vstack([n_u @ arm.shapes @ qd[sl], n_w @ arm.shapes @ qd[sl]])
        c, s = math.cos(q[i_b]), math.sin(q[i_b])
        A = np.array([[c, -s], [s, c]])
        dA = qd[i_b] * np.array([[-s, -c], [c, -s]])
        v = np.array([[qd[i_s]], [0.0]]) + dA @ local + A @ local_rate
        t += 0.5 * float(np.sum(weight * (v ** 2).sum(axis=0)))
    return t


def test_mass_matrix_is_spd_and_matches_material_kinetic_energy(model):
    for _ in range(20):
        q, qd = random_state(model)
        M = model.mass_matrix(q)
        np.testing.assert_allclose(M, M.T, atol=1e-15)
        assert np.linalg.eigvalsh(M).min() > 0
        v = RNG.normal(size=model.n)   # any velocity, not only admissible ones
        assert 0.5 * v @ M @ v == pytest.approx(material_kinetic_energy(model, q, v), rel=1e-10)


def test_reduced_mass_matrix_is_spd_along_random_configurations(model):
    for _ in range(20):
        q, qd = random_state(model)
        d = model.loop_free(q[model.independent], qd[model.independent])
        np.testing.assert_allclose(d.mass, d.mass.T, atol=1e-14)
        assert np.linalg.eigvalsh(d.mass).min() > 0


def test_quadratic_velocity_terms_follow_from_lagrange_equations(model):
    eps = 1e-6
    for _ in range(5):
        q, qd = random_state(model)
        # k = M'(q) q' - dT/dq with T = q'^T M q' / 2, by central differences in q
        dM = sum((model.mass_matrix(q + eps * e) - model.mass_matrix(q - eps * e)) / (2 * eps)
                 * qd_j for e, qd_j in zip(np.eye(model.n), qd))
        dT = np.array([(qd @ model.mass_matrix(q + eps * e) @ qd
                        - qd @ model.mass_matrix(q - eps * e) @ qd) / (4 * eps)
                       for e in np.eye(model.n)])
        np.testing.assert_allclose(model.quadratic_velocity(q, qd), dM @ qd - dT, atol=1e-7)


def test_gravity_is_the_gradient_of_the_potential():
    params = default_parameters().with_overrides({'gravity': [1.3, -9.81]})
    model = LambdaModel(params, ModelConfig('undamped', 4, 2, False, False))
    q, _ = random_state(model)
    zero = np.zeros(model.n)
    eps = 1e-6
    potential = lambda x: model.energy(x, zero)  # noqa: E731 - no velocity: potential only
    grad = np.array([(potential(q + eps * e) - potential(q - eps * e)) / (2 * eps)
                     for e in np.eye(model.n)])
    np.testing.assert_allclose(model.applied_forces(q, zero), -grad, atol=1e-7)


def test_constraint_jacobian_velocity_map_and_offset_match_finite_differences(model):
    eps = 1e-7
    for _ in range(10):
        q, qd = random_state(model)
        C = model.constraint_jacobian(q)
        C_fd = np.array([(model.constraint(q + eps * e) - model.constraint(q - eps * e))
                         / (2 * eps) for e in np.eye(model.n)]).T
        np.testing.assert_allclose(C, C_fd, atol=1e-8)
        q_i = q[model.independent]
        J = model.velocity_map(q)
        J_fd = np.array([(model.complete(q_i + eps * e, 0 * q_i, q[2:4])[0]
                          - model.complete(q_i - eps * e, 0 * q_i, q[2:4])[0]) / (2 * eps)
                         for e in np.eye(model.n_independent)]).T
        np.testing.assert_allclose(J, J_fd, atol=1e-6)
        # q'' = J q_i'' + b'' satisfies the acceleration-level constraint for any q_i''
        qdd = J @ RNG.normal(size=model.n_independent) + model.acceleration_offset(q, qd)
        assert np.abs(C @ qdd + model.constraint_local_acceleration(q, qd)).max() < 1e-10


def assert_loop_free_matches_full_equations(model, q, qd):
    """Generated Mbar, fbar, Bbar and q_i'' against J_c^T M J_c etc. of the full equations."""
    d = model.loop_free(q[model.independent], qd[model.independent])
    J = model.velocity_map(d.q)
    M = model.mass_matrix(d.q)
    f = (model.applied_forces(d.q, d.qd) - model.quadratic_velocity(d.q, d.qd)
         - M @ model.acceleration_offset(d.q, d.qd))
    np.testing.assert_allclose(d.mass, J.T @ M @ J, atol=1e-13)
    np.testing.assert_allclose(d.force, J.T @ f, atol=1e-10)
    np.testing.assert_allclose(d.input_matrix, J.T @ model.input_matrix(d.q), atol=1e-15)
    u = RNG.normal(scale=10, size=2)
    qdd, _ = model.accelerations(q[model.independent], qd[model.independent], u)
    np.testing.assert_allclose(d.mass @ qdd, d.force + d.input_matrix @ u, atol=1e-9)


def test_loop_free_form_equals_partitioned_full_equations(model):
    for _ in range(10):
        assert_loop_free_matches_full_equations(model, *random_state(model))


def test_reduced_model_has_the_papers_dimensions():
    reduced = LambdaModel(default_parameters(), 'reduced')
    assert (reduced.n, reduced.n_independent) == (5, 3)
    d = reduced.loop_free(*[x[reduced.independent] for x in reduced.home()])
    np.testing.assert_array_equal(d.input_matrix, [[1, 0], [0, 1], [0, 0]])


def test_home_pose_geometry(model):
    q, _ = model.home()
    np.testing.assert_allclose(q[2:4], [math.pi / 3, 2 * math.pi / 3], atol=1e-12)
    np.testing.assert_allclose(model.tip_position(q), [0.35, 0.7 * math.sin(math.pi / 3)],
                               atol=1e-12)


def test_tip_jacobian_matches_finite_differences(model):
    eps = 1e-7
    q, _ = random_state(model)
    q_i = q[model.independent]
    tip = lambda x: model.tip_position(model.complete(x, 0 * x, q[2:4])[0])  # noqa: E731
    J_fd = np.array([(tip(q_i + eps * e) - tip(q_i - eps * e)) / (2 * eps)
                     for e in np.eye(model.n_independent)]).T
    np.testing.assert_allclose(model.tip_jacobian(q), J_fd, atol=1e-6)


def test_tip_state_equals_tip_position_and_jacobian_velocity(model):
    q, qd = random_state(model)
    tip, velocity = model.tip_state(q, qd)
    np.testing.assert_allclose(tip, model.tip_position(q), atol=1e-14)
    np.testing.assert_allclose(velocity, model.tip_jacobian_full(q) @ qd, atol=1e-12)


def test_singular_and_unclosable_loops_are_reported(model):
    with pytest.raises(SingularConfigurationError, match='aligned'):
        model.solve_dependent([0.0, 0.7], beta_guess=[0.0, 0.0])
    with pytest.raises(LoopClosureError, match='cannot close'):
        model.solve_dependent([0.0, 0.9])
    with pytest.raises(LoopClosureError):
        model.loop_free(np.r_[0.0, 0.9, np.zeros(model.n_independent - 2)],
                        np.zeros(model.n_independent))


def test_mechanism_frequencies_converge_with_shape_functions():
    params = default_parameters()
    plant = natural_frequencies(LambdaModel(params, 'plant'))
    finer = natural_frequencies(LambdaModel(params, ModelConfig('fine', 8, 4, True, False)))
    reduced = natural_frequencies(LambdaModel(params, 'reduced'))
    np.testing.assert_allclose(plant[:2], finer[:2], rtol=0.01)
    assert reduced[0] == pytest.approx(plant[0], rel=0.03)
    # the beam model behind it: pinned at the base, supported at the joint, tip mass (1.797 Hz)
    assert plant[0] == pytest.approx(1.797, rel=0.01)


def test_first_mode_of_the_clamped_free_shape_would_be_far_off():
    """Why the chord-frame basis: the clamped-base shape overestimates the frequency by ~57 %."""
    from lambda_dynamics.fe_beam import THETA, BeamFE, BeamProperties, U, W
    p = default_parameters()
    fe = BeamFE(BeamProperties(p.arm1_length, p.axial_stiffness, p.bending_stiffness,
                               p.mass_per_length), p.n_elements, [p.joint_position],
                {p.arm1_length: p.tip_mass})
    phi = fe.modes([fe.dof(0, U), fe.dof(0, W), fe.dof(0, THETA)], 1).shapes[:, 0]
    # Rayleigh quotient of that shape with the mechanism's supports (base, joint) imposed:
    # remove the rigid rotation that puts the joint back on the chord.
    x = fe.node_x
    w_joint = phi[fe.dof(p.joint_position, W)]
    shape = phi.copy()
    shape[W::3] -= w_joint * x / p.joint_position
    shape[THETA::3] -= w_joint / p.joint_position
    rayleigh = math.sqrt(shape @ fe.stiffness @ shape / (shape @ fe.mass @ shape)) / (2 * math.pi)
    plant = natural_frequencies(LambdaModel(p, 'plant'))[0]
    assert rayleigh > 1.3 * plant


def test_generated_loop_free_form_with_gravity_and_friction():
    """The generated hot path includes in-plane gravity (vertical-plane variant) and friction."""
    params = default_parameters().with_overrides({'gravity': [0.0, -9.81],
                                                  'sleds.friction.enabled': True})
    model = LambdaModel(params, 'plant')
    assert model.friction_on
    for _ in range(5):
        assert_loop_free_matches_full_equations(model, *random_state(model))
