"""Generated straight-line Python for the hot path of the loop-free dynamics.

For the simulator's 1 kHz loop the fixed cost of Python calls, loops and list building dominates the
arithmetic (a handful of coordinates). So, once per model, the loop-free form
Mbar q_i'' = fbar + Bbar u is written out as straight-line code with every loop over elastic
coordinates unrolled and every invariant inlined as a literal, then compiled with ``exec``. The
formulas are those of :class:`lambda_dynamics.model.LambdaModel` (see its comments); the tests check
the generated functions against the model's M, k, g, J_c and b'' to round-off.

Three functions are generated (on Python floats, q_i and qd_i sequences of length n_i):

``blocks(q_i, qd_i, b1, b2) -> (a00, a01, a11, row0, row1, fs0, fs1, fe, b1, b2, w1, w2)``
    Mbar = [[a00, a01, row0], [a01, a11, row1], [row0^T, row1^T, diag(mu)]], fbar = [fs0, fs1, fe],
    the solved dependent coordinates (b1, b2) and their rates (w1, w2).
``accelerations(q_i, qd_i, u0, u1, b1, b2) -> (qdd, b1, b2)``
    q_i'' from the Schur complement of the diagonal elastic block.
``blocks_at(q_i, qd_i, b1, b2) -> dict``
    for given consistent (b1, b2), element-wise on numpy arrays (many samples at once, e.g.
    along a trajectory): the blocks as named above (elastic rows 'pa', 'pb', forces 'fe'), the
    rates w1, w2, G's entries g0, g1 and b'' of the dependent coordinates, bb0 and bb1.
(b1, b2) on input warm-start the Newton solve of c(q) = 0.
"""
from __future__ import annotations

import math

import numpy as np

from .model import NEWTON_TOLERANCE, SINGULAR_SIN, LoopClosureError, SingularConfigurationError


def _lit(x: float) -> str:
    return repr(float(x))


def _newton_lines(a: float, l2: float) -> list[str]:
    """Newton's method for c(q) = 0, warm-started at (b1, b2)."""
    return [
        'for _ in range(30):',
        '    c1 = cos(b1); n1 = sin(b1); c2 = cos(b2); n2 = sin(b2)',
        f'    res1 = s1 + {_lit(a)} * c1 - s2 - {_lit(l2)} * c2',
        f'    res2 = {_lit(a)} * n1 - {_lit(l2)} * n2',
        f'    if abs(res1) + abs(res2) < {_lit(NEWTON_TOLERANCE)}:',
        '        break',
        '    sin_rel = n1 * c2 - c1 * n2',
        f'    if abs(sin_rel) < {_lit(SINGULAR_SIN)}:',
        '        raise SingularConfigurationError(f"singular loop at s = [{s1:.6g}, {s2:.6g}] m: '
        'arms aligned (beta1 = {b1:.6g}, beta2 = {b2:.6g} rad), C_d not invertible")',
        f'    det = {_lit(a * l2)} * sin_rel',
        f'    b1 -= ({_lit(-l2)} * c2 * res1 - {_lit(l2)} * n2 * res2) / det',
        f'    b2 -= ({_lit(-a)} * c1 * res1 - {_lit(a)} * n1 * res2) / det',
        'else:',
        '    raise LoopClosureError(f"Newton did not close the loop at s = [{s1:.6g}, {s2:.6g}] m")',
    ]


