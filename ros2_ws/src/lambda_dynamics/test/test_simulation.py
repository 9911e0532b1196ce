"""Time integration: energy, accuracy against solve_ivp, constraint, rigid limit, faults."""
import math

import numpy as np
import pytest

from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import ModelConfig, default_parameters
from lambda_dynamics.simulation import FixedStepIntegrator, PlantFault, simulate_reference


def deflected_start(model, tip_deflection=0.01):
    q_i = model.home()[0][model.independent]
    q_i[2] = tip_deflection
    return q_i, np.zeros(model.n_independent)


def test_energy_is_conserved_without_damping_friction_and_input():
    model = LambdaModel(default_parameters(), ModelConfig('undamped', 4, 2, False, False))
    q_i, qd_i = deflected_start(model)
    q_i[6] = 0.002          # arm 2 deflected too
    sim = FixedStepIntegrator(model, step=1e-4, q_i=q_i, qd_i=qd_i)
    e0 = model.energy(sim.q, sim.qd)
    worst = 0.0
    for _ in range(50):
        sim.advance([0.0, 0.0], 0.1)
        worst = max(worst, abs(model.energy(sim.q, sim.qd) - e0) / e0)
    assert sim.time == pytest.approx(5.0)
    assert worst < 1e-6


def test_loop_constraint_holds_after_every_step():
    model = LambdaModel(default_parameters(), 'plant')
    sim = FixedStepIntegrator(model)
    for k in range(400):
        sim.advance([8.0 * math.sin(0.02 * k), -5.0 * math.cos(0.03 * k)])
        assert np.abs(model.constraint(sim.q)).max() < 1e-10
        np.testing.assert_allclose(model.constraint_jacobian(sim.q) @ sim.qd, 0.0, atol=1e-10)


@pytest.mark.slow
def test_default_step_matches_variable_step_reference():
    """The default fixed step resolves the plant's highest kept mode (113 Hz): tip and
    elastic coordinates agree with a tight solve_ivp solution under a held, changing input."""
    model = LambdaModel(default_parameters(), 'plant')
    q_i, qd_i = deflected_start(model, 0.005)
    q_i[5] = 2e-4           # excite arm 1's 4th (highest) mode
    q_i[7] = 2e-4           # and arm 2's 2nd
    period = 0.001

    def force(t):
        k = math.floor(t / period + 1e-9)
        return np.array([10.0 * math.sin(2 * math.pi * 3 * k * period), 4.0])

    sim = FixedStepIntegrator(model, q_i=q_i, qd_i=qd_i)
    t_eval = np.arange(1, 301) * period
    ref = simulate_reference(model, q_i, qd_i, t_eval[-1], force=force, t_eval=t_eval,
                             rtol=1e-9, atol=1e-12)
    assert ref.success
    errors = []
    for k, t in enumerate(t_eval):
        sim.advance(force(t - period), period)
        errors.append(np.abs(sim.q_i - ref.q_i[k]))
    errors = np.array(errors)
    assert errors[:, :2].max() < 1e-6          # sleds, m
    assert errors[:, 2:].max() < 2e-6          # elastic coordinates, m (amplitudes ~ 1e-4..5e-3)


def test_rigid_limit_follows_rigid_loop_kinematics():
    params = default_parameters()
    stiff = params.with_overrides(
        {'section.youngs_modulus': params.data['section']['youngs_modulus'] * 1e6})
    model = LambdaModel(stiff, ModelConfig('stiff', 2, 1, True, False))
    sim = FixedStepIntegrator(model, step=5e-6)
    worst_deflection = worst_tip = 0.0
    a, L = params.joint_position, params.arm1_length
    for k in range(200):
        t = k * 1e-3
        sim.advance([10.0 * math.sin(2 * math.pi * t), 5.0 * math.sin(4 * math.pi * t)], 1e-3)
        q = sim.q
        deflection = np.linalg.norm(model.tip_position(q) - model.rigid_tip_position(q))
        # analytic rigid kinematics: joint from the circle intersection, tip on that line
        s1, s2 = q[0], q[1]
        d = s2 - s1
        x = (d * d + a * a - params.arm2_length ** 2) / (2 * d)
        joint = np.array([s1 + x, math.sqrt(a * a - x * x)])
        rigid_tip = np.array([s1, 0.0]) + L / a * (joint - np.array([s1, 0.0]))
        worst_deflection = max(worst_deflection, deflection)
        worst_tip = max(worst_tip, np.linalg.norm(model.tip_position(q) - rigid_tip))
    assert worst_deflection < 1e-6
    assert worst_tip < 1e-6


def test_numerical_failure_is_a_plant_fault_and_keeps_the_last_good_state():
    model = LambdaModel(default_parameters(), 'reduced')
    sim = FixedStepIntegrator(model)
    sim.advance([1.0, 1.0], 0.01)
    good_q, good_t = sim.q.copy(), sim.time
    with pytest.raises(ValueError, match='finite'):
        sim.advance([float('nan'), 0.0])
    np.testing.assert_array_equal(sim.q, good_q)
    with pytest.raises(PlantFault, match='loop'):
        sim.advance([-60.0, 60.0], 2.0)      # drives the sleds apart until the loop opens
    np.testing.assert_array_equal(sim.q, good_q)   # the failed call left the state untouched
    assert sim.time == good_t


