"""Feedforward for a tip path by inversion of the reduced model (stable inversion).

The output y = deformed tip position (2) is prescribed: servo constraints y(q) = y_d(t) next to
the loop constraints. With q_i = [s1, s2, eta] and two inputs, the positions and velocities of the
sleds follow algebraically from (eta, eta', y_d, y_d') (closed form below), and at acceleration
level the servo constraints together with the rows of Mbar q_i'' = fbar + Bbar u that the inputs
cannot reach (the left null space of Bbar = [I2; 0]: the elastic rows) give q_i'' without u:

    [ J_y        ] q_i'' = [ y_d'' - h        ]     J_y = dy/dq_i, h = y'' at q_i'' = 0
    [ N^T Mbar   ]         [ N^T fbar         ]     N^T = [0 I] (left null vectors of Bbar)

The last rows are the internal dynamics, a second-order ODE in eta driven by the path. For the
end-effector of a flexible arm they are unstable (non-minimum phase, a real pair of eigenvalues).
They are solved as a two-point boundary value problem with ``scipy.integrate.solve_bvp`` over the
extended horizon (pre-actuation, motion, post-actuation): at the start the internal state lies on
the unstable manifold of the start equilibrium, at the end on the stable manifold of the end
equilibrium (both linearized; real Schur bases of the left invariant subspaces give the
conditions). If the internal dynamics turn out stable they are integrated forward instead, and
the trajectory says so (``meta['method']``).

Then u_ff = Bbar^+ (Mbar q_i'' - fbar) with Bbar^+ = (Bbar^T Bbar)^-1 Bbar^T.

Sampling: the trajectory is sampled (default 1 kHz) by evaluating the BVP solution at the sample
times, not smoothed; the fast start and end of the internal motion (time constant 1/lambda, a few
ms) are thereby kept. ``meta['interpolation_error_n']`` reports how far linear interpolation between
samples (what the controller does) departs from the solution at the midpoints, so a too coarse
sampling shows up as a number; raise ``sample_rate`` if it matters.
"""
from __future__ import annotations

import hashlib
import json
import os
import pathlib
import tempfile
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.optimize
from scipy.integrate import solve_bvp, solve_ivp

from lambda_dynamics.cache import cache_root
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import ModelConfig

from .paths import EndEffectorPath

FORMAT_VERSION = 1

FIELDS = {
    't': 's, time from the start of the pre-actuation phase',
    'q_i': 'desired independent coordinates [s1 (m), s2 (m), elastic coordinates (m)]',
    'qd_i': 'first time derivative of q_i',
    'qdd_i': 'second time derivative of q_i',
    'beta': 'desired dependent coordinates [beta1, beta2] (rad)',
    'force': 'feedforward sled forces [F1, F2] (N)',
    'tip': 'desired tip position [x, y] (m)',
    'tip_velocity': 'desired tip velocity (m/s)',
    'phase': '0 pre-actuation, 1 motion, 2 post-actuation',
}


class InfeasiblePathError(ValueError):
    """The path cannot be followed; the message names the failing sample and the reason."""


@dataclass(frozen=True)
class FeedforwardTrajectory:
    """Sampled desired motion and feedforward. Arrays (N, k) over samples; see FIELDS."""

    t: np.ndarray
    q_i: np.ndarray
    qd_i: np.ndarray
    qdd_i: np.ndarray
    beta: np.ndarray
    force: np.ndarray
    tip: np.ndarray
    tip_velocity: np.ndarray
    phase: np.ndarray
    meta: dict = field(default_factory=dict)

    def save(self, path) -> None:
        """Write a self-describing .npz (arrays plus a JSON 'meta' with units); atomic."""
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(self.meta, fields=FIELDS, format_version=FORMAT_VERSION)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix='.tmp.npz')
        os.close(fd)
        try:
            np.savez_compressed(tmp, meta=np.array(json.dumps(meta)),
                                **{k: getattr(self, k) for k in FIELDS})
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    @classmethod
    def load(cls, path) -> FeedforwardTrajectory:
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data['meta']))
                if meta.get('format_version') != FORMAT_VERSION:
                    raise ValueError(f'format version {meta.get("format_version")}, '
                                     f'expected {FORMAT_VERSION}')
                arrays = {k: data[k] for k in FIELDS}
        except (OSError, KeyError, ValueError) as error:
            raise ValueError(f'{path}: not a feedforward trajectory file ({error})') from None
        return cls(meta=meta, **arrays)

    def __len__(self) -> int:
        return self.t.size