def _body_lines(model, solve_loop: bool = True) -> list[str]:
    """Statements computing the blocks; names as in the module docstring.

    solve_loop=False: (b1, b2) are taken as given (consistent with q_i) and no Newton iteration
    runs, so the statements are pure arithmetic and work element-wise on numpy arrays.
    """
    a, l2 = model.a1, model.l2
    gx, gy = model._gravity_xy
    els = model._elements
    n_e = len(els)
    L = [
        's1 = q_i[0]', 's2 = q_i[1]', 'sd1 = qd_i[0]', 'sd2 = qd_i[1]',
        *[f'e{j} = q_i[{2 + j}]' for j in range(n_e)],
        *[f'ed{j} = qd_i[{2 + j}]' for j in range(n_e)],
    ]
    if solve_loop:
        L += _newton_lines(a, l2)
    else:
        L.append('c1 = cos(b1); n1 = sin(b1); c2 = cos(b2); n2 = sin(b2)')
    L += [
        # partition: G = [[g0, -g0], [g1, -g1]], rates, b''
        f'det = {_lit(a * l2)} * (n1 * c2 - c1 * n2)',
        f'g0 = {_lit(l2)} * c2 / det',
        f'g1 = {_lit(a)} * c1 / det',
        'rel = sd1 - sd2', 'w1 = g0 * rel', 'w2 = g1 * rel',
        f'gam1 = {_lit(-a)} * c1 * w1 * w1 + {_lit(l2)} * c2 * w2 * w2',
        f'gam2 = {_lit(-a)} * n1 * w1 * w1 + {_lit(l2)} * n2 * w2 * w2',
        f'bb0 = {_lit(l2)} * (c2 * gam1 + n2 * gam2) / det',
        f'bb1 = {_lit(a)} * (c1 * gam1 + n1 * gam2) / det',
    ]
    cos_k, sin_k, w_k, g_k, bb_k = ('c1', 'c2'), ('n1', 'n2'), ('w1', 'w2'), ('g0', 'g1'), \
        ('bb0', 'bb1')

    def total(terms):
        return ' + '.join(terms) if terms else '0.0'

    gravity = bool(gx or gy)
    for k, (mass, s0x, j0) in enumerate(model._arm_constants):
        mine = [(j, el) for j, el in enumerate(els) if el[0] == k]
        c, s, w = cos_k[k], sin_k[k], w_k[k]
        if mine:
            L += [
                f'se{k} = {total([f"{_lit(el[1])} * e{j}" for j, el in mine])}',
                f'sed{k} = {total([f"{_lit(el[1])} * ed{j}" for j, el in mine])}',
                f'mee{k} = {total([f"{_lit(el[2])} * e{j} * e{j}" for j, el in mine])}',
                f'meed{k} = {total([f"{_lit(el[2])} * e{j} * ed{j}" for j, el in mine])}',
                f'msb{k} = {_lit(-s0x)} * {s} - {c} * se{k}',
                f'mbb{k} = {_lit(j0)} + mee{k}',
                f'ks{k} = -{w} * {w} * ({_lit(s0x)} * {c} - {s} * se{k})'
                f' - 2.0 * {w} * {c} * sed{k}',
                f'kb{k} = 2.0 * {w} * meed{k}',
            ]
        else:  # rigid arm
            L += [f'se{k} = 0.0', f'msb{k} = {_lit(-s0x)} * {s}', f'mbb{k} = {_lit(j0)}',
                  f'ks{k} = -{w} * {w} * {_lit(s0x)} * {c}', f'kb{k} = 0.0']
        if gravity:
            L += [f'gs{k} = {_lit(model._sled_arm_mass[k] * gx)}',
                  f'gb{k} = ({_lit(-s0x)} * {s} - {c} * se{k}) * {_lit(gx)}'
                  f' + ({_lit(s0x)} * {c} - {s} * se{k}) * {_lit(gy)}']
        else:
            L += [f'gs{k} = 0.0', f'gb{k} = 0.0']
        if model.friction_on:
            f = model.params.friction
            v = ('sd1', 'sd2')[k]
            L.append(f'gs{k} -= {_lit(f["viscous"])} * {v} + {_lit(f["coulomb"])} * '
                     f'tanh({v} / {_lit(f["smoothing_velocity"])})')
    L += [
        'fb0 = gb0 - kb0 - mbb0 * bb0', 'fb1 = gb1 - kb1 - mbb1 * bb1',
        'fs0 = gs0 - ks0 - msb0 * bb0 + g0 * fb0 + g1 * fb1',
        'fs1 = gs1 - ks1 - msb1 * bb1 - g0 * fb0 - g1 * fb1',
        'gbg = g0 * g0 * mbb0 + g1 * g1 * mbb1',
        f'a00 = {_lit(model._sled_arm_mass[0])} + 2.0 * msb0 * g0 + gbg',
        'a01 = -msb0 * g0 + msb1 * g1 - gbg',
        f'a11 = {_lit(model._sled_arm_mass[1])} - 2.0 * msb1 * g1 + gbg',
    ]
    for j, (k, sig, mu, kap, dlt, som) in enumerate(els):
        s, c, w, g, bb = sin_k[k], cos_k[k], w_k[k], g_k[k], bb_k[k]
        m_se = f'{_lit(-sig)} * {s}'
        grav = f' + {_lit(sig)} * ({c} * {_lit(gy)} - {s} * {_lit(gx)})' if gravity else ''
        L += [
            f'pa{j} = {m_se + " + " if k == 0 else ""}{g} * {_lit(som)}',
            f'pb{j} = {m_se + " - " if k == 1 else "-"}{g} * {_lit(som)}',
            f'fe{j} = {_lit(-kap)} * e{j} - {_lit(dlt)} * ed{j}{grav}'
            f' + {w} * {w} * {_lit(mu)} * e{j} - {_lit(som)} * {bb}',
        ]
    return L