def python_rk4(model, q, v, b1, b2, u, h, n_steps):
    """The integrator's steps written with the generated Python functions (checked against the
    model in test_codegen): classic RK4, the loop solved after every step."""
    acc, hh, h6 = model.fast.accelerations, 0.5 * h, h / 6.0
    for _ in range(n_steps):
        a1, b1, b2 = acc(q, v, u[0], u[1], b1, b2)
        q2, v2 = [x + hh * d for x, d in zip(q, v)], [x + hh * d for x, d in zip(v, a1)]
        a2 = acc(q2, v2, u[0], u[1], b1, b2)[0]
        q3, v3 = [x + hh * d for x, d in zip(q, v2)], [x + hh * d for x, d in zip(v, a2)]
        a3 = acc(q3, v3, u[0], u[1], b1, b2)[0]
        q4, v4 = [x + h * d for x, d in zip(q, v3)], [x + h * d for x, d in zip(v, a3)]
        a4 = acc(q4, v4, u[0], u[1], b1, b2)[0]
        q = [x + h6 * (d1 + 2.0 * (d2 + d3) + d4) for x, d1, d2, d3, d4 in zip(q, v, v2, v3, v4)]
        v = [x + h6 * (d1 + 2.0 * (d2 + d3) + d4) for x, d1, d2, d3, d4 in zip(v, a1, a2, a3, a4)]
        b1, b2 = model.solve_loop(q[0], q[1], b1, b2)
    return q, v, b1, b2


@pytest.mark.parametrize('config', ['plant', 'reduced'])
def test_compiled_kernel_steps_as_the_generated_python(config):
    """The compiled kernel computes the same steps as the generated Python code, to round-off,
    over 300 periods of a changing force (friction on: the plant's default)."""
    model = LambdaModel(default_parameters(), config)
    q_i, qd_i = deflected_start(model, 0.005)
    sim = FixedStepIntegrator(model, q_i=q_i, qd_i=qd_i)
    q, v, b1, b2 = sim.q_i.tolist(), sim.qd_i.tolist(), float(sim.q[2]), float(sim.q[3])
    for k in range(300):
        u = (8.0 * math.sin(0.02 * k), -5.0 * math.cos(0.03 * k))
        sim.advance(u, 0.001)
        q, v, b1, b2 = python_rk4(model, q, v, b1, b2, u, sim.step, 2)
    np.testing.assert_allclose(sim.q_i, q, rtol=0.0, atol=1e-13)
    np.testing.assert_allclose(sim.qd_i, v, rtol=0.0, atol=1e-11)
    np.testing.assert_allclose(sim.q[2:4], [b1, b2], rtol=0.0, atol=1e-13)
    np.testing.assert_allclose(sim.qd[2:4], model.dependent_rates(b1, b2, v[0], v[1]),
                               rtol=1e-12, atol=0.0)
    assert np.abs(sim.qd_i).max() > 0.05          # the robot moved


def test_diverging_integration_is_a_plant_fault():
    """A step far too long for the arms' modes: the kernel stops at the first step beyond
    the divergence bounds and the state stays where it was."""
    model = LambdaModel(default_parameters(), 'plant')
    sim = FixedStepIntegrator(model, step=0.01, q_i=deflected_start(model)[0])
    start = sim.q.copy()
    with pytest.raises(PlantFault, match=r'integration diverged at t = 0\.0\d0000 s'):
        sim.advance([0.0, 0.0], 2.0)
    np.testing.assert_array_equal(sim.q, start)
    assert sim.time == 0.0


@pytest.mark.slow
def test_kernel_source_is_cached_under_the_cache_root(tmp_path, monkeypatch):
    """The kernel's source is written under the cache root with numba's cache beside it; a
    cache root that cannot be written still gives a working kernel (compiled from a temporary
    directory)."""
    from lambda_dynamics.codegen import compile_kernels
    monkeypatch.setenv('LAMBDA_CACHE_DIR', str(tmp_path / 'cache'))
    model = LambdaModel(default_parameters(), ModelConfig('cached', 1, 1, True, False))
    compile_kernels(model.invariants)
    sources = list((tmp_path / 'cache' / 'kernels').glob('lambda_kernel_*.py'))
    assert len(sources) == 1 and '# configuration cached' in sources[0].read_text()
    assert list((tmp_path / 'cache' / 'kernels' / '__pycache__').glob('*.nbi'))
    blocked = tmp_path / 'not_a_directory'
    blocked.write_text('')
    monkeypatch.setenv('LAMBDA_CACHE_DIR', str(blocked))
    model = LambdaModel(default_parameters(), ModelConfig('uncached', 1, 1, True, False))
    sim = FixedStepIntegrator(model, q_i=deflected_start(model)[0])
    q, v, b1, b2 = sim.q_i.tolist(), sim.qd_i.tolist(), float(sim.q[2]), float(sim.q[3])
    sim.advance([1.0, -1.0], 0.01)
    expected = python_rk4(model, q, v, b1, b2, (1.0, -1.0), sim.step, 20)
    assert not blocked.read_text()
    np.testing.assert_allclose(sim.q_i, expected[0], rtol=0.0, atol=1e-13)
