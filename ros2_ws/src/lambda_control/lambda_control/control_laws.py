"""Feedback control laws for the lambda robot, on the reduced model (ROS-free).

Every law takes the measured state in the reduced model's independent coordinates
q_i = [s1, s2, e1] (m) and rates, and a reference sample (desired q_i, q_i', q_i'' and the
feedforward force u_ff), and returns the sled forces [F1, F2] in N.

Sign convention: the tracking error is e = q_i - q_id (measured minus desired), so the feedback
terms enter with a minus sign, and every law returns exactly u_ff when e = e' = 0 (and d_hat = 0,
no friction feedforward).

The model-based laws are one family: feedback linearization of Mbar q_i'' = fbar + Bbar u
(Bbar is 3x2) through a weighted left inverse of Bbar::

    u = (Bbar^T W Bbar)^-1 Bbar^T W ( Mbar v - fbar ),   v = q_id'' - K_P e - K_D e'

r-nlc (the paper's eq. 6) takes W = I, the least-squares inverse Bbar^+ = (Bbar^T Bbar)^-1 Bbar^T.
nlc takes W = Mbar^-1, the inertia-weighted inverse; with Bbar = [I2; 0] that is collocated
partial feedback linearization (below), and Bbar^T Mbar^-1 Mbar v = v_s: the elastic rows of v,
and so every elastic gain, drop out. The two differ by their weighting only: "r-nlc beats nlc"
means "with elastic feedback beats without". Either takes the active damping term as an
option (the -lqr laws).

The printed formula omits q_id'' and writes +K_P e; with q_id'' it reduces to the feedforward
u_ff = Bbar^+ (Mbar q_id'' - fbar) on the trajectory, and with -K_P e positive gains restore.
Two inputs cannot assign three accelerations: with Bbar = [I2; 0] the law sets the sled rows
exactly and the elastic gains act only through the inertial coupling Mbar_se, with a sign
opposite to intuition (see gain_design).

nlc is collocated partial feedback linearization on the sleds; the elastic coordinate follows
its own dynamics driven by the sleds: u = Mt (s_d'' - K_P e_s - K_D e_s') - ft, with
Mt = M_ss - M_se M_ee^-1 M_es and ft = f_s - M_se M_ee^-1 f_e. The -lqr laws add
u_ad = -K_ad [e_e; e_e'] (active damping of the first mode, designed by LQR on each base law's
own linearized loop with the same weights). Besides the family: pd, u = u_ff - K_P e_s - K_D e_s'
(gains in N/m, N s/m), and ff, the feedforward alone (the reduced model's own error).

Disturbance compensation (``disturbance_compensation``, on by default): the observer estimates a
force d on each sled, Mbar q_i'' = fbar + Bbar (u + d) (friction above all, which the reduced
model lacks), and every feedback law subtracts it, u = u_law - d_hat: with Bbar = [I2; 0] the
sleds then see u_law, as on a robot without d, for either weighting (d enters where u does).
The feedforward alone (ff) takes no estimate and compensates nothing.

Friction feedforward (controllers.yaml ``friction_feedforward``; the plant's own law,
``lambda_dynamics.friction``, with the controller's identified values): the force the sleds'
friction takes at the desired sled velocities q_id' (smooth sign tanh(v / smoothing_velocity)),
added to the command of a law that does not subtract d_hat: ff, and every law with the
compensation off. A compensating law leaves it out: the observer's input force would carry the
feedforward (it has no friction model of its own), so its d_hat is the whole sled friction, not
what the friction model lacks; the law with both would count the friction twice.

The laws are registered by name in ``REGISTRY`` (a ``LawSpec`` each: its structure, weighting,
active damping and the gains it reads); ``LAWS``, ``FEEDBACK_LAWS``, ``ControlLaw``, the gain
design and the list in docs/controllers.md read it.

All laws saturate at the force limit (``saturated``), never return NaN (on a model failure or
non-finite result they fall back to the safe command, a PD hold towards the reference sleds, or
zero force when the state itself is not finite, and ``fallback_reason`` says why).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum
from types import MappingProxyType

import numpy as np

from lambda_dynamics.friction import Friction
from lambda_dynamics.model import LambdaModel, LoopClosureError, SingularConfigurationError


class Structure(Enum):
    """How a law computes its command."""

    FEEDFORWARD = 'feedforward alone'          # u = u_ff
    SLED_PD = 'PD on the sleds'                # u = u_ff - K_P e_s - K_D e_s'
    LINEARIZING = 'feedback linearization'     # through a weighted left inverse of Bbar


class Weighting(Enum):
    """W of the feedback-linearizing laws' left inverse (Bbar^T W Bbar)^-1 Bbar^T W."""

    IDENTITY = 'identity'                   # W = I: Bbar^+, the elastic rows of v act
    INVERSE_INERTIA = 'inverse inertia'     # W = Mbar^-1: the elastic gains drop out


