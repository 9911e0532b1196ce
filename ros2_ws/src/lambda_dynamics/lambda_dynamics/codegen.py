"""The dynamics of one configuration written once, as generated straight-line code.

Every formula of the equations of motion is one builder of statements below: the loop
constraint c(q) (``_closure_lines``), its Jacobian C_d and determinant (``_CD``, ``_det``), the
position solve (``_newton_lines``), G and the chord rates (``_gain_lines``, ``_rate_lines``),
c'' and b'' (``_offset_lines``), each arm's entries of M, k and g (``_arm_lines``), each elastic
coordinate's (``_elastic_terms``), the loop-free form built from them (``_sled_row_lines``,
``_elastic_row_lines``) and its solve (``_schur_lines``); the sled friction is
``Friction.expression``. Every loop over elastic coordinates is unrolled and every invariant
inlined as a literal: for the 1 kHz loop the fixed cost of Python calls, loops and list
building dominates the arithmetic of a handful of coordinates. The same statements are emitted
into every form, so the forms cannot drift apart:

- Python on floats and numpy element-wise (``generate_source``, compiled with ``exec`` by
  ``compile_fast_path``): the ``FastPath`` of :class:`lambda_dynamics.model.LambdaModel`,
  whose full-coordinate API (M, k, g, c, C, J_c, b'') is assembled from ``terms``;
- machine code (``kernel_source``, compiled by numba by ``compile_kernels``): the plant's RK4
  steps and the observer's accelerations.

The functions of ``generate_source`` (on Python floats unless said; q_i, qd_i sequences of
length n_i; angles in rad, rates in rad/s)::

    blocks(q_i, qd_i, b1, b2) -> LoopFreeBlocks
        Mbar = [[a00, a01, row0], [a01, a11, row1], [row0^T, row1^T, diag(mu)]],
        fbar = [fs0, fs1, fe], the solved dependent coordinates (b1, b2), their rates (w1, w2)
    accelerations(q_i, qd_i, u0, u1, b1, b2) -> (qdd, b1, b2)
        q_i'' from the Schur complement of the diagonal elastic block
    blocks_at(q_i, qd_i, b1, b2) -> dict
        element-wise on numpy arrays (many samples at once, e.g. along a trajectory), for given
        consistent (b1, b2): the blocks as named above (elastic rows 'pa', 'pb', forces 'fe'),
        the rates w1, w2, G's entries g0, g1 and b'' of the dependent coordinates, bb0 and bb1
    solve_loop(s1, s2, b1, b2) -> (b1, b2)
        the chord angles closing the loop at sled positions s1, s2 (m)
    rate_gains(b1, b2) -> (g0, g1)
        G = [[g0, -g0], [g1, -g1]] (beta' = G s'); element-wise on numpy arrays
    dependent_rates(b1, b2, sd1, sd2) -> (w1, w2)
        the chord rates at sled rates sd1, sd2 (m/s)
    terms(q, qd) -> dict
        at full coordinates q, qd (n,): the entries of M (msb, mbb per arm, mse per elastic
        coordinate), k (ks, kb; ke), g (gs, gb; ge), c(q) ('c'), C_d ('cd', row by row), G
        ('g'), c'' ('gam') and b'' ('bb'), all at the chord rates qd[2:4] as given

(b1, b2) on input warm-start the Newton solve of c(q) = 0 (blocks, accelerations, solve_loop).

The kernel's source is written to the cache directory (lambda_dynamics.cache, ``kernels/``)
under its hash, so that numba's on-disk cache of the compiled code serves every later process;
every formula is inlined in that source, so a change of any of them is a new kernel.
"""
from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import sys
import tempfile
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from .cache import cache_root
from .invariants import ModelInvariants
from .loop_closure import (
    NEWTON_TOLERANCE,
    SINGULAR_SIN,
    not_closed_error,
    singular_error,
)

# status returned by the kernels (compile_kernels)
KERNEL_OK, KERNEL_SINGULAR, KERNEL_NOT_CLOSED, KERNEL_DIVERGED = 0, 1, 2, 3