def _schur_lines(model) -> list[str]:
    L = ['rhs0 = fs0 + u0', 'rhs1 = fs1 + u1']
    for j, el in enumerate(model._elements):
        inv = _lit(1.0 / el[2])
        L += [f'x = pa{j} * {inv}', f'y = pb{j} * {inv}',
              f'a00 -= x * pa{j}', f'a01 -= x * pb{j}', f'a11 -= y * pb{j}',
              f'rhs0 -= x * fe{j}', f'rhs1 -= y * fe{j}']
    L += ['det = a00 * a11 - a01 * a01',
          'sdd0 = (a11 * rhs0 - a01 * rhs1) / det',
          'sdd1 = (a00 * rhs1 - a01 * rhs0) / det']
    elastic = [f'(fe{j} - pa{j} * sdd0 - pb{j} * sdd1) * {_lit(1.0 / el[2])}'
               for j, el in enumerate(model._elements)]
    L.append(f'return [sdd0, sdd1{"".join(", " + e for e in elastic)}], b1, b2')
    return L


def generate_source(model) -> str:
    """Source text of the two functions for this model (for inspection and for compile)."""
    n_e = len(model._elements)
    body = _body_lines(model)
    ind = '    '
    rows = ', '.join(f'pa{j}' for j in range(n_e))
    rows1 = ', '.join(f'pb{j}' for j in range(n_e))
    forces = ', '.join(f'fe{j}' for j in range(n_e))
    blocks = (['def blocks(q_i, qd_i, b1, b2):'] + [ind + line for line in body]
              + [ind + f'return (a00, a01, a11, [{rows}], [{rows1}], fs0, fs1, [{forces}], '
                 'b1, b2, w1, w2)'])
    acc = (['def accelerations(q_i, qd_i, u0, u1, b1, b2):'] + [ind + line for line in body]
           + [ind + line for line in _schur_lines(model)])
    names = ['a00', 'a01', 'a11', 'fs0', 'fs1', 'w1', 'w2', 'g0', 'g1', 'bb0', 'bb1']
    given = (['def blocks_at(q_i, qd_i, b1, b2):']
             + [ind + line for line in _body_lines(model, solve_loop=False)]
             + [ind + 'return {' + ', '.join(f"'{k}': {k}" for k in names)
                + f", 'pa': [{rows}], 'pb': [{rows1}], 'fe': [{forces}]" + '}'])
    return '\n\n\n'.join('\n'.join(f) for f in (blocks, acc, given)) + '\n'


def compile_fast_path(model):
    """Compile the generated functions.

    Returns (blocks, accelerations, blocks_at): the first two on Python floats; blocks_at (no
    position solve, (b1, b2) given) element-wise on numpy arrays of any shape.
    """
    code = compile(generate_source(model), f'<lambda_dynamics generated: {model.config.name}>',
                   'exec')
    scalar = {'cos': math.cos, 'sin': math.sin, 'tanh': math.tanh,
              'LoopClosureError': LoopClosureError,
              'SingularConfigurationError': SingularConfigurationError}
    vector = dict(scalar, cos=np.cos, sin=np.sin, tanh=np.tanh)
    exec(code, scalar)  # noqa: S102 - source generated above from numbers only
    exec(code, vector)  # noqa: S102
    return scalar['blocks'], scalar['accelerations'], vector['blocks_at']
