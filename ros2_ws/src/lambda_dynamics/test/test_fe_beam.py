"""FE beam alone: frequencies and static deflection against Euler-Bernoulli theory."""
import numpy as np
import pytest

from lambda_dynamics.fe_beam import THETA, BeamFE, BeamProperties, U, W, element_mass
from lambda_dynamics.parameters import default_parameters

BETA_L = np.array([1.8751040687, 4.6940911330, 7.8547574382])  # clamped-free roots


@pytest.fixture(scope='module')
def beam():
    p = default_parameters()
    return BeamProperties(p.arm1_length, p.axial_stiffness, p.bending_stiffness,
                          p.mass_per_length), p.n_elements


def clamped(fe):
    return [fe.dof(0.0, U), fe.dof(0.0, W), fe.dof(0.0, THETA)]


def test_clamped_free_frequencies_match_euler_bernoulli(beam):
    props, n_el = beam
    fe = BeamFE(props, n_el)
    freqs = fe.modes(clamped(fe), 3).frequencies_hz
    analytic = BETA_L**2 / (2 * np.pi * props.length**2) * np.sqrt(
        props.bending_stiffness / props.mass_per_length)
    np.testing.assert_allclose(freqs, analytic, rtol=5e-3)


def test_static_tip_deflection_matches_cantilever_formula(beam):
    props, n_el = beam
    fe = BeamFE(props, n_el)
    load = np.zeros(fe.n_dof)
    P = 0.7
    load[fe.dof(props.length, W)] = P
    d = fe.static_deflection(clamped(fe), load)
    expected = P * props.length**3 / (3 * props.bending_stiffness)
    assert d[fe.dof(props.length, W)] == pytest.approx(expected, rel=5e-3)


def test_element_mass_is_the_textbook_consistent_mass():
    length, rho_a = 0.1, 0.3
    m = element_mass(length, rho_a)
    bending = rho_a * length / 420 * np.array([
        [156, 22 * length, 54, -13 * length],
        [22 * length, 4 * length**2, 13 * length, -3 * length**2],
        [54, 13 * length, 156, -22 * length],
        [-13 * length, -3 * length**2, -22 * length, 4 * length**2]])
    np.testing.assert_allclose(m[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])], bending, atol=1e-15)
    np.testing.assert_allclose(m[np.ix_([0, 3], [0, 3])],
                               rho_a * length / 6 * np.array([[2, 1], [1, 2]]), atol=1e-15)


def test_mesh_keeps_joint_node_and_rejects_bad_sizes(beam):
    props, _ = beam
    fe = BeamFE(props, 5, required_nodes=[0.35])
    assert fe.node_at(0.35) > 0
    with pytest.raises(ValueError, match='n_elements'):
        BeamFE(props, 0)
    with pytest.raises(ValueError, match='inside'):
        BeamFE(props, 4, required_nodes=[0.9])