# --- kinematics of the servo constraints (vectorized over samples) -----------------------------

class ServoInverse:
    """Inverse kinematics and dynamics of one model with the tip position prescribed.

    All methods work on arrays with samples along the last axis.
    """

    def __init__(self, model: LambdaModel):
        self.model = model
        self.n_e = model.n_independent - 2
        n1 = model.arm1.n_modes
        self.tip_phi = np.zeros(self.n_e)           # transverse tip displacement per coordinate
        self.tip_phi[:n1] = model.tip_shape[1]
        self.length = model.params.arm1_length
        B = model.input_matrix_independent
        self.B_pinv = np.linalg.solve(B.T @ B, B.T)  # least-squares left inverse (2 x n_i)

    def configuration(self, y, eta):
        """q_i (n_i, N) and beta (2, N) with tip(q) = y and the loop closed; plus checks.

        Returns (q_i, beta, problems) where problems maps a reason to a boolean mask of samples.
        """
        m = self.model
        L, a, l2 = self.length, m.a1, m.l2
        w = self.tip_phi @ eta if self.n_e else np.zeros(y.shape[1])
        radius = np.hypot(L, w)
        reach = y[1] / radius
        problems = {'the tip is out of reach of arm 1': np.abs(reach) >= 1.0}
        b1 = np.arcsin(np.clip(reach, -1, 1)) - np.arctan2(w, L)
        s1 = y[0] - (L * np.cos(b1) - w * np.sin(b1))
        jx, jy = s1 + a * np.cos(b1), a * np.sin(b1)
        problems['arm 2 cannot reach the joint'] = np.abs(jy) >= l2
        s2 = jx + np.sqrt(np.maximum(l2 * l2 - jy * jy, 0.0))
        b2 = np.arctan2(jy, jx - s2)
        q_i = np.vstack([s1, s2, eta]) if self.n_e else np.vstack([s1, s2])
        return q_i, np.vstack([b1, b2]), problems

    def _tip_terms(self, beta, eta):
        c, s = np.cos(beta[0]), np.sin(beta[0])
        w = self.tip_phi @ eta if self.n_e else 0.0 * c
        dx, dy = -s * self.length - c * w, c * self.length - s * w   # d tip / d beta1
        return c, s, w, dx, dy

    def velocities(self, beta, eta, yd, etad):
        """qd_i (n_i, N) from the velocity-level servo constraint J_y qd_i = y_d'."""
        c, s, w, dx, dy = self._tip_terms(beta, eta)
        wd = self.tip_phi @ etad if self.n_e else 0.0 * c
        g0, _ = self.model.rate_gains(beta[0], beta[1])
        rel = (yd[1] - c * wd) / (dy * g0)               # s1' - s2'
        sd1 = yd[0] - dx * g0 * rel + s * wd
        return np.vstack([sd1, sd1 - rel, etad]) if self.n_e else np.vstack([sd1, sd1 - rel])

    def output_gain(self, beta, eta):
        """|det| of the 2x2 servo Jacobian on the sleds (0 at an output singularity)."""
        _, _, _, _, dy = self._tip_terms(beta, eta)
        g0, _ = self.model.rate_gains(beta[0], beta[1])
        return np.abs(dy * g0)

    def accelerations(self, q_i, qd_i, beta, ydd):
        """(qdd_i (n_i, N), blocks) from the servo constraint and the unactuated rows."""
        blk = self.model.fast.blocks_at(list(q_i), list(qd_i), beta[0], beta[1])
        eta, etad = q_i[2:], qd_i[2:]
        c, s, w, dx, dy = self._tip_terms(beta, eta)
        wd = self.tip_phi @ etad if self.n_e else 0.0 * c
        w1, g0, bb0 = blk['w1'], blk['g0'], blk['bb0']
        # y'' = J_y q_i'' + h
        hx = dx * bb0 - w1 * w1 * (c * self.length - s * w) - 2 * w1 * wd * c
        hy = dy * bb0 - w1 * w1 * (s * self.length + c * w) - 2 * w1 * wd * s
        n = 2 + self.n_e
        N = ydd.shape[1]
        A = np.zeros((N, n, n))
        rhs = np.zeros((N, n))
        A[:, 0, 0], A[:, 0, 1] = 1 + dx * g0, -dx * g0
        A[:, 1, 0], A[:, 1, 1] = dy * g0, -dy * g0
        A[:, 0, 2:] = (-s[:, None] * self.tip_phi)
        A[:, 1, 2:] = (c[:, None] * self.tip_phi)
        rhs[:, 0], rhs[:, 1] = ydd[0] - hx, ydd[1] - hy
        mu = self.model.modal_masses
        for j in range(self.n_e):
            A[:, 2 + j, 0], A[:, 2 + j, 1], A[:, 2 + j, 2 + j] = blk['pa'][j], blk['pb'][j], mu[j]
            rhs[:, 2 + j] = blk['fe'][j]
        return np.linalg.solve(A, rhs[..., None])[..., 0].T, blk

    def forces(self, qdd_i, blk):
        """u_ff = Bbar^+ (Mbar q_i'' - fbar) (2, N)."""
        r0 = blk['a00'] * qdd_i[0] + blk['a01'] * qdd_i[1] - blk['fs0']
        r1 = blk['a01'] * qdd_i[0] + blk['a11'] * qdd_i[1] - blk['fs1']
        rest = []
        for j in range(self.n_e):
            r0 = r0 + blk['pa'][j] * qdd_i[2 + j]
            r1 = r1 + blk['pb'][j] * qdd_i[2 + j]
            rest.append(blk['pa'][j] * qdd_i[0] + blk['pb'][j] * qdd_i[1]
                        + self.model.modal_masses[j] * qdd_i[2 + j] - blk['fe'][j])
        return self.B_pinv @ np.vstack([r0, r1] + rest)

    def state(self, path: EndEffectorPath, t, z):
        """Everything at times t for internal state z = [eta; eta'] (2 n_e, N)."""
        y, yd, ydd = path.evaluate(t)
        eta, etad = z[:self.n_e], z[self.n_e:]
        q_i, beta, problems = self.configuration(y, eta)
        qd_i = self.velocities(beta, eta, yd, etad)
        qdd_i, blk = self.accelerations(q_i, qd_i, beta, ydd)
        return dict(y=y, yd=yd, q_i=q_i, qd_i=qd_i, qdd_i=qdd_i, beta=beta, blocks=blk,
                    problems=problems)

    def internal_rhs(self, path: EndEffectorPath):
        """z' = F(t, z) of the internal dynamics; t scalar and z (2 n_e,) or, vectorized as
        solve_bvp calls it, t (N,) and z (2 n_e, N)."""
        n_e = self.n_e

        def fun(t, z):
            single = np.ndim(z) == 1
            zz = z[:, None] if single else z
            qdd = self.state(path, np.atleast_1d(t), zz)['qdd_i']
            out = np.vstack([zz[n_e:], qdd[2:]])
            return out[:, 0] if single else out
        return fun