@dataclass(frozen=True)
class LawSpec:
    """One control law of the registry: its name, a one-line description, its structure, the
    weighting W (feedback-linearizing laws only), and for a law with active damping the
    ``Gains`` field of its gain (2, 2 n_e) and the base law whose loop it is designed on."""

    name: str
    description: str
    structure: Structure
    weighting: Weighting | None = None
    active_damping: str = ''
    base: str = ''

    def __post_init__(self):
        if (self.weighting is None) != (self.structure is not Structure.LINEARIZING):
            raise ValueError(f'{self.name}: a weighting belongs to the linearizing laws only')
        if bool(self.active_damping) != bool(self.base):
            raise ValueError(f'{self.name}: active damping needs its gain and its base law')

    @property
    def feedback(self) -> bool:
        """Whether the law feeds back the state at all (ff does not)."""
        return self.structure is not Structure.FEEDFORWARD

    @property
    def elastic_feedback(self) -> bool:
        """Whether the elastic state acts on the command: through the elastic gains (W = I)
        or through the active damping."""
        return self.weighting is Weighting.IDENTITY or bool(self.active_damping)

    @property
    def gains(self) -> tuple:
        """The ``Gains`` fields the law reads (every law's fallback also reads pd_kp, pd_kd)."""
        if self.structure is Structure.SLED_PD:
            return ('pd_kp', 'pd_kd')
        if self.structure is Structure.LINEARIZING:
            return ('kp', 'kd') + ((self.active_damping,) if self.active_damping else ())
        return ()

    def with_active_damping(self, name: str, gain: str, description: str) -> LawSpec:
        """This law plus the active damping with the ``Gains`` field ``gain``."""
        return replace(self, name=name, description=description, active_damping=gain,
                       base=self.name)


_RNLC = LawSpec('r-nlc', "feedback linearization through Bbar^+ (the paper's eq. 6): elastic "
                'gains act through the coupling Mbar_se', Structure.LINEARIZING,
                Weighting.IDENTITY)
_NLC = LawSpec('nlc', 'collocated partial feedback linearization of the sleds (the earlier '
               'nonlinear controller): no elastic feedback', Structure.LINEARIZING,
               Weighting.INVERSE_INERTIA)
#: every control law by name, in the order the tools list them
REGISTRY = MappingProxyType({spec.name: spec for spec in (
    _RNLC,
    _RNLC.with_active_damping('r-nlc-lqr', 'active_damping',
                              'r-nlc plus active damping of the first mode'),
    _NLC,
    _NLC.with_active_damping('nlc-lqr', 'active_damping_nlc',
                             'nlc plus active damping of the first mode'),
    LawSpec('pd', 'independent PD on the sleds plus the feedforward', Structure.SLED_PD),
    LawSpec('ff', 'the feedforward alone, a baseline', Structure.FEEDFORWARD),
)})
LAWS = tuple(REGISTRY)
FEEDBACK_LAWS = tuple(name for name, spec in REGISTRY.items() if spec.feedback)


def law_spec(name: str) -> LawSpec:
    """The registered law ``name``; ValueError naming the known laws."""
    spec = REGISTRY.get(name)
    if spec is None:
        raise ValueError(f"unknown control law '{name}' (known: {', '.join(LAWS)})")
    return spec


@dataclass(frozen=True)
class Gains:
    """Gains of all laws. kp, kd: (n_i,) for r-nlc/nlc (1/s^2, 1/s); pd_kp, pd_kd: (2,) N/m,
    N s/m; active_damping, active_damping_nlc: (2, 2 n_e) on [e, e'] (N/m, N s/m) of r-nlc-lqr
    and nlc-lqr."""

    kp: tuple
    kd: tuple
    pd_kp: tuple
    pd_kd: tuple
    active_damping: tuple = ()
    active_damping_nlc: tuple = ()
    meta: dict = field(default_factory=dict, compare=False)

    def as_dict(self) -> dict:
        return {'kp': list(self.kp), 'kd': list(self.kd), 'pd_kp': list(self.pd_kp),
                'pd_kd': list(self.pd_kd),
                'active_damping': [list(r) for r in self.active_damping],
                'active_damping_nlc': [list(r) for r in self.active_damping_nlc]}