def loop_solve_error(status: int, s1: float, s2: float, b1: float, b2: float) -> ValueError:
    """The error of a kernel's failed position solve (status KERNEL_SINGULAR or
    KERNEL_NOT_CLOSED) at sleds s1, s2 (m) with the iterate b1, b2 (rad)."""
    if status == KERNEL_SINGULAR:
        return singular_error(s1, s2, b1, b2)
    return not_closed_error(s1, s2)


class LoopFreeBlocks(NamedTuple):
    """Blocks of the loop-free form at one state (Python floats; lists over elastic coordinates).

    Mbar = [[a00, a01, row0], [a01, a11, row1], [row0^T, row1^T, diag(mu)]] (kg, kg m),
    fbar = [fs0, fs1, fe] (N), the solved chord angles b1, b2 (rad) and their rates w1, w2
    (rad/s).
    """

    a00: float
    a01: float
    a11: float
    row0: list
    row1: list
    fs0: float
    fs1: float
    fe: list
    b1: float
    b2: float
    w1: float
    w2: float


class FastPath(NamedTuple):
    """The compiled functions of one configuration (see the module docstring): on Python
    floats, except blocks_at and rate_gains (element-wise on numpy arrays)."""

    blocks: Callable
    accelerations: Callable
    blocks_at: Callable
    solve_loop: Callable
    rate_gains: Callable
    dependent_rates: Callable
    terms: Callable


def _lit(x: float) -> str:
    return repr(float(x))


_TRIG = 'c1 = cos(b1); n1 = sin(b1); c2 = cos(b2); n2 = sin(b2)'
_IND = '    '


def _indent(lines: list[str], depth: int = 1) -> list[str]:
    return [_IND * depth + line for line in lines]


# --- the loop: c(q) = r_sled1 + A(beta1) [a, 0] - r_sled2 - A(beta2) [l2, 0] = 0 -------------
# (a: arm 1's joint position, l2: arm 2's length; in terms of c1, n1, c2, n2 = cos, sin of the
# chord angles, s1, s2 the sleds, w1, w2 the chord rates)

def _closure_lines(a: float, l2: float) -> list[str]:
    """c(q) = (res1, res2) in m."""
    return [f'res1 = s1 + {_lit(a)} * c1 - s2 - {_lit(l2)} * c2',
            f'res2 = {_lit(a)} * n1 - {_lit(l2)} * n2']


_CD = ('cd00', 'cd01', 'cd10', 'cd11')
_SIN_REL = 'n1 * c2 - c1 * n2'          # sin(beta1 - beta2)


def _cd(a: float, l2: float, name: str, sign: float = 1.0) -> str:
    """Entry ``name`` (of _CD) of C_d = dc/d(beta1, beta2) = [[cd00, cd01], [cd10, cd11]] (m),
    times ``sign``, as an expression in c1, n1, c2, n2: inlined where it is used. (C_s = dc/ds =
    [[1, -1], [0, 0]] and dc/d eta = 0, the body frames being chord frames.)"""
    coefficient, factor = {'cd00': (-a, 'n1'), 'cd01': (l2, 'n2'),
                           'cd10': (a, 'c1'), 'cd11': (-l2, 'c2')}[name]
    return f'{_lit(sign * coefficient)} * {factor}'


def _det(a: float, l2: float, sin_rel: str = 'sin_rel') -> str:
    """det C_d = a l2 sin(beta1 - beta2) (m^2); ``sin_rel`` the expression of the sine."""
    return f'{_lit(a * l2)} * {sin_rel}'