# --- the inversion -------------------------------------------------------------------------------

def _equilibrium(servo: ServoInverse, path, t_rest):
    """Internal rest state z_eq at a time the output is at rest, and the linearization A."""
    n_e = servo.n_e
    fun = servo.internal_rhs(path)
    sol = scipy.optimize.root(lambda eta: fun(t_rest, np.concatenate([eta, np.zeros(n_e)]))[n_e:],
                              np.zeros(n_e), tol=1e-14)
    z_eq = np.concatenate([sol.x, np.zeros(n_e)])
    eps = 1e-7
    A = np.column_stack([(fun(t_rest, z_eq + eps * e) - fun(t_rest, z_eq - eps * e)) / (2 * eps)
                         for e in np.eye(2 * n_e)])
    return z_eq, A


def _check(problems: dict, t, what: str):
    for reason, mask in problems.items():
        mask = np.atleast_1d(mask)
        if mask.any():
            k = int(np.argmax(mask))
            raise InfeasiblePathError(f'{what} infeasible at sample {k} (t = {t[k]:.3f} s): '
                                      f'{reason}')


def _feasibility(servo: ServoInverse, path: EndEffectorPath, t, q_i, beta, problems, force=None):
    """Raise InfeasiblePathError naming the first failing sample."""
    p = servo.model.params
    lo, hi = p.travel
    problems = dict(problems)
    for k in (0, 1):
        problems[f'sled {k + 1} leaves the rail travel [{lo}, {hi}] m'] = \
            (q_i[k] < lo) | (q_i[k] > hi)
    min_sin = path.settings.get('min_singularity_sin', 0.1)
    problems[f'the arms come near alignment (|sin(beta1 - beta2)| < {min_sin}): '
             'singular loop'] = np.abs(np.sin(beta[0] - beta[1])) < min_sin
    min_gain = path.settings.get('min_output_gain', 0.05)
    problems['output singularity: the sleds cannot move the tip normal to the rail'] = \
        servo.output_gain(beta, q_i[2:]) < min_gain
    if force is not None:
        for k in (0, 1):
            problems[f'needs more than the force limit {p.force_limit} N on sled {k + 1}'] = \
                np.abs(force[k]) > p.force_limit
        problems['non-finite result of the inversion'] = ~np.all(np.isfinite(force), axis=0)
    _check(problems, t, f"path '{path.name}'")


