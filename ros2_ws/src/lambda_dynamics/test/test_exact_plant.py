"""The geometrically exact plant against references nobody here wrote: the floating-frame
plant in the linear limit, the elastica, the axially loaded beam, energy conservation, and the
drive and friction laws."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_bvp

from lambda_dynamics.drive import SledDrives
from lambda_dynamics.exact_plant import (
    ExactPlant,
    axially_loaded_frequency,
    cantilever_tip_displacement,
)
from lambda_dynamics.friction import Friction
from lambda_dynamics.linear_analysis import natural_frequencies
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters

P = default_parameters()


def undisturbed(**kwargs) -> ExactPlant:
    return ExactPlant(P, friction=False, drives=False, **kwargs)


@pytest.mark.parametrize('locked', [True, False])
def test_linear_limit_matches_the_floating_frame_plant(locked):
    ffrf = natural_frequencies(LambdaModel(P, 'plant'), sleds_locked=locked)
    ffrf = ffrf[ffrf > 0.1]             # free sleds: without the rigid translation (0 Hz)
    exact = undisturbed(damping=False, sleds_locked=locked).natural_frequencies(3)
    count = 3 if locked else 1          # free sleds: the first mode is the one both resolve
    np.testing.assert_allclose(exact[:count], ffrf[:count], rtol=0.005)
    if locked:
        np.testing.assert_allclose(exact[:3], [1.797, 28.27, 28.65], rtol=0.005)
    else:
        assert exact[0] == pytest.approx(1.866, rel=0.005)


def elastica_tip(load: float) -> np.ndarray:
    """Tip displacement [dx, dy] of an inextensible clamped-free beam under a transverse dead
    tip load: EI theta'' = -F cos(theta), theta(0) = 0, theta'(L) = 0."""
    ei, length = P.bending_stiffness, P.arm1_length
    s = np.linspace(0.0, length, 101)
    guess = np.zeros((4, s.size))
    guess[2] = s
    sol = solve_bvp(lambda _, y: np.vstack([y[1], -(load / ei) * np.cos(y[0]), np.cos(y[0]),
                                            np.sin(y[0])]),
                    lambda a, b: np.array([a[0], a[2], a[3], b[1]]), s, guess, tol=1e-10,
                    max_nodes=100000)
    assert sol.success
    return np.array([sol.y[2, -1] - length, sol.y[3, -1]])


@pytest.mark.parametrize('load', [0.1, 0.3, 1.0])
def test_large_deflection_follows_the_elastica(load):
    exact = cantilever_tip_displacement(P, load)
    reference = elastica_tip(load)
    np.testing.assert_allclose(exact, reference, atol=0.01 * np.linalg.norm(reference))
    linear = load * P.arm1_length ** 3 / (3 * P.bending_stiffness)
    if load >= 1.0:     # the linear formula is far off there: 290 mm against 251 mm
        assert linear > 1.1 * exact[1]


def test_axial_load_shifts_the_bending_frequency_as_the_theory_says():
    ei, length = P.bending_stiffness, P.arm1_length
    f0 = math.pi / (2 * length ** 2) * math.sqrt(ei / P.mass_per_length)
    critical = math.pi ** 2 * ei / length ** 2
    for factor in (-0.5, 0.0, 0.5):
        f = axially_loaded_frequency(P, factor * critical)
        assert f == pytest.approx(f0 * math.sqrt(1 + factor), rel=0.02), factor


def test_energy_is_conserved_without_damping_friction_and_input():
    plant = undisturbed(damping=False, spectral_radius=1.0)
    plant.advance((1.0, -1.0), 0.05)        # set the arms vibrating, then let go
    plant.advance((0.0, 0.0), 0.01)         # (the integrator averages a step's end loads)
    energy = [plant.energy()]
    for _ in range(500):
        plant.advance((0.0, 0.0), 0.01)
        energy.append(plant.energy())
    plant.close()
    energy = np.array(energy)
    assert energy[0] > 1e-4                  # J: the test has something to conserve
    assert np.abs(energy - energy[0]).max() < 1e-4 * energy[0]


def test_drive_follows_a_first_order_lag_in_force_steps():
    drives = SledDrives(time_constant=0.001, force_resolution=0.01)
    t = np.arange(1, 21) * 0.0005
    response = np.array([drives.advance((2.0, -1.0), 0.0005)[0] for _ in t])
    analytic = 2.0 * (1 - np.exp(-t / 0.001))
    np.testing.assert_allclose(response, np.round(analytic / 0.01) * 0.01, atol=1e-12)
    assert np.abs(response - analytic).max() <= 0.005 + 1e-12      # half a step at most
    for _ in range(20):                                             # commanded to zero:
        force = drives.advance((0.0, 0.0), 0.0005)
    assert force == (0.0, 0.0)                                      # exactly zero
    assert SledDrives(0.0, 0.0).advance((1.234, 0.5), 0.001) == (1.234, 0.5)