def _newton_lines(a: float, l2: float, fail: str | None = None) -> list[str]:
    """Newton's method for c(q) = 0, warm-started at (b1, b2); leaves c1, n1, c2, n2 of the
    solution.

    fail: None raises the loop-closure errors (Python); else the statement returning a failure,
    with ``{status}`` for KERNEL_SINGULAR or KERNEL_NOT_CLOSED (compiled kernel: no messages)."""
    singular = ('raise singular_error(s1, s2, b1, b2)' if fail is None
                else fail.format(status=KERNEL_SINGULAR))
    not_closed = ('raise not_closed_error(s1, s2)' if fail is None
                  else fail.format(status=KERNEL_NOT_CLOSED))
    return [
        'for _ in range(30):',
        *_indent([_TRIG, *_closure_lines(a, l2)]),
        f'    if abs(res1) + abs(res2) < {_lit(NEWTON_TOLERANCE)}:',
        '        break',
        f'    sin_rel = {_SIN_REL}',
        f'    if abs(sin_rel) < {_lit(SINGULAR_SIN)}:',
        f'        {singular}',
        f'    det = {_det(a, l2)}',
        # the step C_d^-1 c, by the adjugate of C_d
        f'    b1 -= ({_cd(a, l2, "cd11")} * res1 - {_cd(a, l2, "cd01")} * res2) / det',
        f'    b2 -= ({_cd(a, l2, "cd10", -1.0)} * res1 - {_cd(a, l2, "cd00", -1.0)} * res2) / det',
        'else:',
        f'    {not_closed}',
    ]


def _gain_lines(a: float, l2: float) -> list[str]:
    """det and G = -C_d^-1 C_s = [[g0, -g0], [g1, -g1]] (beta' = G s', rad/m)."""
    return [f'det = {_det(a, l2, f"({_SIN_REL})")}', f'g0 = {_cd(a, l2, "cd11", -1.0)} / det',
            f'g1 = {_cd(a, l2, "cd10")} / det']


def _rate_lines() -> list[str]:
    """The chord rates w1, w2 from G and the sled rates sd1, sd2."""
    return ['rel = sd1 - sd2', 'w1 = g0 * rel', 'w2 = g1 * rel']


def _offset_lines(a: float, l2: float) -> list[str]:
    """c'' = C' q' = (gam1, gam2) (m/s^2) from the chord rates, and b'' = -C_d^-1 c'' of the
    chord angles (bb0, bb1; rad/s^2; the rows of -adj(C_d) are l2 [c2, n2] and a [c1, n1])."""
    return [f'gam1 = {_lit(-a)} * c1 * w1 * w1 + {_lit(l2)} * c2 * w2 * w2',
            f'gam2 = {_lit(-a)} * n1 * w1 * w1 + {_lit(l2)} * n2 * w2 * w2',
            f'bb0 = {_lit(l2)} * (c2 * gam1 + n2 * gam2) / det',
            f'bb1 = {_lit(a)} * (c1 * gam1 + n1 * gam2) / det']


# --- the bodies ----------------------------------------------------------------------------
#
# The arms' shape functions are modal (M_ee, K_ee, D_ee diagonal) and purely transverse
# (S = [0; phi(x)]), so of the general floating-frame invariants only m, S0 = [S0x, 0], J0,
# sigma = int phi dm, s_omega = int x phi dm and the modal masses mu remain: s_x, S_tilde and
# the axial row of S_bar vanish (checked by LambdaModel). Per arm k, with c = cos(beta_k),
# s = sin(beta_k), w = beta_k', e = eta_k:
#   M[s,s] = m_sled + m, M[s,beta] = -s S0x - c sigma.e, M[s,eta] = -s sigma,
#   M[beta,beta] = J0 + sum mu e^2, M[beta,eta] = s_omega, M[eta,eta] = diag(mu)
#   k[s] = -w^2 (c S0x - s sigma.e) - 2 w c sigma.e',  k[beta] = 2 w sum mu e e',
#   k[eta] = -w^2 mu e
#   g[s] = (m_sled + m) g_x + friction(s'), g[beta] = M[s,beta] g_x + (c S0x - s sigma.e) g_y,
#   g[eta] = -kappa e - delta e' + sigma (c g_y - s g_x)

# names of the per-arm quantities in the generated code: cos, sin of beta_k, its rate, the entry
# of G and of b'' that belong to arm k
_COS, _SIN, _RATE, _G, _BB = ('c1', 'c2'), ('n1', 'n2'), ('w1', 'w2'), ('g0', 'g1'), ('bb0', 'bb1')


def _total(terms) -> str:
    return ' + '.join(terms) if terms else '0.0'


