"""The exact plant's sample in compiled code (numba): chord angles, modal projection, curvature.

Each period reads the plant's ODE2 coordinates once and turns them into the floating-frame
layout (``ExactPlant.state``) and the gauges' curvatures; written in numpy, those are some 60
calls on arrays of a few dozen entries (about 200 us per period, most of it call overhead).
The arithmetic is the one documented in ``exact_plant``: per arm, nodal coordinates
z = reference + q gathered per component, the chord from the base joint to the arm's other
joint, the deflection relative to the chord at the ffrf model's FE nodes through its modal
filter, and (r' x r'') / |r'|^3 at fixed points. Compiled once and cached on disk (numba).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _gather(q, v, ref, gather):
    """Nodal [r_0, r'_0, r_1, r'_1, ...] per component, (2, 2(N+1)), and their rates."""
    n = gather.shape[1]
    z = np.empty((2, n))
    zd = np.empty((2, n))
    for c in range(2):
        for j in range(n):
            i = gather[c, j]
            z[c, j] = ref[i] + q[i]
            zd[c, j] = v[i]
    return z, zd


@njit(cache=True)
def arm_sample(q, v, ref, gather, joint, maps, x, filt_u, filt_w, filt_theta):
    """One arm's chord angle beta (rad) and rate, and its elastic coordinates and rates.

    q, v, ref: the plant's ODE2 displacements, velocities, reference coordinates; gather
    (2, 2(N+1)) int: their indices of the arm's nodal coordinates per component; joint: the
    node of the chord's far end; maps (2(N+1), 2P): nodal values -> positions then slopes at
    the P points x (m, along the undeformed arm); filt_* (n_modes, P): the modal filter's
    columns of u, w, theta. Returns (beta, beta_rate, eta (n_modes,), eta_rate (n_modes,)).
    """
    z, zd = _gather(q, v, ref, gather)
    r0x, r0y, v0x, v0y = z[0, 0], z[1, 0], zd[0, 0], zd[1, 0]
    cx, cy = z[0, 2 * joint] - r0x, z[1, 2 * joint] - r0y
    cvx, cvy = zd[0, 2 * joint] - v0x, zd[1, 2 * joint] - v0y
    beta = math.atan2(cy, cx)
    beta_rate = (cx * cvy - cy * cvx) / (cx * cx + cy * cy)
    m = filt_u.shape[0]
    eta = np.zeros(m)
    eta_rate = np.zeros(m)
    if m == 0:
        return beta, beta_rate, eta, eta_rate
    c, s = math.cos(beta), math.sin(beta)
    p = x.size
    values = np.vstack((z, zd)) @ maps           # (4, 2P): r, r' | their rates
    for j in range(p):
        px, py = values[0, j] - r0x, values[1, j] - r0y
        tx, ty = values[0, p + j], values[1, p + j]
        vx, vy = values[2, j] - v0x, values[3, j] - v0y
        tvx, tvy = values[2, p + j], values[3, p + j]
        along, across = c * px + s * py, -s * px + c * py
        u, w = along - x[j], across
        u_rate = c * vx + s * vy + beta_rate * across
        w_rate = -s * vx + c * vy - beta_rate * along
        theta = math.atan2(-s * tx + c * ty, c * tx + s * ty)
        theta_rate = (tx * tvy - ty * tvx) / (tx * tx + ty * ty) - beta_rate
        for k in range(m):
            eta[k] += filt_u[k, j] * u + filt_w[k, j] * w + filt_theta[k, j] * theta
            eta_rate[k] += filt_u[k, j] * u_rate + filt_w[k, j] * w_rate \
                + filt_theta[k, j] * theta_rate
    return beta, beta_rate, eta, eta_rate


@njit(cache=True)
def curvature(q, ref, probe_gather, probe_slope, probe_curve):
    """Curvature (1/m, counter-clockwise positive) (r' x r'') / |r'|^3 at P fixed points of the
    arms: probe_gather (P, 2, W) int: each point's arm's nodal indices per component (padded);
    probe_slope, probe_curve (P, W): their weights for r' and r'' there (zero on the padding)."""
    p, w = probe_slope.shape
    kappa = np.empty(p)
    for k in range(p):
        d1x = d1y = d2x = d2y = 0.0
        for j in range(w):
            ix, iy = probe_gather[k, 0, j], probe_gather[k, 1, j]
            zx, zy = ref[ix] + q[ix], ref[iy] + q[iy]
            d1x += probe_slope[k, j] * zx
            d1y += probe_slope[k, j] * zy
            d2x += probe_curve[k, j] * zx
            d2y += probe_curve[k, j] * zy
        kappa[k] = (d1x * d2y - d1y * d2x) / math.hypot(d1x, d1y) ** 3
    return kappa


@njit(cache=True)
def sample(q, v, ref, sled_index, tip_index, arm1, arm2, probe_gather, probe_slope, probe_curve):
    """The whole sample in one call: q_out = [s1, s2, beta1, beta2, eta1..., eta2...] and its
    rates qd_out, the tip (2,) and its velocity (2,) (m, m/s), and the curvature (1/m) at P
    probe points (``curvature``'s arguments). arm1, arm2: each arm's ``arm_sample`` arguments
    after ``ref``, as a tuple (gather, joint, maps, x, filt_u, filt_w, filt_theta)."""
    b1, b1d, e1, e1d = arm_sample(q, v, ref, *arm1)
    b2, b2d, e2, e2d = arm_sample(q, v, ref, *arm2)
    n1, n2 = e1.size, e2.size
    q_out = np.empty(4 + n1 + n2)
    qd_out = np.empty(4 + n1 + n2)
    for k in range(2):
        i = sled_index[k]
        q_out[k] = ref[i] + q[i]
        qd_out[k] = v[i]
    q_out[2], q_out[3], qd_out[2], qd_out[3] = b1, b2, b1d, b2d
    q_out[4:4 + n1], qd_out[4:4 + n1] = e1, e1d
    q_out[4 + n1:], qd_out[4 + n1:] = e2, e2d
    tip, tip_velocity = np.empty(2), np.empty(2)
    for c in range(2):
        tip[c] = ref[tip_index[c]] + q[tip_index[c]]
        tip_velocity[c] = v[tip_index[c]]
    return q_out, qd_out, tip, tip_velocity, curvature(q, ref, probe_gather, probe_slope,
                                                       probe_curve)
