"""Flexible multibody model of the lambda robot with one kinematic loop.

Generalized coordinates (n = 4 + n1 + n2)::

    q = [s1, s2, beta1, beta2, eta1 (n1), eta2 (n2)]

s_k: sled positions along the rail (m); beta_k: absolute chord angle of arm k at its base joint
(rad, from +x); eta_k: elastic coordinates of arm k (m, see ``flexible_body``). Equations::

    M(q) q'' + k(q, q') = g(q, q') + B(q) u + C(q)^T lambda,   c(q) = 0

with u = [F1, F2] (N). The loop closes at the joint between arm 1 (at its chord end x = a1) and
arm 2's far end: c(q) = r_sled1 + A(beta1) [a1, 0] - r_sled2 - A(beta2) [L2, 0] (2 equations).
Because both body frames are chord frames, c depends on s and beta only.

Coordinate partitioning: independent q_i = [s1, s2, eta1, eta2], dependent q_d = [beta1, beta2].
From C_i q_i' + C_d q_d' = 0 and C q'' + c'' = 0 (c'' = the local accelerations C' q')::

    q' = J_c q_i',  q'' = J_c q_i'' + b'',  J_c = [I; -C_d^-1 C_i],  b'' = [0; -C_d^-1 c'']

and the loop-free form Mbar q_i'' = fbar + Bbar u with Mbar = J_c^T M J_c,
fbar = J_c^T (g - k - M b''), Bbar = J_c^T B. (Rows of J_c, b'' in q order.)

The formulas of all of it are written once, in ``codegen``: this class evaluates them through
the functions generated from them (``fast``, ``kernels``) and assembles its arrays from those.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .codegen import FastPath, Kernels, LoopFreeBlocks, compile_fast_path, compile_kernels
from .fe_beam import BeamProperties
from .flexible_body import FlexibleBody, reduce_arm
from .friction import Friction
from .invariants import ArmInvariants, ElasticCoordinate, ModelInvariants
from .loop_closure import LoopClosureError, SingularConfigurationError, branch_angles
from .parameters import ModelConfig, RobotParameters, default_parameters

__all__ = ['LambdaModel', 'LoopClosureError', 'LoopFreeBlocks', 'LoopFreeDynamics',
           'SingularConfigurationError']


@dataclass(frozen=True)
class LoopFreeDynamics:
    """Result of :meth:`LambdaModel.loop_free`.

    mass (n_i, n_i), force (n_i,), input_matrix (n_i, 2) are Mbar, fbar, Bbar; q, qd the full
    coordinates and velocities (n,) consistent with the loop constraint.
    """

    mass: np.ndarray
    force: np.ndarray
    input_matrix: np.ndarray
    q: np.ndarray
    qd: np.ndarray


class LambdaModel:
    """The lambda robot's equations of motion for one configuration (plant or reduced).

    Parameters
    ----------
    params : RobotParameters (default: the package's robot.yaml)
    config : ModelConfig or the name of one in ``params`` ("plant", "reduced")
    """

    def __init__(self, params: RobotParameters | None = None, config: ModelConfig | str = 'plant'):
        self.params = params if params is not None else default_parameters()
        self.config = config if isinstance(config, ModelConfig) \
            else self.params.model_config(config)
        p = self.params
        damping = p.damping_ratio if self.config.damping else 0.0
        self.arm1: FlexibleBody = reduce_arm(
            'arm1', BeamProperties(p.arm1_length, p.axial_stiffness, p.bending_stiffness,
                                   p.mass_per_length),
            p.n_elements, p.joint_position, self.config.arm1_modes, damping, p.tip_mass)
        self.arm2: FlexibleBody = reduce_arm(
            'arm2', BeamProperties(p.arm2_length, p.axial_stiffness, p.bending_stiffness,
                                   p.mass_per_length),
            p.n_elements, p.arm2_length, self.config.arm2_modes, damping)
        self.friction_on = bool(self.config.friction and p.friction['enabled'])
        n1, n2 = self.arm1.n_modes, self.arm2.n_modes
        self.n = 4 + n1 + n2
        self.n_independent = 2 + n1 + n2
        self.eta1 = slice(4, 4 + n1)
        self.eta2 = slice(4 + n1, 4 + n1 + n2)
        self.independent = np.r_[0, 1, 4:self.n]
        self.dependent = np.array([2, 3])
        self.a1 = p.joint_position
        self.l2 = p.arm2_length
        self.gravity = np.array(p.gravity)
        self.B = np.zeros((self.n, 2))
        self.B[0, 0] = self.B[1, 1] = 1.0
        self.input_matrix_independent = self.B[self.independent]
        self.tip_shape = self.arm1.shape_matrix(p.arm1_length)          # (2, n1)
        arms = (self.arm1, self.arm2)
        for arm in arms:
            _check_basis(arm)
        #: modal masses mu (kg), stiffnesses kappa (N/m) of the elastic coordinates, in q order
        self.modal_masses = np.concatenate([np.diag(arm.modal_mass) for arm in arms])
        self.modal_stiffnesses = np.concatenate([np.diag(arm.modal_stiffness) for arm in arms])
        self.invariants = ModelInvariants(
            name=self.config.name, joint_position=self.a1, arm2_length=self.l2,
            gravity=(float(self.gravity[0]), float(self.gravity[1])),
            arms=tuple(ArmInvariants(arm.mass, float(arm.first_moment[0]), arm.inertia,
                                     p.sled_mass + arm.mass) for arm in arms),
            elastic=tuple(
                ElasticCoordinate(k, float(arm.s_bar[1][j]), float(arm.modal_mass[j, j]),
                                  float(arm.modal_stiffness[j, j]),
                                  float(arm.modal_damping[j, j]), float(arm.s_omega[j]))
                for k, arm in enumerate(arms) for j in range(arm.n_modes)),
            friction=Friction.from_parameters(p.friction) if self.friction_on else None)
        self._mu_list = self.modal_masses.tolist()
        self._zero_rates = [0.0] * self.n
        #: the generated dynamics (codegen): every formula of this class's equations comes from
        #: these functions (blocks, accelerations, blocks_at, solve_loop, rate_gains,
        #: dependent_rates, terms)
        self.fast: FastPath = compile_fast_path(self.invariants)

    @functools.cached_property
    def kernels(self) -> Kernels:
        """The compiled integrator steps and accelerations of this model (codegen.compile_kernels),
        made on first use: numba's compile takes seconds, a load from its cache a fraction of
        one."""
        return compile_kernels(self.invariants)

    # --- coordinates ----------------------------------------------------------------------

    def elastic_arm(self) -> np.ndarray:
        """Arm number (1 or 2) of each elastic coordinate, in q order."""
        return np.array([1] * self.arm1.n_modes + [2] * self.arm2.n_modes, dtype=np.uint8)

    def home(self) -> tuple[np.ndarray, np.ndarray]:
        """Full coordinates q and velocities qd of the undeformed robot at rest at home."""
        q_i = np.zeros(self.n_independent)
        q_i[:2] = self.params.home
        return self.complete(q_i, np.zeros(self.n_independent))

    def branch_angles(self, s) -> np.ndarray:
        """Loop angles [beta1, beta2] from the circle intersection, joint above the rail."""
        return np.array(branch_angles(float(s[0]), float(s[1]), self.a1, self.l2))

    def solve_dependent(self, s, beta_guess=None) -> np.ndarray:
        """Dependent coordinates [beta1, beta2] from c(q) = 0 by Newton's method.

        beta_guess warm-starts Newton (and keeps the branch during a simulation); without it the
        start is the closed-form branch above the rail. Raises SingularConfigurationError when
        C_d is singular and LoopClosureError when Newton does not converge.
        """
        if beta_guess is None:
            beta_guess = self.branch_angles(s)
        return np.array(self.solve_loop(float(s[0]), float(s[1]),
                                        float(beta_guess[0]), float(beta_guess[1])))

    def solve_loop(self, s1: float, s2: float, b1: float, b2: float) -> tuple[float, float]:
        """solve_dependent on Python floats (the integrator's per-step call): (beta1, beta2)
        from sled positions s1, s2 (m), warm-started at (b1, b2) (rad)."""
        return self.fast.solve_loop(s1, s2, b1, b2)

    def rate_gains(self, b1, b2):
        """(g0, g1) with [beta1', beta2'] = [g0, g1] (s1' - s2'), i.e. G = -C_d^-1 C_s =
        [[g0, -g0], [g1, -g1]] (rad/m); element-wise on numpy arrays."""
        return self.fast.rate_gains(b1, b2)

    def dependent_rates(self, b1: float, b2: float, sd1: float, sd2: float):
        """[beta1', beta2'] = G s' (rad/s) with G = -C_d^-1 C_s, on Python floats: chord angles
        b1, b2 (rad), sled velocities sd1, sd2 (m/s)."""
        return self.fast.dependent_rates(float(b1), float(b2), float(sd1), float(sd2))

    def complete(self, q_i, qd_i, beta_guess=None) -> tuple[np.ndarray, np.ndarray]:
        """Full q and qd (n,) from independent coordinates and velocities (n_i,)."""
        q, qd = np.empty(self.n), np.empty(self.n)
        q[self.independent] = q_i
        qd[self.independent] = qd_i
        q[2:4] = self.solve_dependent(q_i[:2], beta_guess)
        qd[2:4] = self.dependent_rates(q[2], q[3], qd[0], qd[1])
        return q, qd

    # --- constraints and equations of motion ----------------------------------------------
    #
    # Every entry below comes from the generated ``terms`` (codegen: the one definition of the
    # formulas, that of the loop-free form and the kernels too), at q' as given (the chord
    # rates q'[2:4] need not be those of the loop).

    def _terms(self, q, qd=None) -> dict:
        return self.fast.terms(_floats(q), self._zero_rates if qd is None else _floats(qd))

    def constraint(self, q) -> np.ndarray:
        """c(q) in m (2,): joint position on arm 1 minus that on arm 2."""
        return np.array(self._terms(q)['c'])

    def constraint_jacobian(self, q) -> np.ndarray:
        """C = dc/dq (2, n): C_s = [[1, -1], [0, 0]], C_d from the loop, zero on eta."""
        cd00, cd01, cd10, cd11 = self._terms(q)['cd']
        C = np.zeros((2, self.n))
        C[0, 0], C[0, 1] = 1.0, -1.0
        C[:, 2] = cd00, cd10
        C[:, 3] = cd01, cd11
        return C

    def constraint_local_acceleration(self, q, qd) -> np.ndarray:
        """c'' = C'(q, q') q' (2,), so that c'' (total) = C q'' + this."""
        return np.array(self._terms(q, qd)['gam'])

    def velocity_map(self, q) -> np.ndarray:
        """J_c (n, n_i): q' = J_c q_i' (the dependent rows G = -C_d^-1 C_s)."""
        g0, g1 = self._terms(q)['g']
        J = np.zeros((self.n, self.n_independent))
        J[self.independent] = np.eye(self.n_independent)
        J[2, :2] = g0, -g0
        J[3, :2] = g1, -g1
        return J

    def acceleration_offset(self, q, qd) -> np.ndarray:
        """b'' (n,): q'' = J_c q_i'' + b''."""
        b = np.zeros(self.n)
        b[self.dependent] = self._terms(q, qd)['bb']
        return b

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) (n, n), symmetric positive definite."""
        t = self._terms(q)
        M = np.zeros((self.n, self.n))
        M[4:, 4:] = np.diag(self.modal_masses)
        s_omega = [e.s_omega for e in self.invariants.elastic]
        for k, sl in enumerate((self.eta1, self.eta2)):
            M[k, k] = self.invariants.arms[k].sled_arm_mass
            M[k, 2 + k] = M[2 + k, k] = t['msb'][k]
            M[2 + k, 2 + k] = t['mbb'][k]
            M[k, sl] = M[sl, k] = t['mse'][sl.start - 4:sl.stop - 4]
            M[2 + k, sl] = M[sl, 2 + k] = s_omega[sl.start - 4:sl.stop - 4]
        return M

    def quadratic_velocity(self, q, qd) -> np.ndarray:
        """k(q, q') (n,): centrifugal, Coriolis and Euler terms (left-hand side)."""
        t = self._terms(q, qd)
        return np.array(t['ks'] + t['kb'] + t['ke'])

    def applied_forces(self, q, qd) -> np.ndarray:
        """g(q, q') (n,): gravity, elastic and damping forces, sled friction (plant only)."""
        t = self._terms(q, qd)
        return np.array(t['gs'] + t['gb'] + t['ge'])

    def input_matrix(self, q=None) -> np.ndarray:
        """B (n, 2): the sled forces act on s1 and s2 (constant for this mechanism)."""
        return self.B

    def loop_free(self, q_i, qd_i, beta_guess=None) -> LoopFreeDynamics:
        """Mbar, fbar, Bbar of the loop-free form at independent state (q_i, qd_i)."""
        q_i, qd_i = _floats(q_i), _floats(qd_i)
        b1, b2 = self.branch_angles(q_i) if beta_guess is None else beta_guess
        a00, a01, a11, row0, row1, fs0, fs1, fe, b1, b2, w1, w2 = self.fast.blocks(
            q_i, qd_i, float(b1), float(b2))
        rows = [[a00, a01] + row0, [a01, a11] + row1]
        for j, m in enumerate(self._mu_list):
            row = [row0[j], row1[j]] + [0.0] * len(fe)
            row[2 + j] = m
            rows.append(row)
        return LoopFreeDynamics(mass=np.array(rows), force=np.array([fs0, fs1] + fe),
                                input_matrix=self.input_matrix_independent,
                                q=np.array(q_i[:2] + [b1, b2] + q_i[2:]),
                                qd=np.array(qd_i[:2] + [w1, w2] + qd_i[2:]))

    def accelerations(self, q_i, qd_i, u, beta_guess=None) -> tuple[np.ndarray, np.ndarray]:
        """q_i'' (n_i,) for input u = [F1, F2] (N), and the dependent coordinates solved.

        Solves Mbar q_i'' = fbar + Bbar u through the Schur complement of the diagonal elastic
        block (Bbar = [I2; 0]). beta_guess warm-starts the position solve.
        """
        q_i, qd_i = _floats(q_i), _floats(qd_i)
        b1, b2 = self.branch_angles(q_i) if beta_guess is None else beta_guess
        qdd, b1, b2 = self.fast.accelerations(q_i, qd_i, float(u[0]), float(u[1]),
                                              float(b1), float(b2))
        return np.array(qdd), np.array([b1, b2])

    # --- output and energy ----------------------------------------------------------------

    def tip_position(self, q) -> np.ndarray:
        """Deformed end-effector position (2,) in m."""
        c, s = math.cos(q[2]), math.sin(q[2])
        local = np.array([self.params.arm1_length, 0.0]) + self.tip_shape @ q[self.eta1]
        return np.array([q[0] + c * local[0] - s * local[1], s * local[0] + c * local[1]])

    def rigid_tip_position(self, q) -> np.ndarray:
        """Tip position of the undeformed arm 1 in the same pose (q's chord angle), in m.

        q: (n,) coordinates, or (N, k) rows of them (k >= 3: only s1 = q[0] and beta1 = q[2]
        are read); returns (2,) or (N, 2).
        """
        q = np.asarray(q, dtype=float)
        L = self.params.arm1_length
        s1, beta1 = q[..., 0], q[..., 2]
        return np.stack([s1 + L * np.cos(beta1), L * np.sin(beta1)], axis=-1)

    def tip_jacobian_full(self, q) -> np.ndarray:
        """d(tip)/dq (2, n)."""
        c, s = math.cos(q[2]), math.sin(q[2])
        A = np.array([[c, -s], [s, c]])
        local = np.array([self.params.arm1_length, 0.0]) + self.tip_shape @ q[self.eta1]
        J = np.zeros((2, self.n))
        J[0, 0] = 1.0
        J[:, 2] = np.array([-s * local[0] - c * local[1], c * local[0] - s * local[1]])
        J[:, self.eta1] = A @ self.tip_shape
        return J

    def tip_jacobian(self, q) -> np.ndarray:
        """d(tip)/dq_i (2, n_i) along the constraint manifold."""
        return self.tip_jacobian_full(q) @ self.velocity_map(q)

    def tip_velocity(self, q, qd) -> np.ndarray:
        return self.tip_jacobian_full(q) @ qd

    def tip_state(self, q, qd) -> tuple[np.ndarray, np.ndarray]:
        """Tip position and velocity (2,) each, in one pass (the simulator's per-step output;
        equal to tip_position and tip_velocity, without building the Jacobian)."""
        c, s = math.cos(q[2]), math.sin(q[2])
        lx, ly = self.tip_shape @ q[self.eta1]
        dlx, dly = self.tip_shape @ qd[self.eta1]
        lx += self.params.arm1_length
        w = qd[2]
        return (np.array([q[0] + c * lx - s * ly, s * lx + c * ly]),
                np.array([qd[0] - (s * lx + c * ly) * w + c * dlx - s * dly,
                          (c * lx - s * ly) * w + s * dlx + c * dly]))

    def energy(self, q, qd) -> float:
        """Kinetic + elastic + gravitational potential energy (J)."""
        e = 0.5 * qd @ self.mass_matrix(q) @ qd + 0.5 * self.modal_stiffnesses @ q[4:] ** 2
        gx, gy = self.invariants.gravity
        if gx or gy:
            for k, arm in enumerate(self.invariants.arms):
                s0x = arm.first_moment_x
                sig_e = sum(el.sigma * q[4 + j] for j, el in enumerate(self.invariants.elastic)
                            if el.arm == k)
                c, s = math.cos(q[2 + k]), math.sin(q[2 + k])
                # -g . (first moment of sled + arm about the origin)
                e -= gx * (arm.sled_arm_mass * q[k] + c * s0x - s * sig_e) \
                    + gy * (s * s0x + c * sig_e)
        return float(e)


def _check_basis(arm: FlexibleBody, tol: float = 1e-9) -> None:
    """The equations above assume a modal, purely transverse basis: verify it."""
    if arm.n_modes == 0:
        return
    scale = max(float(np.max(np.abs(arm.modal_mass))), 1e-300)
    offdiag = lambda a: a - np.diag(np.diag(a))  # noqa: E731
    problems = {
        'axial part of S_bar': np.max(np.abs(arm.s_bar[0]))
        / max(np.max(np.abs(arm.s_bar)), 1e-300),
        's_x': np.max(np.abs(arm.s_x)) / max(arm.mass * arm.length, 1e-300),
        'S_tilde': np.max(np.abs(arm.s_tilde)) / scale,
        'off-diagonal modal mass': np.max(np.abs(offdiag(arm.modal_mass))) / scale,
        'off-diagonal modal stiffness': np.max(np.abs(offdiag(arm.modal_stiffness)))
        / max(float(np.max(np.abs(arm.modal_stiffness))), 1e-300),
    }
    bad = [name for name, value in problems.items() if value > tol]
    if bad:
        raise ValueError(f'{arm.name}: shape functions are not a modal transverse basis '
                         f'({", ".join(bad)} not zero)')


def _floats(values) -> list:
    """A list of Python floats (arithmetic on them is several times faster than on numpy
    scalars)."""
    if isinstance(values, np.ndarray):
        return values.astype(float, copy=False).tolist()
    return [float(v) for v in values]