def _arm_lines(inv: ModelInvariants, k: int) -> list[str]:
    """Arm k's entries of M (msb, mbb), k (ks, kb) and g (gs, gb), with sigma.e (se)."""
    arm = inv.arms[k]
    gx, gy = inv.gravity
    s0x, j0 = arm.first_moment_x, arm.inertia
    mine = [(j, el) for j, el in enumerate(inv.elastic) if el.arm == k]
    c, s, w = _COS[k], _SIN[k], _RATE[k]
    if mine:
        lines = [
            f'se{k} = {_total([f"{_lit(el.sigma)} * e{j}" for j, el in mine])}',
            f'sed{k} = {_total([f"{_lit(el.sigma)} * ed{j}" for j, el in mine])}',
            f'mee{k} = {_total([f"{_lit(el.modal_mass)} * e{j} * e{j}" for j, el in mine])}',
            f'meed{k} = {_total([f"{_lit(el.modal_mass)} * e{j} * ed{j}" for j, el in mine])}',
            f'msb{k} = {_lit(-s0x)} * {s} - {c} * se{k}',
            f'mbb{k} = {_lit(j0)} + mee{k}',
            f'ks{k} = -{w} * {w} * ({_lit(s0x)} * {c} - {s} * se{k})'
            f' - 2.0 * {w} * {c} * sed{k}',
            f'kb{k} = 2.0 * {w} * meed{k}',
        ]
    else:  # rigid arm
        lines = [f'se{k} = 0.0', f'msb{k} = {_lit(-s0x)} * {s}', f'mbb{k} = {_lit(j0)}',
                 f'ks{k} = -{w} * {w} * {_lit(s0x)} * {c}', f'kb{k} = 0.0']
    if gx or gy:
        lines += [f'gs{k} = {_lit(arm.sled_arm_mass * gx)}',
                  f'gb{k} = ({_lit(-s0x)} * {s} - {c} * se{k}) * {_lit(gx)}'
                  f' + ({_lit(s0x)} * {c} - {s} * se{k}) * {_lit(gy)}']
    else:
        lines += [f'gs{k} = 0.0', f'gb{k} = 0.0']
    if inv.friction is not None:
        lines.append(f'gs{k} += {inv.friction.expression(("sd1", "sd2")[k])}')
    return lines


def _elastic_terms(inv: ModelInvariants, j: int) -> dict[str, str]:
    """Elastic coordinate j's entries as expressions: of M against its arm's sled (mse), of k
    (ke, and its negative: centrifugal) and of g (ge)."""
    el = inv.elastic[j]
    gx, gy = inv.gravity
    s, c, w = _SIN[el.arm], _COS[el.arm], _RATE[el.arm]
    grav = f' + {_lit(el.sigma)} * ({c} * {_lit(gy)} - {s} * {_lit(gx)})' if gx or gy else ''
    centrifugal = f'{w} * {w} * {_lit(el.modal_mass)} * e{j}'    # -ke
    return {'mse': f'{_lit(-el.sigma)} * {s}', 'ke': f'-{centrifugal}',
            'centrifugal': centrifugal,
            'ge': f'{_lit(-el.modal_stiffness)} * e{j} - {_lit(el.modal_damping)} * ed{j}{grav}'}


def _body_lines(inv: ModelInvariants, solve_loop: bool = True,
                fail: str | None = None) -> list[str]:
    """Statements computing the blocks; names as in the module docstring.

    solve_loop=False: (b1, b2) are taken as given (consistent with q_i) and no Newton iteration
    runs, so the statements are pure arithmetic and work element-wise on numpy arrays.
    fail: how a failed position solve ends (see _newton_lines).
    """
    n_e = len(inv.elastic)
    a, l2 = inv.joint_position, inv.arm2_length
    lines = [
        's1 = q_i[0]', 's2 = q_i[1]', 'sd1 = qd_i[0]', 'sd2 = qd_i[1]',
        *[f'e{j} = q_i[{2 + j}]' for j in range(n_e)],
        *[f'ed{j} = qd_i[{2 + j}]' for j in range(n_e)],
    ]
    lines += _newton_lines(a, l2, fail) if solve_loop else [_TRIG]
    lines += _gain_lines(a, l2) + _rate_lines() + _offset_lines(a, l2)
    for k in range(2):
        lines += _arm_lines(inv, k)
    lines += _sled_row_lines(inv)
    for j in range(n_e):
        lines += _elastic_row_lines(inv, j)
    return lines


