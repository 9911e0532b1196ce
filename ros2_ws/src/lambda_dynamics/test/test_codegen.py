"""The generated dynamics (codegen) is the one definition of the formulas: its forms (Python on
floats, numpy element-wise, the numba kernels, the full-coordinate terms of the model's API)
agree with each other at random states. (Against independent computations: test_model.)"""
import math

import numpy as np
import pytest

from lambda_dynamics.codegen import KERNEL_OK
from lambda_dynamics.friction import Friction
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters

PARAMS = default_parameters()
CONFIGS = {
    'plant': (PARAMS, 'plant'),
    'reduced': (PARAMS, 'reduced'),
    'plant with gravity and friction': (PARAMS.with_overrides(
        {'gravity': [0.4, -9.81], 'sleds.friction.enabled': True}), 'plant'),
}


@pytest.fixture(scope='module', params=list(CONFIGS))
def model(request):
    return LambdaModel(*CONFIGS[request.param])


def random_states(model, count, seed=30):
    """``count`` admissible states (q, qd), (n,) each, consistent with the loop, away from the
    singular (aligned) arms; sled rates up to ~1 m/s and a few near rest (friction's tanh)."""
    rng = np.random.default_rng(seed)
    states = []
    while len(states) < count:
        s1 = rng.uniform(-0.45, 0.3)
        s2 = s1 + rng.uniform(0.12, 0.62)
        q_i = np.r_[s1, s2, rng.normal(scale=0.02, size=model.n_independent - 2)]
        qd_i = rng.normal(scale=0.5, size=model.n_independent)
        qd_i[:2] *= 10.0 ** rng.uniform(-3, 0, size=2)
        q, qd = model.complete(q_i, qd_i)
        if s2 <= 0.65 and abs(math.sin(q[2] - q[3])) > 0.2:
            states.append((q, qd))
    return states