@dataclass(frozen=True)
class Reference:
    """One reference sample in reduced coordinates: q, qd, qdd (n_i,), force_ff (2,) N."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    force_ff: np.ndarray


@dataclass
class ControlOutput:
    force: tuple            # (F1, F2) N, saturated
    saturated: bool
    fallback_reason: str    # '' when the law itself produced the command
    beta: tuple             # dependent coordinates solved (warm start for the next call)


class ControlLaw:
    """One of LAWS (``spec``: its entry in REGISTRY) bound to the reduced model, its gains and
    the force limit; ``disturbance_compensation``: subtract the estimated sled disturbance
    d_hat from the command (feedback laws only; controllers.yaml, observer:);
    ``friction_feedforward``: the sled friction law fed forward on the desired sled velocities
    when the law does not compensate (None: none; ``settings.friction_feedforward``)."""

    def __init__(self, name: str, model: LambdaModel, gains: Gains, force_limit: float,
                 disturbance_compensation: bool = True,
                 friction_feedforward: Friction | None = None):
        self.spec = spec = law_spec(name)
        self.name = name
        self.model = model
        self.gains = gains
        self.force_limit = float(force_limit)
        self.compensates = bool(disturbance_compensation) and spec.feedback
        # d_hat already holds the friction a compensating law would feed forward (see above)
        self.friction = None if self.compensates else friction_feedforward
        self.n = model.n_independent
        expected = np.vstack([np.eye(2), np.zeros((self.n - 2, 2))])
        if not np.array_equal(model.input_matrix_independent, expected):
            raise ValueError('the laws assume Bbar = [I2; 0] (forces act on the sleds)')
        self._kp = [float(v) for v in gains.kp]
        self._kd = [float(v) for v in gains.kd]
        self._pd = ([float(v) for v in gains.pd_kp], [float(v) for v in gains.pd_kd])
        ad = getattr(gains, spec.active_damping) if spec.active_damping else None
        self._ad = [[float(v) for v in row] for row in ad] if ad is not None else None
        self._inertia_weighted = spec.weighting is Weighting.INVERSE_INERTIA
        self._mu = model.modal_masses.tolist()
        self._beta = tuple(float(b) for b in model.home()[0][2:4])
        # the command of the law's structure, (u, beta) = command(q, qd, r, rd, rdd, uff); None:
        # the feedforward alone, which needs no call on the 1 kHz path
        self._command = {Structure.FEEDFORWARD: None, Structure.SLED_PD: self._pd_law,
                         Structure.LINEARIZING: self._model_law}[spec.structure]

    def compute(self, q_i, qd_i, ref: Reference, disturbance=(0.0, 0.0)) -> ControlOutput:
        """Command for measured (q_i, qd_i) (n_i,) and the reference sample; ``disturbance``
        (2,) N: the estimated sled disturbance d_hat, subtracted when the law compensates;
        otherwise the friction feedforward at the reference's sled velocities is added."""
        q = [float(v) for v in q_i]
        qd = [float(v) for v in qd_i]
        r, rd, rdd = (list(map(float, ref.q)), list(map(float, ref.qd)),
                      list(map(float, ref.qdd)))
        uff = (float(ref.force_ff[0]), float(ref.force_ff[1]))
        reason = ''
        command = self._command
        try:
            u, beta = (uff, self._beta) if command is None else command(q, qd, r, rd, rdd, uff)
            if self.compensates:
                u = (u[0] - float(disturbance[0]), u[1] - float(disturbance[1]))
            elif self.friction is not None:     # the force the friction takes at q_id'
                u = (u[0] - self.friction.force(rd[0]), u[1] - self.friction.force(rd[1]))
            if not (math.isfinite(u[0]) and math.isfinite(u[1])):
                reason = 'non-finite control law output'
        except (LoopClosureError, SingularConfigurationError, ZeroDivisionError,
                OverflowError, ValueError) as error:
            reason = f'model evaluation failed: {error}'
        if reason:
            u = self.safe_command(q, qd, r, rd)
        else:
            self._beta = beta
        lim = self.force_limit
        sat = (max(-lim, min(lim, u[0])), max(-lim, min(lim, u[1])))
        return ControlOutput(force=sat, saturated=sat != tuple(u), fallback_reason=reason,
                             beta=self._beta)

    def safe_command(self, q, qd, r, rd) -> tuple:
        """PD hold of the sleds towards the reference (no model), saturated at the force
        limit, or zero if anything is NaN."""
        try:
            u, _ = self._pd_law(q, qd, r, rd, None, (0.0, 0.0))
        except (TypeError, ValueError):
            return (0.0, 0.0)
        if not all(math.isfinite(v) for v in u):
            return (0.0, 0.0)
        lim = self.force_limit
        return (max(-lim, min(lim, u[0])), max(-lim, min(lim, u[1])))

    def feedback_gains(self) -> tuple[list, list]:
        """(kp, kd) of the law's feedback: (n_i,) each for the linearizing laws (1/s^2, 1/s,
        on [s1, s2, e...]), (2,) for pd (N/m, N s/m, on the sleds); ((), ()) for ff."""
        structure = self.spec.structure
        if structure is Structure.LINEARIZING:
            return list(self._kp), list(self._kd)
        if structure is Structure.SLED_PD:
            return list(self._pd[0]), list(self._pd[1])
        return [], []

    def check_feedback_gains(self, kp, kd) -> str:
        """Why (kp, kd) cannot replace ``feedback_gains`` ('' if they can): the same lengths,
        finite."""
        now = self.feedback_gains()
        if not now[0]:
            return f'{self.name} has no feedback gains'
        for name, new, old in zip(('kp', 'kd'), (kp, kd), now):
            if len(new) != len(old):
                return f'{name} of {self.name} takes {len(old)} values, got {len(new)}'
            if not all(math.isfinite(float(v)) for v in new):
                return f'{name} must be finite, got {list(new)}'
        return ''

    def set_feedback_gains(self, kp, kd) -> None:
        """Replace ``feedback_gains`` from the next ``compute`` on (one assignment each: a
        loop thread computing meanwhile takes the old or the new); ValueError as
        ``check_feedback_gains``."""
        refused = self.check_feedback_gains(kp, kd)
        if refused:
            raise ValueError(refused)
        kp, kd = [float(v) for v in kp], [float(v) for v in kd]
        if self.spec.structure is Structure.LINEARIZING:
            self._kp, self._kd = kp, kd
        else:
            self._pd = (kp, kd)

    # the commands by structure: (u, beta) from the state, the reference and u_ff (lists)

    def _pd_law(self, q, qd, r, rd, rdd, uff):
        kp, kd = self._pd
        return (uff[0] - kp[0] * (q[0] - r[0]) - kd[0] * (qd[0] - rd[0]),
                uff[1] - kp[1] * (q[1] - r[1]) - kd[1] * (qd[1] - rd[1])), self._beta

    def _model_law(self, q, qd, r, rd, rdd, uff):
        a00, a01, a11, pa, pb, fs0, fs1, fe, b1, b2, _, _ = self.model.fast.blocks(
            q, qd, self._beta[0], self._beta[1])
        kp, kd = self._kp, self._kd
        v = [rdd[j] - kp[j] * (q[j] - r[j]) - kd[j] * (qd[j] - rd[j]) for j in range(self.n)]
        if self._inertia_weighted:
            # W = Mbar^-1: the Schur complement of the elastic block and its bias terms
            m00, m01, m11, u0, u1 = a00, a01, a11, fs0, fs1
            for j, mu in enumerate(self._mu):
                m00 -= pa[j] * pa[j] / mu
                m01 -= pa[j] * pb[j] / mu
                m11 -= pb[j] * pb[j] / mu
                u0 -= pa[j] * fe[j] / mu
                u1 -= pb[j] * fe[j] / mu
            u0, u1 = m00 * v[0] + m01 * v[1] - u0, m01 * v[0] + m11 * v[1] - u1
        else:
            # W = I: Bbar^+ = [I2 0] for Bbar = [I2; 0]: the sled rows of Mbar v - fbar
            u0 = a00 * v[0] + a01 * v[1] - fs0
            u1 = a01 * v[0] + a11 * v[1] - fs1
            for j in range(len(fe)):
                u0 += pa[j] * v[2 + j]
                u1 += pb[j] * v[2 + j]
        if self._ad is not None:
            n_e = self.n - 2
            err = [q[2 + j] - r[2 + j] for j in range(n_e)] + \
                  [qd[2 + j] - rd[2 + j] for j in range(n_e)]
            u0 -= sum(k * x for k, x in zip(self._ad[0], err))
            u1 -= sum(k * x for k, x in zip(self._ad[1], err))
        return (u0, u1), (b1, b2)