def _sled_row_lines(inv: ModelInvariants) -> list[str]:
    """The sled rows of Mbar (a00, a01, a11) and fbar (fs0, fs1)."""
    return [
        'fb0 = gb0 - kb0 - mbb0 * bb0', 'fb1 = gb1 - kb1 - mbb1 * bb1',
        'fs0 = gs0 - ks0 - msb0 * bb0 + g0 * fb0 + g1 * fb1',
        'fs1 = gs1 - ks1 - msb1 * bb1 - g0 * fb0 - g1 * fb1',
        'gbg = g0 * g0 * mbb0 + g1 * g1 * mbb1',
        f'a00 = {_lit(inv.arms[0].sled_arm_mass)} + 2.0 * msb0 * g0 + gbg',
        'a01 = -msb0 * g0 + msb1 * g1 - gbg',
        f'a11 = {_lit(inv.arms[1].sled_arm_mass)} - 2.0 * msb1 * g1 + gbg',
    ]


def _elastic_row_lines(inv: ModelInvariants, j: int) -> list[str]:
    """Elastic coordinate j's row of Mbar (pa, pb against the sleds) and of fbar (fe)."""
    el = inv.elastic[j]
    k = el.arm
    t = _elastic_terms(inv, j)
    g, bb, s_omega = _G[k], _BB[k], _lit(el.s_omega)
    return [
        f'pa{j} = {t["mse"] + " + " if k == 0 else ""}{g} * {s_omega}',
        f'pb{j} = {t["mse"] + " - " if k == 1 else "-"}{g} * {s_omega}',
        f'fe{j} = {t["ge"]} + {t["centrifugal"]} - {s_omega} * {bb}',
    ]


def _schur_lines(inv: ModelInvariants, kernel: bool = False) -> list[str]:
    """q_i'' from the Schur complement; returned as (list, b1, b2), in the kernel as
    (tuple, KERNEL_OK, b1, b2)."""
    L = ['rhs0 = fs0 + u0', 'rhs1 = fs1 + u1']
    for j, el in enumerate(inv.elastic):
        inv_mu = _lit(1.0 / el.modal_mass)
        L += [f'x = pa{j} * {inv_mu}', f'y = pb{j} * {inv_mu}',
              f'a00 -= x * pa{j}', f'a01 -= x * pb{j}', f'a11 -= y * pb{j}',
              f'rhs0 -= x * fe{j}', f'rhs1 -= y * fe{j}']
    L += ['det = a00 * a11 - a01 * a01',
          'sdd0 = (a11 * rhs0 - a01 * rhs1) / det',
          'sdd1 = (a00 * rhs1 - a01 * rhs0) / det']
    elastic = [f'(fe{j} - pa{j} * sdd0 - pb{j} * sdd1) * {_lit(1.0 / el.modal_mass)}'
               for j, el in enumerate(inv.elastic)]
    values = f'sdd0, sdd1{"".join(", " + e for e in elastic)}'
    L.append(f'return ({values}), {KERNEL_OK}, b1, b2' if kernel else f'return [{values}], b1, b2')
    return L


def _terms_lines(inv: ModelInvariants) -> list[str]:
    """The body of ``terms(q, qd)`` (see the module docstring)."""
    n_e = len(inv.elastic)
    a, l2 = inv.joint_position, inv.arm2_length
    lines = ['s1 = q[0]', 's2 = q[1]', 'b1 = q[2]', 'b2 = q[3]',
             'sd1 = qd[0]', 'sd2 = qd[1]', 'w1 = qd[2]', 'w2 = qd[3]',
             *[f'e{j} = q[{4 + j}]' for j in range(n_e)],
             *[f'ed{j} = qd[{4 + j}]' for j in range(n_e)],
             _TRIG, *_closure_lines(a, l2), *_gain_lines(a, l2), *_offset_lines(a, l2),
             *[f'{name} = {_cd(a, l2, name)}' for name in _CD],
             *_arm_lines(inv, 0), *_arm_lines(inv, 1)]
    elastic = [_elastic_terms(inv, j) for j in range(n_e)]
    entries = {'c': 'res1, res2', 'cd': 'cd00, cd01, cd10, cd11', 'g': 'g0, g1',
               'gam': 'gam1, gam2', 'bb': 'bb0, bb1',
               **{name: f'{name}0, {name}1' for name in ('msb', 'mbb', 'ks', 'kb', 'gs', 'gb')},
               **{name: ', '.join(t[name] for t in elastic) for name in ('mse', 'ke', 'ge')}}
    return lines + ['return {' + ', '.join(f"'{k}': [{v}]" for k, v in entries.items()) + '}']