def test_blocks_on_floats_and_on_arrays_agree(model):
    states = random_states(model, 40)
    q = np.array([s[0] for s in states]).T               # (n, N)
    qd = np.array([s[1] for s in states]).T
    at = model.fast.blocks_at(list(q[model.independent]), list(qd[model.independent]),
                              q[2], q[3])
    for i, (qi, qdi) in enumerate(states):
        b = model.fast.blocks(qi[model.independent].tolist(), qdi[model.independent].tolist(),
                              float(qi[2]), float(qi[3]))
        for name in ('a00', 'a01', 'a11', 'fs0', 'fs1', 'w1', 'w2'):
            assert getattr(b, name) == pytest.approx(at[name][i], rel=1e-12, abs=1e-14), name
        for rows, name in ((b.row0, 'pa'), (b.row1, 'pb'), (b.fe, 'fe')):
            np.testing.assert_allclose(rows, [r[i] for r in at[name]], rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal([b.b1, b.b2], qi[2:4])   # consistent: no Newton step


def test_python_and_compiled_accelerations_and_loop_solves_agree(model):
    rng = np.random.default_rng(31)
    for q, qd in random_states(model, 40):
        qi, qdi = q[model.independent], qd[model.independent]
        u0, u1 = rng.normal(scale=10.0, size=2)
        b1, b2 = q[2] + 0.01, q[3] - 0.02                    # a warm start a few steps away
        qdd, p1, p2 = model.fast.accelerations(qi.tolist(), qdi.tolist(), u0, u1, b1, b2)
        status, kqdd, k1, k2 = model.kernels.accelerations(qi, qdi, u0, u1, b1, b2)
        assert status == KERNEL_OK
        np.testing.assert_allclose(kqdd, qdd, rtol=1e-13, atol=1e-12)
        assert (k1, k2) == pytest.approx((p1, p2), abs=1e-15)
        assert model.solve_loop(qi[0], qi[1], b1, b2) == (p1, p2)
        np.testing.assert_allclose([p1, p2], q[2:4], atol=1e-12)


def test_rates_and_the_loop_jacobians_agree_between_forms(model):
    for q, qd in random_states(model, 20):
        g0, g1 = model.rate_gains(np.array([q[2]]), np.array([q[3]]))        # arrays
        J = model.velocity_map(q)                                           # terms
        np.testing.assert_allclose(J[2:4, :2], [[g0[0], -g0[0]], [g1[0], -g1[0]]], rtol=1e-14)
        w = model.dependent_rates(q[2], q[3], qd[0], qd[1])                 # floats
        b = model.fast.blocks(q[model.independent].tolist(), qd[model.independent].tolist(),
                              float(q[2]), float(q[3]))
        assert w == (b.w1, b.w2)
        np.testing.assert_allclose(J @ qd[model.independent], qd, rtol=1e-13, atol=1e-15)
        # C J_c = 0 and C b'' + c'' = 0: the loop's Jacobian, G and b'' of one definition
        C = model.constraint_jacobian(q)
        np.testing.assert_allclose(C @ J, 0.0, atol=1e-14)
        np.testing.assert_allclose(C @ model.acceleration_offset(q, qd),
                                   -model.constraint_local_acceleration(q, qd), atol=1e-13)


def test_the_friction_law_is_the_same_in_every_form():
    """Friction.force (the exact plant's), the generated dynamics of the ffrf plant (floats,
    arrays, compiled) and the documented formula."""
    law = Friction.from_parameters(PARAMS.friction)
    v = np.concatenate([np.linspace(-0.2, 0.2, 801), np.linspace(-5e-3, 5e-3, 401), [0.0]])
    x = v / law.stribeck_velocity
    documented = -(law.viscous * v + (law.coulomb + (law.static - law.coulomb) * np.exp(-x * x))
                   * np.tanh(v / law.smoothing_velocity))
    scalar = np.array([law.force(float(s)) for s in v])
    np.testing.assert_allclose(scalar, documented, rtol=1e-14, atol=1e-15)
    # breakaway_force's curve (the law on arrays) peaks where the scalar law's does
    first_peak = np.max(-scalar[(v >= 0) & (v <= law.stribeck_velocity)])
    assert law.breakaway_force() == pytest.approx(first_peak, rel=1e-4)
    # no gravity: the sleds' applied forces are the friction alone
    friction_only = LambdaModel(PARAMS.with_overrides({'sleds.friction.enabled': True}), 'plant')
    for q, qd in random_states(friction_only, 20):
        assert friction_only.applied_forces(q, qd)[:2].tolist() == [law.force(qd[0]),
                                                                   law.force(qd[1])]
    # with gravity: the loop-free sled forces are the frictionless model's plus the friction,
    # on floats, on arrays and in the kernel (whose accelerations are the frictionless model's
    # under an input equal to the friction)
    params = CONFIGS['plant with gravity and friction'][0]
    on = LambdaModel(params, 'plant')
    off = LambdaModel(params.with_overrides({'sleds.friction.enabled': False}), 'plant')
    for q, qd in random_states(on, 20):
        qi, qdi, b1, b2 = q[on.independent], qd[on.independent], float(q[2]), float(q[3])
        friction = [law.force(qd[0]), law.force(qd[1])]
        blocks = [m.fast.blocks(qi.tolist(), qdi.tolist(), b1, b2) for m in (on, off)]
        np.testing.assert_allclose([blocks[0].fs0 - blocks[1].fs0, blocks[0].fs1 - blocks[1].fs1],
                                   friction, rtol=1e-12, atol=1e-12)
        at = [m.fast.blocks_at([np.array([x]) for x in qi], [np.array([x]) for x in qdi],
                               np.array([b1]), np.array([b2])) for m in (on, off)]
        np.testing.assert_allclose([at[0]['fs0'][0] - at[1]['fs0'][0],
                                    at[0]['fs1'][0] - at[1]['fs1'][0]], friction,
                                   rtol=1e-12, atol=1e-12)
        status_on, qdd_on, _, _ = on.kernels.accelerations(qi, qdi, 0.0, 0.0, b1, b2)
        status_off, qdd_off, _, _ = off.kernels.accelerations(qi, qdi, *friction, b1, b2)
        assert status_on == status_off == KERNEL_OK
        np.testing.assert_allclose(qdd_on, qdd_off, rtol=1e-10, atol=1e-10)