def test_plant_applies_the_drive_output():
    plant = ExactPlant(P, friction=False)
    plant.advance((1.0, -2.0), 0.001)        # one 1 ms period behind a 1 ms lag
    # the force applied over a step is the lag advanced over it, in 0.01 N steps: 1 - e^-1
    lag = 1 - math.exp(-1.0)
    assert plant.state().applied_force == pytest.approx(
        (round(lag * 100) / 100, round(-2 * lag * 100) / 100), abs=1e-12)
    plant.close()


def test_sleds_break_away_at_the_friction_peak_and_slide_at_the_coulomb_level():
    friction = Friction.from_parameters(P.friction)
    breakaway = friction.breakaway_force()
    assert P.friction['coulomb'] < breakaway <= P.friction['static']
    creep = 3 * P.friction['smoothing_velocity']     # m/s: below the peak of the curve
    # both sleds pushed alike: the robot translates, each sled on its own friction
    speeds = {}
    for factor in (0.95, 1.05):
        plant = ExactPlant(P, drives=False)
        push = factor * breakaway
        for _ in range(800):
            plant.advance((push, push), 0.001)
        speeds[factor] = plant.state().qd[0]
        plant.close()
    assert 0 < speeds[0.95] < creep                  # held by friction: creeps
    assert speeds[1.05] > 10 * creep                 # broken away
    # pushed steadily above it, a sled slides where the push equals Coulomb + viscous friction
    plant = ExactPlant(P, drives=False)
    push = P.friction['coulomb'] + 0.5
    for _ in range(1500):
        plant.advance((push, push), 0.001)
    v = plant.state().qd[0]
    assert push == pytest.approx(-friction.force(v), rel=0.01)
    assert v == pytest.approx(0.5 / P.friction['viscous'], rel=0.05)
    plant.close()


def test_state_reports_the_ffrf_layout_and_a_closed_loop():
    plant = ExactPlant(P)
    s = plant.state()
    home = LambdaModel(P, 'plant').home()[0]
    np.testing.assert_allclose(s.q[:4], home[:4], atol=1e-12)
    assert s.q.size == home.size and np.abs(s.q[4:]).max() < 1e-12
    plant.advance((2.0, -1.0), 0.05)
    s = plant.state()
    assert np.all(np.isfinite(s.q)) and np.all(np.isfinite(s.qd))
    arm1, arm2 = plant.centerlines(5)
    # the loop is closed: arm 2's far end is on arm 1 at joint_position
    joint = arm1[0] + (arm1[-1] - arm1[0]) * 0.5
    assert np.linalg.norm(arm2[-1] - joint) < 5e-3
    np.testing.assert_allclose(arm1[-1], s.tip, atol=1e-12)
    with pytest.raises(ValueError, match='finite'):
        plant.advance((math.nan, 0.0), 0.001)
    plant.close()