def generate_source(inv: ModelInvariants) -> str:
    """Source text of the FastPath functions for one configuration (for inspection and
    compile)."""
    n_e = len(inv.elastic)
    a, l2 = inv.joint_position, inv.arm2_length
    body = _body_lines(inv)
    rows = ', '.join(f'pa{j}' for j in range(n_e))
    rows1 = ', '.join(f'pb{j}' for j in range(n_e))
    forces = ', '.join(f'fe{j}' for j in range(n_e))
    names = ['a00', 'a01', 'a11', 'fs0', 'fs1', 'w1', 'w2', 'g0', 'g1', 'bb0', 'bb1']
    functions = {
        'blocks(q_i, qd_i, b1, b2)': body + [
            f'return LoopFreeBlocks(a00, a01, a11, [{rows}], [{rows1}], fs0, fs1, [{forces}], '
            'b1, b2, w1, w2)'],
        'accelerations(q_i, qd_i, u0, u1, b1, b2)': body + _schur_lines(inv),
        'blocks_at(q_i, qd_i, b1, b2)': _body_lines(inv, solve_loop=False) + [
            'return {' + ', '.join(f"'{k}': {k}" for k in names)
            + f", 'pa': [{rows}], 'pb': [{rows1}], 'fe': [{forces}]" + '}'],
        'solve_loop(s1, s2, b1, b2)': _newton_lines(a, l2) + ['return b1, b2'],
        'rate_gains(b1, b2)': [_TRIG, *_gain_lines(a, l2), 'return g0, g1'],
        'dependent_rates(b1, b2, sd1, sd2)': [_TRIG, *_gain_lines(a, l2), *_rate_lines(),
                                              'return w1, w2'],
        'terms(q, qd)': _terms_lines(inv),
    }
    return '\n\n\n'.join('\n'.join([f'def {head}:', *_indent(lines)])
                         for head, lines in functions.items()) + '\n'


def compile_fast_path(inv: ModelInvariants) -> FastPath:
    """Compile the generated functions (see FastPath): on Python floats, and on numpy arrays of
    any shape for blocks_at (no position solve, (b1, b2) given) and rate_gains."""
    code = compile(generate_source(inv), f'<lambda_dynamics generated: {inv.name}>', 'exec')
    scalar = {'cos': math.cos, 'sin': math.sin, 'tanh': math.tanh, 'exp': math.exp,
              'LoopFreeBlocks': LoopFreeBlocks, 'singular_error': singular_error,
              'not_closed_error': not_closed_error}
    vector = dict(scalar, cos=np.cos, sin=np.sin, tanh=np.tanh, exp=np.exp)
    exec(code, scalar)  # noqa: S102 - source generated above from numbers only
    exec(code, vector)  # noqa: S102
    return FastPath(scalar['blocks'], scalar['accelerations'], vector['blocks_at'],
                    scalar['solve_loop'], vector['rate_gains'], scalar['dependent_rates'],
                    scalar['terms'])


# advance(q, qd, u0, u1, h, n_steps, time, position_limit, velocity_limit)
#   -> (status, q, qd, time, s1, s2, b1, b2)
_KERNEL_SIGNATURE = ('Tuple((int64, float64[::1], float64[::1], float64, float64, float64, '
                     'float64, float64))(float64[::1], float64[::1], float64, float64, float64, '
                     'int64, float64, float64, float64)')


# accelerations(q_i, qd_i, u0, u1, b1, b2) -> (status, q_i'', b1, b2)
_ACCELERATIONS_SIGNATURE = ('Tuple((int64, float64[::1], float64, float64))(float64[::1], '
                            'float64[::1], float64, float64, float64, float64)')


