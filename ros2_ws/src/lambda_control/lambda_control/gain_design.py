"""Gain design for the control laws and the linear analysis of the sampled closed loop.

LQR on the error dynamics (scipy.linalg.solve_continuous_are), one method for every law:

* sleds: r-nlc and nlc make each sled error a double integrator e'' = v, so K_P, K_D follow from
  LQR on it; pd gets the same acceleration gains scaled by the effective sled masses (N/m).
* elastic coordinate (r-nlc): with Bbar = [I2; 0] the law cannot set e1'' directly. Linearized
  at rest, the sled rows give s'' = v_s + M_ss^-1 M_se (v_e - e''), and the elastic rows
  (M_ee - X) e'' + D e' + K e = -X v_e - M_es v_s with X = M_es M_ss^-1 M_se > 0. Read alone
  this says k_d < 0 damps; but the sled loop answers the disturbance M_ss^-1 M_se v_e, and
  through that (the mode lies well below the sled bandwidth) the net effect has the opposite
  sign: k_d > 0 damps, and too much of it destabilizes the sled loop at the 1 kHz sampling
  with one sample of delay. So the elastic gains come from the LQR cost of the whole linearized
  loop, minimized over the diagonal gains r-nlc allows, subject to a stable sampled loop.
* the laws with active damping (r-nlc-lqr, nlc-lqr; ``control_laws.REGISTRY`` names each one's
  base law and gain): the base law's closed loop is linearized (numerically, from the law
  itself) with an extra force input, LQR on that with the same weights for all, and the
  columns on [e, e'] are the active damping gains.

``sampled_closed_loop`` checks a law on the *plant* (more shape functions), reading either the
plant's state through the modal projection or the observer's estimate (the filter linearized in
steady state, its gauges seeing every plant mode), with zero-order hold at the sample period and
the command delay, at given poses; it returns the discrete poles and their damping ratios. The
design is LQG in structure: the gains assume the state, the observer is the Kalman filter of its
noise model, and on the reduced model the two separate (tested).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from lambda_dynamics.linear_analysis import linearize, modal_projection
from lambda_dynamics.model import LambdaModel

from .control_laws import REGISTRY, ControlLaw, Gains, Reference
from .estimation import KalmanObserver

# the laws with active damping: each gets its gain (the LawSpec's Gains field) from LQR on the
# loop of its base law
_ACTIVE_DAMPING_LAWS = tuple(spec for spec in REGISTRY.values() if spec.active_damping)


def lqr(A, B, Q, R) -> np.ndarray:
    """Continuous LQR gain K (u = -K x)."""
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)


def double_integrator_gains(position_weight: float, velocity_weight: float,
                            input_weight: float) -> tuple[float, float]:
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K = lqr(A, B, np.diag([position_weight, velocity_weight]), np.array([[input_weight]]))
    return float(K[0, 0]), float(K[0, 1])


def _blocks_at_rest(model: LambdaModel, q_i):  # Mbar blocks (ss, se, ee) at rest
    d = model.loop_free(q_i, np.zeros(model.n_independent))
    n = model.n_independent
    return d.mass[:2, :2], d.mass[:2, 2:], d.mass[2:, 2:], n


def closed_loop_linearization(model: LambdaModel, law: ControlLaw, q_i, eps: float = 1e-7):
    """Continuous linearization at rest at q_i of x' = f(x, du) with u = law(x) + du.

    x = [q_i, q_i'] (2 n_i). Returns (A, B) with B for the extra force du (2).
    """
    n = model.n_independent
    q_i = np.asarray(q_i, dtype=float)
    zero = np.zeros(n)
    ref = Reference(q=q_i, qd=zero, qdd=zero, force_ff=np.zeros(2))

    def f(x, du):
        u = np.array(law.compute(x[:n], x[n:], ref).force) + du
        qdd, _ = model.accelerations(x[:n], x[n:], u)
        return np.concatenate([x[n:], qdd])

    x0 = np.concatenate([q_i, zero])
    A = np.column_stack([(f(x0 + eps * e, 0) - f(x0 - eps * e, 0)) / (2 * eps)
                         for e in np.eye(2 * n)])
    B = np.column_stack([(f(x0, eps * e) - f(x0, -eps * e)) / (2 * eps) for e in np.eye(2)])
    return A, B


def active_damping_gains(model: LambdaModel, base: ControlLaw, q_i, elastic_weight,
                         elastic_rate_weight, sled_weight, input_weight) -> np.ndarray:
    """(2, 2 n_e) gain on [e, e'] from LQR on the linearized loop of the ``base`` law (r-nlc
    or nlc) with force input."""
    A, B = closed_loop_linearization(model, base, q_i)
    n = model.n_independent
    n_e = n - 2
    q = [sled_weight] * 2 + [elastic_weight] * n_e + [0.0] * 2 + [elastic_rate_weight] * n_e
    K = lqr(A, B, np.diag(q) + 1e-9 * np.eye(2 * n), input_weight * np.eye(2))
    cols = list(range(2, n)) + list(range(n + 2, 2 * n))
    return K[:, cols]


def elastic_gains(model: LambdaModel, q_i, kp_s: float, kd_s: float, weights: dict,
                  period: float, delay_samples: int) -> tuple[float, float, float]:
    """r-nlc's elastic gains (k_p, k_d) by LQR with the structure r-nlc imposes.

    The cost is the LQR cost of the linearized r-nlc closed loop (reduced model, sled gains
    fixed), J = trace(P) with A_cl^T P + P A_cl + Q + K^T R K = 0, where Q weighs
    [s, e, s', e'] and R the commanded accelerations v; it is minimized over the diagonal
    elastic gains, and gain pairs whose *sampled* loop (zero-order hold, command delay) is
    unstable are rejected. Returns (k_p, k_d, J).
    """
    n = model.n_independent
    if n != 3:
        raise ValueError('the structured elastic design handles one elastic coordinate')
    sled, el = weights['sled'], weights['elastic']
    Q = np.diag([sled['position_weight']] * 2 + [el['position_weight']]
                + [sled['velocity_weight']] * 2 + [el['velocity_weight']])
    R = np.diag([sled['input_weight']] * 2 + [el['input_weight']])

    def law_for(theta):
        g = Gains(kp=(kp_s, kp_s, theta[0]), kd=(kd_s, kd_s, theta[1]), pd_kp=(0, 0),
                  pd_kd=(0, 0), active_damping=((0, 0), (0, 0)))
        return ControlLaw('r-nlc', model, g, force_limit=np.inf), g

    def cost(theta):
        law, g = law_for(theta)
        A, _ = closed_loop_linearization(model, law, q_i)
        if np.linalg.eigvals(A).real.max() >= 0:
            return 1e30
        if sampled_closed_loop(model, model, law, q_i, period, delay_samples).spectral_radius >= 1:
            return 1e30
        K = np.hstack([np.diag(g.kp), np.diag(g.kd)])
        P = scipy.linalg.solve_continuous_lyapunov(A.T, -(Q + K.T @ R @ K))
        return float(np.trace(P))

    best = scipy.optimize.minimize(cost, x0=np.zeros(2), method='Nelder-Mead',
                                   options={'initial_simplex': [[0, 0], [100, 0], [0, 100]],
                                            'xatol': 1e-2, 'fatol': 1e-9, 'maxiter': 400})
    return float(best.x[0]), float(best.x[1]), float(best.fun)


def design_gains(model: LambdaModel, config: dict, q_i=None) -> Gains:
    """Gains of every law from the controllers config (see controllers.yaml), at pose q_i."""
    if q_i is None:
        q_i = model.home()[0][model.independent]
    n_e = model.n_independent - 2
    if config['gain_design'] == 'manual':
        m = config['manual']
        return Gains(kp=tuple(m['kp']), kd=tuple(m['kd']), pd_kp=tuple(m['pd_kp']),
                     pd_kd=tuple(m['pd_kd']),
                     **{spec.active_damping: tuple(tuple(r) for r in m[spec.active_damping])
                        for spec in _ACTIVE_DAMPING_LAWS},
                     meta={'method': 'manual'})
    if config['gain_design'] != 'lqr':
        raise ValueError(f"gain_design must be 'lqr' or 'manual', got {config['gain_design']!r}")
    w = config['lqr']
    kp_s, kd_s = double_integrator_gains(w['sled']['position_weight'],
                                         w['sled']['velocity_weight'],
                                         w['sled']['input_weight'])
    kp_e, kd_e, _ = elastic_gains(model, q_i, kp_s, kd_s, w, model.params.control_period,
                                  model.params.command_delay_samples)
    Mss, Mse, Mee, _ = _blocks_at_rest(model, q_i)
    m_eff = np.diag(Mss - Mse @ np.linalg.solve(Mee, Mse.T))     # effective sled masses
    base = Gains(kp=(kp_s, kp_s, kp_e), kd=(kd_s, kd_s, kd_e),
                 pd_kp=tuple(m_eff * kp_s), pd_kd=tuple(m_eff * kd_s),
                 active_damping=tuple(tuple(r) for r in np.zeros((2, 2 * n_e))))
    ad = w['active_damping']
    K_ad = {spec.active_damping: active_damping_gains(
        model, ControlLaw(spec.base, model, base, force_limit=np.inf), q_i,
        ad['elastic_weight'], ad['elastic_rate_weight'], ad['sled_weight'], ad['input_weight'])
        for spec in _ACTIVE_DAMPING_LAWS}
    return Gains(kp=base.kp, kd=base.kd, pd_kp=base.pd_kp, pd_kd=base.pd_kd,
                 **{gain: tuple(tuple(float(v) for v in r) for r in K) for gain, K in K_ad.items()},
                 meta={'method': 'lqr', 'weights': w, 'design_pose_q_i': list(map(float, q_i))})


@dataclass(frozen=True)
class SampledLoop:
    """Discrete closed-loop poles at one pose and their damping ratios."""

    poles: np.ndarray
    damping: np.ndarray
    spectral_radius: float

    @property
    def worst_damping(self) -> float:
        return float(self.damping.min())


def sampled_closed_loop(plant: LambdaModel, reduced: LambdaModel, law: ControlLaw, q_i,
                        period: float | None = None,
                        delay_samples: int | None = None,
                        observer: KalmanObserver | None = None) -> SampledLoop:
    """Linear analysis of law + plant at rest at the reduced pose q_i = [s1, s2, e...]: the
    plant deformed as q_i says (its elastic coordinates the least-squares preimage of e under
    the modal projection), e.g. as the arm is along a path.

    Without ``observer`` the law reads the plant's state through the modal projection (the
    oracle). With it the law reads the observer's estimate (``observer.linearized`` at q_i):
    the encoders read the plant's sleds and the gauges its strain (all its shape functions:
    spillover) through the anti-alias filter of the observer's sensor layout, and the filter
    predicts with the force the drives applied. The command computed from sample k acts from
    step k + delay_samples on, held over each period (zero-order hold). period (s) and
    delay_samples default to the plant's (robot.yaml, control:).
    """
    period = plant.params.control_period if period is None else period
    if delay_samples is None:
        delay_samples = plant.params.command_delay_samples
    n_p, n_r = plant.n_independent, reduced.n_independent
    q_r = np.asarray(q_i, dtype=float)[:n_r]
    P = modal_projection(plant, reduced)
    q_p = np.concatenate([q_r[:2], np.linalg.pinv(P) @ q_r[2:]])
    lin = linearize(plant, q_p)
    Minv = np.linalg.inv(lin.mass)
    A = np.block([[np.zeros((n_p, n_p)), np.eye(n_p)],
                  [-Minv @ lin.stiffness, -Minv @ lin.damping]])
    B = np.vstack([np.zeros((n_p, 2)), Minv @ lin.input_matrix])
    # zero-order-hold discretization via the augmented matrix exponential
    aug = np.zeros((2 * n_p + 2, 2 * n_p + 2))
    aug[:2 * n_p, :2 * n_p] = A * period
    aug[:2 * n_p, 2 * n_p:] = B * period
    E = scipy.linalg.expm(aug)
    Phi, Gam = E[:2 * n_p, :2 * n_p], E[:2 * n_p, 2 * n_p:]
    # measurement: reduced state from plant state
    T = np.zeros((2 * n_r, 2 * n_p))
    for off_r, off_p in ((0, 0), (n_r, n_p)):
        T[off_r:off_r + 2, off_p:off_p + 2] = np.eye(2)
        T[off_r + 2:off_r + n_r, off_p + 2:off_p + n_p] = P
    # controller linearization (numerical, from the law itself)
    zero = np.zeros(n_r)
    ref = Reference(q=q_r, qd=zero, qdd=zero, force_ff=np.zeros(2))
    eps = 1e-7
    x0 = np.concatenate([q_r, zero])
    K = -np.column_stack([
        (np.array(law.compute((x0 + eps * e)[:n_r], (x0 + eps * e)[n_r:], ref).force)
         - np.array(law.compute((x0 - eps * e)[:n_r], (x0 - eps * e)[n_r:], ref).force))
        / (2 * eps) for e in np.eye(2 * n_r)])
    if observer is None:
        F = _loop_with_delay(Phi, Gam, -K @ T, delay_samples)
    else:
        # and on the observer's sled disturbances (-I when the law compensates them)
        K_d = -np.column_stack([
            (np.array(law.compute(x0[:n_r], x0[n_r:], ref, disturbance=eps * e).force)
             - np.array(law.compute(x0[:n_r], x0[n_r:], ref, disturbance=-eps * e).force))
            / (2 * eps) for e in np.eye(2)])
        F = _loop_with_observer(Phi, Gam, np.hstack([K, K_d]), observer, plant, q_r, period,
                                delay_samples)
    poles = np.linalg.eigvals(F)
    with np.errstate(divide='ignore', invalid='ignore'):     # poles at 0: deadbeat, damped
        s = np.log(poles.astype(complex)) / period
        mag = np.abs(s)
        damping = np.where(np.isfinite(mag) & (mag > 1e-9), -s.real / mag, 1.0)
    return SampledLoop(poles=poles, damping=damping, spectral_radius=float(np.abs(poles).max()))


def _delay_line(d: int) -> tuple[np.ndarray, np.ndarray]:
    """Commands u_k, ..., u_{k-d+1} in a state of 2 d: (shift (2d, 2d), newest-entry (2d, 2)).
    The oldest, u_{k-d}, is the last block of the state before the shift."""
    shift = np.zeros((2 * d, 2 * d))
    for j in range(1, d):
        shift[2 * j:2 * j + 2, 2 * (j - 1):2 * j] = np.eye(2)
    entry = np.zeros((2 * d, 2))
    entry[:2] = np.eye(2)
    return shift, entry


def _loop_with_delay(Phi, Gam, feedback, delay_samples) -> np.ndarray:
    """z = [x_k, u_{k-1}, ..., u_{k-d}] with u_k = feedback @ x_k."""
    nx, d = Phi.shape[0], max(int(delay_samples), 0)
    if d == 0:
        return Phi + Gam @ feedback
    shift, entry = _delay_line(d)
    F = np.zeros((nx + 2 * d, nx + 2 * d))
    F[:nx, :nx] = Phi
    F[:nx, nx + 2 * (d - 1):] = Gam               # the oldest command acts now
    F[nx:, :nx] = entry @ feedback                 # newest command from this sample
    F[nx:, nx:] = shift
    return F


def _loop_with_observer(Phi, Gam, K, observer, plant, q_r, period, delay_samples) -> np.ndarray:
    """z = [x_k (plant), f_{k-1} (filtered strain), xp_k (observer prior), u_{k-1}..u_{k-d}]
    with u_k = -K x_k|k, x_k|k the observer's estimate from the reading of sample k (its state
    [q_i, q_i', d]: K (2, n_x) includes the law's answer to d)."""
    lin = observer.linearized(q_r)
    n_p, nx = plant.n_independent, Phi.shape[0]
    n_o, g = lin.transition.shape[0], len(lin.gauges)
    d = max(int(delay_samples), 0)
    alpha = observer.layout.filter_gain(period)
    C_p = observer.layout.strain_matrix(plant)[list(lin.gauges)]       # (g, n_p - 2)
    o_f, o_x, o_u = nx, nx + g, nx + g + n_o                             # offsets in z
    n_z = o_u + 2 * d
    # reading of sample k: encoders, and the filter's output f_k = (1 - a) f_{k-1} + a C_p e_k
    filtered = np.zeros((g, n_z))
    filtered[:, 2:n_p] = alpha * C_p
    filtered[:, o_f:o_x] = (1.0 - alpha) * np.eye(g)
    reading = np.zeros((2 + g, n_z))
    reading[:2, :2] = np.eye(2)
    reading[2:] = filtered
    prior = np.zeros((n_o, n_z))
    prior[:, o_x:o_u] = np.eye(n_o)
    estimate = prior + lin.gain @ (reading - lin.output_matrix @ prior)
    command = -K @ estimate                                             # u_k (2, n_z)
    if d == 0:
        applied = command
    else:
        applied = np.zeros((2, n_z))
        applied[:, n_z - 2:] = np.eye(2)                                  # u_{k-d}
    F = np.zeros((n_z, n_z))
    F[:nx, :nx] = Phi
    F[:nx] += Gam @ applied
    F[o_f:o_x] = filtered
    F[o_x:o_u] = lin.transition @ estimate + lin.input_matrix @ applied
    if d:
        shift, entry = _delay_line(d)
        F[o_u:] = entry @ command
        F[o_u:, o_u:] += shift
    return F


def first_mode_damping(loop: SampledLoop, period: float, band_hz=(0.5, 5.0)) -> float:
    """Smallest damping ratio among the poles in band_hz (the first elastic mode's band)."""
    with np.errstate(divide='ignore'):
        f = np.abs(np.log(loop.poles.astype(complex)) / period) / (2 * np.pi)
    sel = (f > band_hz[0]) & (f < band_hz[1])
    return float(loop.damping[sel].min()) if sel.any() else float('nan')


def stability_along(plant: LambdaModel, reduced: LambdaModel, law: ControlLaw, poses,
                    observer: KalmanObserver | None = None) -> dict:
    """Sampled-loop analysis at each pose (reduced q_i, deformed as given) at the plant's
    control period and command delay, the law reading ``observer``'s estimate (default: the
    true state); the worst figures over all poses, and the pose (index into ``poses``) of the
    least damped first mode."""
    period = plant.params.control_period
    loops = [sampled_closed_loop(plant, reduced, law, q, observer=observer) for q in poses]
    first = [first_mode_damping(lp, period) for lp in loops]
    worst = int(np.nanargmin(first))
    return {
        'poses': len(loops),
        'max_spectral_radius': max(lp.spectral_radius for lp in loops),
        'stable': all(lp.spectral_radius < 1.0 for lp in loops),
        'worst_damping': min(lp.worst_damping for lp in loops),
        'worst_first_mode_damping': first[worst],
        'worst_first_mode_pose': worst,
    }