def _assemble(servo, path, t, z, meta) -> FeedforwardTrajectory:
    st = servo.state(path, t, z)
    force = servo.forces(st['qdd_i'], st['blocks'])
    _feasibility(servo, path, t, st['q_i'], st['beta'], st['problems'], force)
    return FeedforwardTrajectory(
        t=t, q_i=st['q_i'].T.copy(), qd_i=st['qd_i'].T.copy(), qdd_i=st['qdd_i'].T.copy(),
        beta=st['beta'].T.copy(), force=force.T.copy(), tip=st['y'].T.copy(),
        tip_velocity=st['yd'].T.copy(), phase=path.phase(t), meta=meta)  # y_d' exactly


def feedforward_key(model: LambdaModel, path: EndEffectorPath, method: str) -> str:
    text = json.dumps({'format': FORMAT_VERSION, 'method': method, 'parameters': model.params.hash,
                       'config': model.config.__dict__, 'path': path.describe()},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def stable_inversion(model: LambdaModel, path: EndEffectorPath) -> FeedforwardTrajectory:
    """Feedforward of ``model`` (normally the reduced one) for ``path``; see the module doc."""
    servo = ServoInverse(model)
    t = path.sample_times()
    n_e = servo.n_e
    # rigid-kinematics feasibility first: cheap, and it names the failing sample
    y, _, _ = path.evaluate(t)
    with np.errstate(all='ignore'):  # infeasible samples give inf/nan here; they are reported
        q_r, beta_r, problems = servo.configuration(y, np.zeros((n_e, t.size)))
        _feasibility(servo, path, t, q_r, beta_r, problems)
    meta = {'path': path.describe(), 'parameter_hash': model.params.hash,
            'model_config': model.config.__dict__, 'key': feedforward_key(model, path, 'stable')}
    if n_e == 0:
        meta['method'] = 'rigid inverse dynamics (no internal dynamics)'
        return _assemble(servo, path, t, np.zeros((0, t.size)), meta)

    t_end = path.horizon
    z0, A0 = _equilibrium(servo, path, 0.0)
    z1, A1 = _equilibrium(servo, path, t_end)
    eig0, eig1 = np.linalg.eigvals(A0), np.linalg.eigvals(A1)
    meta['internal_eigenvalues'] = {'start': _complex_list(eig0), 'end': _complex_list(eig1)}
    n_unstable0 = int(np.sum(eig0.real > 0))
    fun = servo.internal_rhs(path)
    if n_unstable0 == 0:
        meta['method'] = 'forward integration (internal dynamics stable: minimum phase)'
        sol = solve_ivp(fun, (0, t_end), z0, t_eval=t, rtol=1e-10, atol=1e-12, method='DOP853')
        return _assemble(servo, path, t, sol.y, meta)
    # left invariant subspaces: rows annihilating the unstable (start) / stable (end) directions
    _, Z0, k0 = scipy.linalg.schur(A0.T, output='real', sort='lhp')
    _, Z1, k1 = scipy.linalg.schur(A1.T, output='real', sort='rhp')
    L0, L1 = Z0[:, :k0].T, Z1[:, :k1].T
    if L0.shape[0] + L1.shape[0] != 2 * n_e:
        raise InfeasiblePathError(
            f"path '{path.name}': internal dynamics not hyperbolic (eigenvalues {eig0}), "
            'stable inversion is not defined')

    def bc(za, zb):
        return np.concatenate([L0 @ (za - z0), L1 @ (zb - z1)])

    mesh = np.linspace(0.0, t_end, int(t_end * 200) + 1)
    tol = path.settings.get('bvp_tolerance', 1e-6)
    sol = solve_bvp(fun, bc, mesh, np.tile(z0[:, None], (1, mesh.size)), tol=tol,
                    max_nodes=500000)
    if not sol.success:
        raise InfeasiblePathError(f"path '{path.name}': the boundary value problem of the "
                                  f'internal dynamics did not converge: {sol.message}')
    meta.update(method='stable inversion (solve_bvp, unstable/stable manifold conditions)',
                bvp={'nodes': int(sol.x.size), 'iterations': int(sol.niter),
                     'max_rms_residual': float(np.max(sol.rms_residuals)), 'tolerance': tol},
                boundary_residual=float(np.max(np.abs(bc(sol.y[:, 0], sol.y[:, -1])))))
    traj = _assemble(servo, path, t, sol.sol(t), meta)
    # how well linear interpolation between samples represents the solution (midpoints)
    mid = 0.5 * (t[1:] + t[:-1])
    st = servo.state(path, mid, sol.sol(mid))
    f_mid = servo.forces(st['qdd_i'], st['blocks'])
    interp = 0.5 * (traj.force[1:] + traj.force[:-1]).T
    traj.meta['interpolation_error_n'] = float(np.max(np.abs(f_mid - interp)))
    return traj


def rigid_feedforward(model: LambdaModel, path: EndEffectorPath) -> FeedforwardTrajectory:
    """The naive feedforward: rigid inverse kinematics and rigid inverse dynamics of the path.

    Built with the same parameters and no shape functions; returned in ``model``'s coordinates
    (elastic coordinates zero) so the same controllers can use it.
    """
    rigid = LambdaModel(model.params, ModelConfig('rigid', 0, 0, False, False))
    traj = stable_inversion(rigid, path)
    n_e = model.n_independent - 2
    pad = np.zeros((len(traj), n_e))
    meta = dict(traj.meta, method='rigid inverse kinematics and dynamics (naive)',
                key=feedforward_key(model, path, 'rigid'))
    return FeedforwardTrajectory(
        t=traj.t, q_i=np.hstack([traj.q_i, pad]), qd_i=np.hstack([traj.qd_i, pad]),
        qdd_i=np.hstack([traj.qdd_i, pad]), beta=traj.beta, force=traj.force, tip=traj.tip,
        tip_velocity=traj.tip_velocity, phase=traj.phase, meta=meta)


def default_cache_dir() -> pathlib.Path:
    return cache_root() / 'feedforward'


def compute_feedforward(model: LambdaModel, path: EndEffectorPath, method: str = 'stable',
                        cache_dir=None, use_cache: bool = True) -> FeedforwardTrajectory:
    """Feedforward for ``path`` ('stable' inversion or the naive 'rigid' one), cached on disk
    by a hash of every parameter that enters it."""
    if method not in ('stable', 'rigid'):
        raise ValueError(f"unknown feedforward method '{method}' (stable, rigid)")
    key = feedforward_key(model, path, method)
    file = pathlib.Path(cache_dir or default_cache_dir()) / f'{path.name}-{method}-{key}.npz'
    if use_cache and file.exists():
        try:
            traj = FeedforwardTrajectory.load(file)
            if traj.meta.get('key') == key:
                return traj
        except ValueError:
            pass  # unreadable cache entry: compute again and overwrite it
    traj = (stable_inversion if method == 'stable' else rigid_feedforward)(model, path)
    if use_cache:
        traj.save(file)
    return traj


def _complex_list(values) -> list:
    return [[float(v.real), float(v.imag)] for v in sorted(values, key=lambda v: v.real)]