class Kernels(NamedTuple):
    """The compiled functions of one configuration (``compile_kernels``; see kernel_source)."""

    advance: Callable
    accelerations: Callable


def _rk4_stage_lines() -> list[str]:
    """The four stages of one classic RK4 step in the kernel: the accelerations a1..a4 at
    (q, v), (q2, v2), (q3, v3), (q4, v4), a failure returned as it happens; the first stage's
    loop solve warm-starts the other three."""
    points = (('q', 'v'), ('q2', 'v2'), ('q3', 'v3'), ('q4', 'v4'))
    lines = []
    for i, (x, v) in enumerate(points):
        angles = 'b1, b2' if i == 0 else 'f1, f2'
        lines += [f'a{i + 1}, status, {angles} = acc({x}, {v}, u0, u1, b1, b2)',
                  f'if status != {KERNEL_OK}:',
                  f'    return status, q_full, qd_full, time, {x}[0], {x}[1], {angles}']
        if i < 3:
            step = ('hh', 'hh', 'h')[i]
            lines.append(f'stage(q, v, {v}, a{i + 1}, {step}, {", ".join(points[i + 1])})')
    return lines


def kernel_source(inv: ModelInvariants) -> str:
    """Source of the integrator kernel's module for one configuration (numba, nopython; it
    keeps the GIL: released for its microseconds, the GIL could go to another thread of the
    control loop's process and come back only at that thread's switch interval).

    ``advance(q, qd, u0, u1, h, n_steps, time, position_limit, velocity_limit)``: q, qd (n,)
    the full coordinates and rates in the model's order [s1, s2, beta1, beta2, eta] (float64,
    contiguous, consistent with the loop; not changed), u0, u1 the held force (N), h the step
    (s), time (s) at q. ``n_steps`` classic RK4 steps of the independent coordinates, each
    followed by the loop solve at its end (warm-started at the last angles), stopping at the
    first failure. Returns (status, q, qd, time, s1, s2, b1, b2): status KERNEL_OK with the new
    state (the chord rates from the new sled rates); else the failure: KERNEL_SINGULAR or
    KERNEL_NOT_CLOSED (a position solve at sleds s1, s2, its iterate b1, b2) or
    KERNEL_DIVERGED (an independent coordinate beyond position_limit (m) or a rate beyond
    velocity_limit (m/s), or not finite), time that of the failing solve.

    ``accelerations(q_i, qd_i, u0, u1, b1, b2)``: the generated ``accelerations`` compiled
    (q_i, qd_i float64 (n_i,) contiguous) -> (status, q_i'' (n_i,), b1, b2), status KERNEL_OK or
    the failed position solve's (b1, b2 then its iterate).
    """
    n_i = len(inv.elastic) + 2
    nan = '(' + ', '.join(['nan'] * n_i) + ',)'
    a, l2 = inv.joint_position, inv.arm2_length
    acc = (['@njit(cache=True)', 'def acc(q_i, qd_i, u0, u1, b1, b2):']
           + _indent(_body_lines(inv, fail=f'return {nan}, {{status}}, b1, b2'))
           + _indent(_schur_lines(inv, kernel=True)))
    solve = (['@njit(cache=True)', 'def solve(s1, s2, b1, b2):']
             + _indent(_newton_lines(a, l2, fail='return {status}, b1, b2'))
             + [_IND + f'return {KERNEL_OK}, b1, b2'])
    rates = '\n'.join(_indent(_gain_lines(a, l2) + _rate_lines()))
    stages = '\n'.join(_indent(_rk4_stage_lines(), 2))
    n = str(n_i)
    stage = '''@njit(cache=True)
def stage(q, v, dq, dv, c, out_q, out_v):
    for k in range(q.size):
        out_q[k] = q[k] + c * dq[k]
        out_v[k] = v[k] + c * dv[k]
'''
    advance = f'''@njit({_KERNEL_SIGNATURE!r}, cache=True)
def advance(q_full, qd_full, u0, u1, h, n_steps, time, position_limit, velocity_limit):
    hh = 0.5 * h
    h6 = h / 6.0
    q = np.empty({n}); v = np.empty({n})
    q[:2] = q_full[:2]; q[2:] = q_full[4:]
    v[:2] = qd_full[:2]; v[2:] = qd_full[4:]
    b1 = q_full[2]
    b2 = q_full[3]
    q2 = np.empty({n}); v2 = np.empty({n}); q3 = np.empty({n}); v3 = np.empty({n})
    q4 = np.empty({n}); v4 = np.empty({n})
    for _ in range(n_steps):
{stages}
        total = 0.0
        largest_q = 0.0
        largest_v = 0.0
        for k in range({n}):
            q[k] = q[k] + h6 * (v[k] + 2.0 * (v2[k] + v3[k]) + v4[k])
            v[k] = v[k] + h6 * (a1[k] + 2.0 * (a2[k] + a3[k]) + a4[k])
            total += q[k] + v[k]
            largest_q = max(largest_q, abs(q[k]))
            largest_v = max(largest_v, abs(v[k]))
        time += h
        if not (isfinite(total) and largest_q < position_limit and largest_v < velocity_limit):
            return {KERNEL_DIVERGED}, q_full, qd_full, time, q[0], q[1], b1, b2
        status, f1, f2 = solve(q[0], q[1], b1, b2)
        if status != {KERNEL_OK}:
            return status, q_full, qd_full, time, q[0], q[1], f1, f2
        b1 = f1
        b2 = f2
    {_TRIG}
    sd1 = v[0]
    sd2 = v[1]
{rates}
    q_new = np.empty({n} + 2); qd_new = np.empty({n} + 2)
    q_new[:2] = q[:2]; q_new[2] = b1; q_new[3] = b2; q_new[4:] = q[2:]
    qd_new[:2] = v[:2]; qd_new[2] = w1; qd_new[3] = w2; qd_new[4:] = v[2:]
    return {KERNEL_OK}, q_new, qd_new, time, q[0], q[1], b1, b2
'''
    accelerations = f'''@njit({_ACCELERATIONS_SIGNATURE!r}, cache=True)
def accelerations(q_i, qd_i, u0, u1, b1, b2):
    a, status, b1, b2 = acc(q_i, qd_i, u0, u1, b1, b2)
    out = np.empty({n})
    for k in range({n}):
        out[k] = a[k]
    return status, out, b1, b2
'''
    header = ['# generated by lambda_dynamics.codegen.kernel_source; do not edit',
              '# ruff: noqa  (generated: the lint of the source it is made from applies)',
              f'# configuration {inv.name}',
              'from math import cos, exp, isfinite, nan, sin, tanh',
              '', 'import numpy as np', 'from numba import njit']
    return '\n\n\n'.join(['\n'.join(header), '\n'.join(acc), '\n'.join(solve), stage,
                           advance, accelerations])