def numpy_sample(plant: ExactPlant):
    """The sample's definition in numpy, from Exudyn's own nodal outputs: the chord from the
    base joint to the arm's other joint, each arm's deflection relative to it at the ffrf
    model's FE nodes through its modal filter, and the gauges' curvature (r' x r'') / |r'|^3."""
    import exudyn

    from lambda_dynamics.exact_plant import _HermiteArm
    out = exudyn.OutputVariableType
    mbs, p = plant.mbs, plant.params
    betas, rates, etas, eta_rates, curvatures = [], [], [], [], []
    for k, (nodes, joint, length, n) in enumerate((
            (plant.arm_nodes[0], plant.n1_joint, p.arm1_length, plant.n1),
            (plant.arm_nodes[1], plant.n2, p.arm2_length, plant.n2))):
        # nodal [r, r'] and their rates, (2(N+1), 2) each
        z = np.array([mbs.GetNodeOutput(i, out.Coordinates) for i in nodes]).reshape(-1, 2)
        zd = np.array([mbs.GetNodeOutput(i, out.Coordinates_t) for i in nodes]).reshape(-1, 2)
        z = z + np.array([mbs.GetNodeParameter(i, 'referenceCoordinates')
                          for i in nodes]).reshape(-1, 2)
        chord, chord_rate = z[2 * joint] - z[0], zd[2 * joint] - zd[0]
        beta = math.atan2(chord[1], chord[0])
        rate = (chord[0] * chord_rate[1] - chord[1] * chord_rate[0]) / (chord @ chord)
        pr = plant._projection[k]
        herm = _HermiteArm(length, n, pr.x)
        c, s = math.cos(beta), math.sin(beta)
        rot = np.array([[c, s], [-s, c]])                          # rail -> chord frame
        rel, rel_rate = rot @ (herm.pos @ z - z[0]).T, rot @ (herm.pos @ zd - zd[0]).T
        u, w = rel[0] - pr.x, rel[1]
        u_rate, w_rate = rel_rate[0] + rate * rel[1], rel_rate[1] - rate * rel[0]
        t, t_rate = herm.slope @ z, herm.slope @ zd
        theta = np.arctan2(*(rot @ t.T)[::-1])
        theta_rate = (t[:, 0] * t_rate[:, 1] - t[:, 1] * t_rate[:, 0]) / (t * t).sum(1) - rate
        betas.append(beta)
        rates.append(rate)
        etas.append(pr.u @ u + pr.w @ w + pr.theta @ theta)
        eta_rates.append(pr.u @ u_rate + pr.w @ w_rate + pr.theta @ theta_rate)
        gauges = _HermiteArm(length, n, np.array([0.2, 0.5, 0.9]) * length)
        d1, d2 = gauges.slope @ z, gauges.curve @ z
        curvatures.append((d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
                          / np.hypot(d1[:, 0], d1[:, 1]) ** 3)
    return betas, rates, etas, eta_rates, curvatures


def test_the_compiled_sample_is_the_numpy_definition_at_a_large_deflection():
    plant = ExactPlant(P)
    for k in range(150):                     # the sleds driven apart: the arms bend by cm
        plant.advance((20.0 * math.sin(0.04 * k), -20.0 * math.sin(0.04 * k)), 0.001)
    s = plant.state()
    betas, rates, etas, eta_rates, curvatures = numpy_sample(plant)
    assert np.abs(np.concatenate(etas)).max() > 1e-3           # a large deflection (m)
    np.testing.assert_allclose(s.q[2:4], betas, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.qd[2:4], rates, rtol=0, atol=1e-10)
    np.testing.assert_allclose(s.q[4:], np.concatenate(etas), rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.qd[4:], np.concatenate(eta_rates), rtol=0, atol=1e-10)
    for arm in (1, 2):
        length = P.arm1_length if arm == 1 else P.arm2_length
        np.testing.assert_allclose(plant.curvature(arm, np.array([0.2, 0.5, 0.9]) * length),
                                   curvatures[arm - 1], rtol=1e-10, atol=1e-12)
    plant.close()


def test_a_solver_failure_is_a_plant_fault_and_the_plant_stays_stopped():
    from lambda_dynamics.simulation import PlantFault
    plant = ExactPlant(P, drives=False)
    with pytest.raises(PlantFault, match='Newton'):
        plant.advance((1e6, -1e6), 0.001)           # far beyond any drive: Newton fails
    with pytest.raises(PlantFault):
        plant.advance((0.0, 0.0), 0.001)            # stopped until reset
    plant.reset()
    plant.advance((0.0, 0.0), 0.001)
    assert plant.time == pytest.approx(0.001)


def test_locked_sleds_stay_and_a_reset_rebuilds_the_same_plant():
    gravity = P.with_overrides({'gravity': [0.0, -9.81]})
    tips = []
    for resets in (0, 2):
        plant = ExactPlant(gravity, friction=False, drives=False, sleds_locked=True)
        for _ in range(resets):                     # a rebuilt system: no load twice
            plant.advance((0.0, 0.0), 0.01)
            plant.reset()
        for _ in range(100):
            plant.advance((0.0, 0.0), 0.001)
        s = plant.state()
        np.testing.assert_allclose(s.q[:2], P.home, atol=1e-9)      # the sleds are held
        tips.append(s.tip)
        plant.close()
    assert tips[0][1] < P.arm1_length * math.sin(math.radians(60)) - 1e-4   # it sags
    np.testing.assert_allclose(tips[1], tips[0], atol=1e-12)


def test_a_finer_step_integrates_to_the_same_motion():
    """Any step the parameter set allows runs (a 0.25 ms step once overflowed the solver's step
    count and failed at t = 0), and halving it changes the motion by less than 1 %."""
    tips = []
    for step in (P.exact['step'], P.exact['step'] / 2):
        plant = ExactPlant(P.with_overrides({'exact_plant.step': step}), friction=False,
                           drives=False)
        for _ in range(100):
            plant.advance((5.0, -5.0), 0.001)
        assert plant.time == pytest.approx(0.1)
        tips.append(plant.state().tip)
        plant.close()
    moved = np.linalg.norm(tips[0] - ExactPlant(P, friction=False, drives=False).state().tip)
    assert moved > 1e-3 and np.linalg.norm(tips[1] - tips[0]) < 0.01 * moved   # 0.3 %


def test_keeping_the_newton_jacobian_across_periods_gives_the_same_motion():
    """Each period's solver run starts from the previous run's Jacobian (modified Newton
    updates it when it converges too slowly): the motion is the one of recomputing it every
    period, to far below the Newton tolerance's scale, with a fraction of the Jacobians in a
    moderate motion (the tip travels centimetres in 0.4 s; in a violent one, 0.3 m in 0.4 s
    at 20 N, it is updated in most periods anyway)."""
    runs = {}
    for keep in (False, True):
        plant = ExactPlant(P, keep_jacobian=keep)
        tips = []
        for k in range(400):                 # the sleds driven apart and together at 1 Hz
            f = 5.0 * math.sin(2.0 * math.pi * k * 0.001)
            plant.advance((f, -f), 0.001)
            tips.append(plant.state().tip)
        runs[keep] = (np.array(tips), plant.jacobian_updates)
        plant.close()
    (recomputed, every_period), (kept, updates) = runs[False], runs[True]
    assert every_period >= 400
    assert updates < 0.25 * every_period                             # 56 of 400
    assert np.ptp(recomputed, axis=0).max() > 0.02                  # the tip travelled
    np.testing.assert_allclose(kept, recomputed, rtol=0, atol=1e-6)