def compile_kernels(inv: ModelInvariants) -> Kernels:
    """The compiled kernels of one configuration (see kernel_source).

    Compiled on the first call for a configuration, taken from numba's cache after that (the
    source under cache_root()/kernels; a temporary directory when that cannot be written).
    """
    source = kernel_source(inv)
    name = 'lambda_kernel_' + hashlib.sha256(source.encode()).hexdigest()[:24]
    module = sys.modules.get(name)
    if module is None:
        try:
            file = _write_once(cache_root() / 'kernels', name + '.py', source)
        except OSError:
            file = _write_once(tempfile.mkdtemp(prefix='lambda_kernels_'), name + '.py', source)
        spec = importlib.util.spec_from_file_location(name, file)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module      # before it runs: numba's cache loader imports it by name
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
    return Kernels(module.advance, module.accelerations)


def _write_once(directory, filename: str, text: str) -> str:
    """``directory/filename`` holding ``text``: left as it is when it holds it already (numba's
    cache is keyed on the file's time stamp), else written atomically."""
    os.makedirs(directory, exist_ok=True)
    path = os.path.join(directory, filename)
    try:
        with open(path, encoding='utf-8') as f:
            if f.read() == text:
                return path
    except OSError:
        pass
    fd, tmp = tempfile.mkstemp(dir=directory, suffix='.tmp')
    try:
        with os.fdopen(fd, 'w', encoding='utf-8') as f:
            f.write(text)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
