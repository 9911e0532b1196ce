"""The extended Kalman filter of the estimator ``ekf`` (ROS-free).

``KalmanObserver`` (estimator ``ekf``, the default): an extended Kalman filter on the reduced
model with a disturbance force on each sled, Mbar q_i'' = fbar + Bbar (u + d)
(lambda_dynamics.model), with the state x = [q_i, q_i', d] = [s1, s2, e1, s1', s2', e1', d1, d2]
(m, m/s, N), run once per sensor sample with the drives' force of the last period (the sample's
``drive_force``) as input u, predicting over the time since the previous sample (several periods
when samples were skipped), and the robot's sensors (lambda_hardware.sensors) as measurements:

- encoders: z = s_k (quantization as noise, resolution^2 / 12);
- strain gauges: z = (h/2) phi''(x_g) e (+ offset), the reduced model's shape-function curvature
  at the gauge. A gauge on an arm without elastic coordinates in the reduced model (arm 2 with
  the default model) has a zero row: it is not used (``unused_gauges``).

d is a random walk (process noise ``disturbance_noise``): what the model lacks on the sleds,
sled friction first, a force that changes sign with the sled's velocity; the encoders observe
it through the sleds' accelerations. The laws feed back -d_hat (control_laws).

Why an EKF and not a UKF: the measurement model is linear, and over one 1 ms period the
dynamics are close to linear, so the EKF's first-order covariance propagation loses nothing a
UKF would keep, at a fraction of the cost (a UKF needs 2n + 1 = 13 model evaluations per period,
the EKF 2). The mean is propagated with the full nonlinear model, the acceleration held over the
period (exact for a held force; a semi-implicit Euler step would bias the velocity estimate by
half a period's acceleration against the encoders); the Jacobian of the accelerations is
refreshed by finite differences one column per period (all eight every eight periods: the
pose moves by millimetres in that time, the Jacobian by a fraction of a percent; the columns of
d are the model's own input matrix), which keeps the cost per period constant.

The filter owns its parts, one module each: the gauge tare at rest (``tare``: the offsets),
the health bookkeeping (``health``: gates, gauges taken out, NIS, the unhealthy latch) and its
steady-state linearization for the loop analysis (``linear``).

The arithmetic of a period is compiled (numba, cached on disk beside this file): ``_propagate``
(the mean and covariance over one period from the model's accelerations, which come from the
reduced model's own compiled kernel, ``LambdaModel.kernels.accelerations``), ``_innovations``
(the prior's innovations and their variances, which the health's gates judge in Python) and
``_correct`` (the gauges' least-squares combination, the Kalman gain, the new mean and
covariance, the NIS). In numpy the same period took some 20 calls on 6x6 arrays, most of its
time their per-call overhead; the class keeps the decisions (which readings, which update
structure, health) and calls each of them once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from operator import attrgetter

import numpy as np
from numba import njit

from lambda_dynamics.codegen import KERNEL_OK, loop_solve_error
from lambda_dynamics.model import LambdaModel, LoopClosureError
from lambda_hardware.sensors import SensorLayout, SensorReading

from .estimate import Estimate
from .health import FilterHealth, determines
from .linear import LinearObserver, linearize_observer
from .settings import ObserverSettings
from .tare import GaugeTare

# the longest gap between two sensor samples the filter predicts through (0.5 s at 1 kHz)
MAX_PREDICTION_PERIODS = 500
# disturbance forces in the state: one per sled, where the drives act (Bbar = [I2; 0])
N_DISTURBANCES = 2


class KalmanObserver:
    """Extended Kalman filter on the reduced model (see the module docstring).

    reduced: the controllers' model; layout: the robot's sensors; settings: the tuning;
    period: s per step (the control period). State x (n_x,) = [q_i, q_i', d] (m, m/s, N),
    covariance P (n_x, n_x). The per-period arithmetic is compiled (the module's
    ``_propagate``, ``_innovations``, ``_correct``); ``tare`` (the gauge offsets) and
    ``health`` (gates, gauges taken out, NIS, the latch) are its parts.
    """

    name = 'ekf'

    def __init__(self, reduced: LambdaModel, layout: SensorLayout, settings: ObserverSettings,
                 period: float):
        self.model = reduced
        self.layout = layout
        self.settings = settings
        self.h = h = float(period)
        n_i = reduced.n_independent
        #: state [q_i (n_i), q_i' (n_i), d (n_d)]: the disturbance forces after the rates
        self.n_i, self.n_d = n_i, N_DISTURBANCES
        self.n_x = 2 * n_i + self.n_d
        n_e = n_i - 2
        rows = layout.strain_matrix(reduced)           # strain per elastic coordinate
        nonzero = np.any(rows != 0.0, axis=1)
        #: indices of the gauges the model can use, and of those it cannot (zero rows)
        self.gauges = tuple(int(g) for g in np.flatnonzero(nonzero))
        self.unused_gauges = tuple(int(g) for g in np.flatnonzero(~nonzero))
        self.C = np.ascontiguousarray(rows[list(self.gauges)])
        self._gauge_index = np.array(self.gauges, dtype=np.int64)
        self.r_encoder = max(layout.encoder_resolution ** 2 / 12.0, 1e-18)
        self.r_gauge = layout.gauge_noise ** 2 + settings.gauge_model_noise ** 2
        sig = np.array([settings.sled_acceleration_noise] * 2
                       + [settings.elastic_acceleration_noise] * n_e)
        # an unmodelled acceleration of standard deviation sigma, constant over each period
        # (piecewise-constant white noise): G G^T sigma^2 with G = [h^2/2, h]; d a random walk
        # of diffusion disturbance_noise (N^2 per s)
        self.Q = np.zeros((self.n_x, self.n_x))
        self.Q[:2 * n_i, :2 * n_i] = np.block(
            [[np.diag(sig ** 2 * h ** 4 / 4), np.diag(sig ** 2 * h ** 3 / 2)],
             [np.diag(sig ** 2 * h ** 3 / 2), np.diag(sig ** 2 * h ** 2)]])
        self.Q[2 * n_i:, 2 * n_i:] = settings.disturbance_noise ** 2 * h * np.eye(self.n_d)
        s0 = settings.initial_sigma
        self.P0 = np.diag(np.array([s0[0]] * 2 + [s0[1]] * n_e + [s0[2]] * 2 + [s0[3]] * n_e
                                   + [settings.disturbance_initial_sigma] * self.n_d) ** 2)
        # finite-difference steps (m, m/s, N)
        self._fd = [1e-6] * n_i + [1e-4] * n_i + [1e-2] * self.n_d
        self._steps = np.diag(self._fd)                   # row j: x's step in coordinate j
        self._F0 = np.eye(self.n_x)
        self._F0[:n_i, n_i:2 * n_i] += h * np.eye(n_i)
        self._accelerations = reduced.kernels.accelerations
        self._updates = {}
        # the prior's innovations and variances, written by _innovations every update:
        # encoders [innovation (m), variance (m^2)] x 2; used gauges [innovation, variance,
        # tared reading] x G_used (strain, strain^2, strain)
        self._encoder_prior = np.zeros((2, 2))
        self._gauge_prior = np.zeros((3, len(self.gauges)))
        self.tare = GaugeTare(rows, self.rest_deflection, settings.tare_samples,
                              settings.rest_tolerance)
        self._offsets = np.array(self.tare.offsets, dtype=float)    # the tare's, as an array
        # exact readings at rest repeat legitimately: no stuck gauges without noise
        self.health = FilterHealth(settings, self.C, self.gauges, layout.n_gauges,
                                   detect_stuck=not (layout.ideal or layout.gauge_noise == 0.0))
        self.reset()

    # --- state -----------------------------------------------------------------------------

    def reset(self, sled_position=None, elastic=None) -> None:
        """At rest at ``sled_position`` (default: where the first reading's encoders are) with
        elastic coordinates ``elastic`` (default: the static deflection there, zero without
        in-plane gravity), no disturbance force, the initial covariance, health restored
        (gauges taken out get another chance). The tare (offsets) is kept once done: the
        offsets belong to the gauges, not to the run."""
        self._from_first_reading = sled_position is None
        self._encoders = ()
        n_i = self.n_i
        q = self.model.home()[0][self.model.independent].copy()
        if sled_position is not None:
            q[:2] = sled_position
        q[2:] = self.rest_deflection(q[:2]) if elastic is None else elastic
        self.x = np.concatenate([q, np.zeros(n_i + self.n_d)])
        self.P = self.P0.copy()
        self._beta = tuple(float(b) for b in self.model.branch_angles(q[:2]))
        self._F = self._F0.copy()           # refreshed column by column (see _predict)
        self._A_col = 0
        self.health.reset()
        self._last_time = None
        self._last_force = (0.0, 0.0)

    # what the parts hold, read through the filter
    ready = property(attrgetter('tare.done'), doc='The tare is done: the gauges (and with them '
                     'the elastic state) are in the filter.')
    offsets = property(attrgetter('tare.offsets'),
                       doc="The gauges' offsets (G,) strain, from the tare (zero before it).")
    healthy = property(attrgetter('health.healthy'), doc='False (latched until ``reset``) when '
                       'the controller must stop; ``reason`` says why.')
    reason = property(attrgetter('health.reason'), doc="Why unhealthy ('' while healthy).")
    failed = property(attrgetter('health.failed'), doc='Layout indices of the gauges taken out.')
    nis_mean = property(attrgetter('health.nis_mean'), doc='Windowed normalized innovation '
                        'squared per measurement (1: consistent).')

    def rest_deflection(self, sled_position) -> np.ndarray:
        """The elastic coordinates (m) of the reduced model at rest with the sleds at
        ``sled_position``: the static deflection under in-plane gravity (zero without), from
        the elastic rows of the equations (no sled force reaches them, Bbar = [I2; 0])."""
        m = self.model
        if not any(m.params.gravity):
            return np.zeros(self.n_i - 2)
        q_i = np.concatenate([np.asarray(sled_position, dtype=float), np.zeros(self.n_i - 2)])
        q, qd = m.complete(q_i, np.zeros(self.n_i))
        return m.applied_forces(q, qd)[4:] / m.modal_stiffnesses

    def linearized(self, q_i) -> LinearObserver:
        """The filter in steady state, linearized at rest at the reduced pose q_i (n_i,), for
        the linear analysis of the loop (``linear.linearize_observer``)."""
        return linearize_observer(self, q_i)

    # --- one period --------------------------------------------------------------------------

    def step(self, reading: SensorReading, force=None) -> Estimate:
        """Predict from the previous sample to ``reading`` with ``force`` (2,) N held (default:
        the reading's drive_force, the force the drives applied) and update with ``reading``."""
        health = self.health
        strain, enc = reading.strain, reading.sled_position
        self._encoders = enc
        force = reading.drive_force if force is None else force
        if len(strain) != self.layout.n_gauges or len(enc) != 2:
            health.fail(f'sensor reading of the wrong size ({len(enc)} encoders, '
                        f'{len(strain)} gauges; expected 2 and {self.layout.n_gauges})')
        if not health.healthy:
            return self._estimate(reading.time, 0, 0)
        strain = strain.tolist() if isinstance(strain, np.ndarray) else [float(v) for v in strain]
        enc = enc.tolist() if isinstance(enc, np.ndarray) else [float(v) for v in enc]
        if self._from_first_reading:
            self._start_at(enc)
        if not self.tare.done:
            self._collect_tare(enc, strain)
        health.check_stuck(strain)
        u = (float(force[0]), float(force[1]))
        if not (math.isfinite(u[0]) and math.isfinite(u[1])):
            u = self._last_force            # a drive without a valid report: the last one
        self._last_force = u
        periods = self._periods_to(reading.time)
        if periods is None:
            return self._estimate(reading.time, 0, 0)
        for _ in range(periods):
            self._predict(u)
        used = rejected = 0
        if health.healthy:
            used, rejected = self._update(enc, strain)
        if not _finite(self.x, self.P):
            health.fail('the estimate is not finite (filter diverged)')
        return self._estimate(reading.time, used, rejected)

    def _start_at(self, enc) -> None:
        """Start at the first reading's sleds (encoders (2,) m) when they are a pose."""
        if not all(math.isfinite(v) for v in enc):
            return
        try:
            self._beta = tuple(float(b) for b in self.model.branch_angles(enc))
            self.x = np.concatenate([enc, self.x[2:]])
            self._from_first_reading = False
        except LoopClosureError:
            pass                            # no pose the robot can be in: wait for one

    def _collect_tare(self, enc, strain) -> None:
        """One reading into the tare; when that completes it, gauges mostly invalid during it
        are taken out and the elastic state starts at the rest deflection."""
        if self.tare.add(enc, strain):
            self._offsets = np.array(self.tare.offsets, dtype=float)
            self.health.take_out(self.tare.invalid)
            self.x = np.concatenate([self.x[:2], self.tare.rest, self.x[self.n_i:]])

    def _periods_to(self, time: float) -> int | None:
        """Control periods from the previous sample to ``time`` (s) (1 for the first); None,
        and the filter fails, when the samples are further apart than it predicts through."""
        periods = 1
        if self._last_time is not None:
            periods = round((time - self._last_time) / self.h)
            if not 0 <= periods <= MAX_PREDICTION_PERIODS:
                self.health.fail(f'sensor samples {time - self._last_time:.3g} s apart: '
                                 'the estimate is lost')
                return None
        self._last_time = time
        return periods

    def _predict(self, u) -> None:
        """One period's prediction of x and P with the drives' force u (2,) N held over it:
        the model's accelerations under u + d at x and at x stepped in coordinate j (one
        column of their Jacobian, see the module docstring), then ``_propagate``."""
        n_i, j = self.n_i, self._A_col
        acc, x_now = self._accelerations, self.x
        x_j = x_now + self._steps[j]
        r, d = n_i, 2 * n_i                 # where the rates and the disturbances start
        try:
            # the sleds feel the drives' force plus the disturbance
            status, a, b1, b2 = acc(x_now[:r], x_now[r:d], u[0] + x_now[d], u[1] + x_now[d + 1],
                                    *self._beta)
            if status == KERNEL_OK:
                status, a_j, b1_j, b2_j = acc(x_j[:r], x_j[r:d], u[0] + x_j[d], u[1] + x_j[d + 1],
                                              b1, b2)
                if status != KERNEL_OK:
                    x_now, b1, b2 = x_j, b1_j, b2_j
        except ZeroDivisionError as error:
            self.health.fail(f'model evaluation failed: {error}')
            return
        if status != KERNEL_OK:
            error = loop_solve_error(status, float(x_now[0]), float(x_now[1]), b1, b2)
            self.health.fail(f'model evaluation failed: {error}')
            return
        self._beta = (b1, b2)
        # new arrays, never changed in place: the estimates handed out hold views of them
        x, P = np.empty(self.n_x), np.empty((self.n_x, self.n_x))
        _propagate(x_now, self.P, self._F, self.Q, a, a_j, j, self.h, self._fd[j], x, P)
        self.x, self.P = x, P
        self._A_col = (j + 1) % self.n_x

    # --- the update ---------------------------------------------------------------------------

    def _update(self, enc, strain) -> tuple[int, int]:
        """The update with the readings (encoders (2,) m, gauges (G,) strain) that pass the
        health's gates; (scalar measurements used, readings rejected)."""
        health, encoders, gauges = self.health, self._encoder_prior, self._gauge_prior
        _innovations(self.x, self.P, enc[0], enc[1], np.array(strain, dtype=float),
                     self._offsets, self.C, self._gauge_index, self.r_encoder, self.r_gauge,
                     encoders, gauges)
        enc_ok, rejected = health.gate_encoders(*encoders.tolist())
        if not health.healthy:
            return 0, rejected
        g_ok = ()
        if self.tare.done:
            innovations, variances, _ = gauges.tolist()
            g_ok, gauges_rejected = health.gate_gauges(innovations, variances)
            rejected += gauges_rejected
        health.check_observable()
        if not health.healthy:
            return 0, rejected
        update = self._update_for(tuple(enc_ok), tuple(g_ok))
        if not update.measurements:
            return 0, rejected
        x, P = np.empty(self.n_x), np.empty((self.n_x, self.n_x))
        nis = _correct(self.x, self.P, update.index, update.sleds, update.R, update.L,
                       update.rows, update.gauges, encoders, gauges, self.r_gauge, x, P)
        self.x, self.P = x, P
        health.record_nis(nis, update.measurements, self.tare.done)
        return update.measurements, rejected

    def _update_for(self, enc_ok: tuple, g_ok: tuple) -> _UpdateStructure:
        """The update's structure for this combination of usable measurements (cached)."""
        key = (enc_ok, g_ok)
        found = self._updates.get(key)
        if found is not None:
            return found
        n_i, n_e = self.n_i, self.n_i - 2
        sleds = [k for k in (0, 1) if enc_ok[k]]
        working = np.array(g_ok, dtype=bool) if g_ok else np.zeros(len(self.gauges), bool)
        C = self.C[working]
        L, rows, gauges = np.zeros((0, 0)), np.zeros((0, n_e)), np.zeros(0, dtype=np.int64)
        R_e = np.zeros((0, 0))
        if determines(C):
            G_inv = np.linalg.inv(C.T @ C)
            L, rows = np.ascontiguousarray(G_inv @ C.T), np.ascontiguousarray(C)
            gauges = np.flatnonzero(working).astype(np.int64)
            R_e = self.r_gauge * G_inv
        index = sleds + (list(range(2, n_i)) if L.size else [])
        m = len(index)
        R = np.zeros((m, m))
        R[:len(sleds), :len(sleds)] = np.diag([self.r_encoder] * len(sleds))
        if L.size:
            R[len(sleds):, len(sleds):] = R_e
        found = _UpdateStructure(
            index=np.array(index, dtype=np.int64), sleds=len(sleds), R=R, L=L, rows=rows,
            gauges=gauges, measurements=len(sleds) + (len(gauges) if L.size else 0))
        self._updates[key] = found
        return found

    def _estimate(self, time: float, used: int, rejected: int) -> Estimate:
        n_i, x, health = self.n_i, self.x, self.health
        # views: x and P are replaced, never changed in place, so these stay what they were
        return Estimate(time=float(time), q=x[:n_i], qd=x[n_i:2 * n_i],
                        variance=self.P.diagonal()[:2 * n_i],
                        nis=health.last_nis if used else 0.0,
                        nis_mean=health.nis_mean, measurements=used, rejected=rejected,
                        failed_gauges=tuple(sorted(health.failed)), ready=self.tare.done,
                        healthy=health.healthy, reason=health.reason, encoders=self._encoders,
                        d_hat=x[2 * n_i:], d_variance=self.P.diagonal()[2 * n_i:])


@dataclass(frozen=True)
class _UpdateStructure:
    """For one set of usable measurements (``_correct`` takes them as they are): the observed
    state indices ``index`` (m,) (the accepted sleds', then the elastic coordinates' when the
    accepted gauges determine them), how many of them are sleds, their measurement covariance
    R (m, m) (m^2), the accepted gauges' least-squares map L (n_e, G_acc) and rows (G_acc, n_e)
    with their indices among the used gauges ``gauges`` (G_acc,) (empty without enough gauges),
    the number of scalar measurements."""

    index: np.ndarray
    sleds: int
    R: np.ndarray
    L: np.ndarray
    rows: np.ndarray
    gauges: np.ndarray
    measurements: int


# --- the compiled arithmetic of one period (numba; cached beside this file) --------------------
# x (n,) is [q_i (m), q_i' (m/s), d (N)], n = 2 n_i + n_d, P (n, n) its covariance (SI units
# squared), n_i the reduced model's independent coordinates (sleds first, then the elastic
# ones), n_d the disturbance forces (one per sled); every function writes its results into
# arrays the caller passes (x and P are replaced, never changed in place: the estimates handed
# out hold views of them).

_VEC, _MAT, _IDX = 'float64[::1]', 'float64[:, ::1]', 'int64[::1]'


@njit(f'void({_VEC}, {_MAT}, {_MAT}, {_MAT}, {_VEC}, {_VEC}, int64, float64, float64, {_VEC}, '
      f'{_MAT})', cache=True)
def _propagate(x, P, F, Q, a, a_j, j, h, step, x_new, P_new):
    """One period of the prediction from x, P to x_new, P_new.

    a (n_i,): q_i'' (m/s^2) at x with the period's force plus d; a_j (n_i,) the same at x
    stepped by ``step`` (m, m/s or N) in coordinate j: column j of the rates' rows of the
    transition F = I + h [[0, I, 0], [da/dq, da/dq', da/dd], [0, 0, 0]] (n, n) is refreshed
    from them (in place: F is the filter's own, its other columns from earlier periods). The
    mean holds the acceleration over the period h (s): q_i' + h a, q_i + h (q_i' + that) / 2,
    d unchanged (a random walk); the covariance is F P F^T + Q (Q the process noise of one
    period).
    """
    n_i, n = a.size, x.size
    for k in range(n_i):
        F[n_i + k, j] = h * (a_j[k] - a[k]) / step
    if n_i <= j < 2 * n_i:
        F[j, j] += 1.0
    for k in range(n_i):
        v = x[n_i + k]
        w = v + h * a[k]
        x_new[k] = x[k] + 0.5 * h * (v + w)
        x_new[n_i + k] = w
    for k in range(2 * n_i, n):
        x_new[k] = x[k]
    FP = np.empty((n, n))
    for r in range(n):
        for c in range(n):
            s = 0.0
            for k in range(n):
                s += F[r, k] * P[k, c]
            FP[r, c] = s
    for r in range(n):
        for c in range(n):
            s = 0.0
            for k in range(n):
                s += FP[r, k] * F[c, k]
            P_new[r, c] = s + Q[r, c]


@njit(f'void({_VEC}, {_MAT}, float64, float64, {_VEC}, {_VEC}, {_MAT}, {_IDX}, float64, '
      f'float64, {_MAT}, {_MAT})', cache=True)
def _innovations(x, P, enc0, enc1, strain, offsets, C, gauges, r_encoder, r_gauge, encoders,
                 readings):
    """The readings' innovations against the prior x, P and their predicted variances, for the
    health's gates.

    enc0, enc1: the encoders (m); strain, offsets (G,): every gauge's reading and offset; C
    (G_used, n_e) the used gauges' strain per elastic coordinate (per m), ``gauges`` (G_used,)
    their layout indices; r_encoder (m^2), r_gauge: the readings' noise variances. Writes
    ``encoders`` (2, 2): [innovations (m), variances (m^2)] of the two encoders, and
    ``readings`` (3, G_used): [innovations, variances c^T P_ee c + R, tared readings] of the
    used gauges (strain, strain^2, strain).
    """
    encoders[0, 0] = enc0 - x[0]
    encoders[0, 1] = enc1 - x[1]
    encoders[1, 0] = P[0, 0] + r_encoder
    encoders[1, 1] = P[1, 1] + r_encoder
    n_e = C.shape[1]
    for k in range(gauges.size):
        g = gauges[k]
        z = strain[g] - offsets[g]
        v = z
        for i in range(n_e):
            v -= C[k, i] * x[2 + i]
        var = r_gauge
        for i in range(n_e):
            for m in range(n_e):
                var += C[k, i] * P[2 + i, 2 + m] * C[k, m]
        readings[0, k] = v
        readings[1, k] = var
        readings[2, k] = z


@njit(cache=True)
def _inverse(S):
    """Inverse of a small symmetric positive definite matrix S (m, m); 3x3 in closed form on
    the equilibrated matrix D^-1 S D^-1 (D = sqrt(diag S): the encoders' and the gauges'
    variances differ by 10^6), LAPACK's otherwise (np.linalg.inv; NaN for a non-finite S)."""
    if S.shape[0] == 3 and S[0, 0] > 0.0 and S[1, 1] > 0.0 and S[2, 2] > 0.0:
        a, e, i = S[0, 0], S[1, 1], S[2, 2]
        da, de, di = 1.0 / math.sqrt(a), 1.0 / math.sqrt(e), 1.0 / math.sqrt(i)
        b, c, f = S[0, 1] * da * de, S[0, 2] * da * di, S[1, 2] * de * di     # unit diagonal
        A, B, C = 1.0 - f * f, c * f - b, b * f - c
        det = A + b * B + c * C
        if det > 1e-12:
            E, F, G = 1.0 - c * c, b * c - f, 1.0 - b * b     # (the cofactors of e, f and i)
            w0, w1, w2 = da / det, de / det, di / det
            out = np.empty((3, 3))
            out[0, 0], out[0, 1], out[0, 2] = A * w0 * da, B * w0 * de, C * w0 * di
            out[1, 0], out[1, 1], out[1, 2] = B * w1 * da, E * w1 * de, F * w1 * di
            out[2, 0], out[2, 1], out[2, 2] = C * w2 * da, F * w2 * de, G * w2 * di
            return out
    if not np.all(np.isfinite(S)):
        return np.full(S.shape, np.nan)
    return np.linalg.inv(S)


@njit(f'float64({_VEC}, {_MAT}, {_IDX}, int64, {_MAT}, {_MAT}, {_MAT}, {_IDX}, {_MAT}, {_MAT}, '
      f'float64, {_VEC}, {_MAT})', cache=True)
def _correct(x, P, index, sleds, R, L, rows, gauges, encoders, readings, r_gauge, x_new, P_new):
    """The Kalman update of the prior x, P to x_new, P_new with the accepted readings; returns
    its NIS (dimensionless), the gauges' residual included.

    The measurements (``_UpdateStructure``): the sleds index[:sleds] as the encoders read them
    (``encoders`` (2, 2) of ``_innovations``: row 0 their innovations, m), and when L (n_e,
    G_acc) has rows the elastic coordinates as the accepted gauges' least-squares combination
    z_e = L z of their tared readings z (``readings`` (3, G_used) row 2 at ``gauges`` (G_acc,));
    R (m, m) their covariance. The residual z - rows z_e (rows (G_acc, n_e)), which no
    elastic state explains, adds its square sum / r_gauge to the NIS. The gain is
    K = P H^T S^-1 with S = H P H^T + R, H selecting ``index``; the new covariance
    P - K H P, symmetrized (round-off must not build up an asymmetric part).
    """
    n, m, n_e = x.size, index.size, L.shape[0]
    nu = np.empty(m)
    for i in range(sleds):
        nu[i] = encoders[0, index[i]]
    z_e = np.empty(n_e)
    for i in range(n_e):
        s = 0.0
        for k in range(gauges.size):
            s += L[i, k] * readings[2, gauges[k]]
        z_e[i] = s
        nu[sleds + i] = s - x[2 + i]
    residual = 0.0
    for k in range(gauges.size):
        z = readings[2, gauges[k]]
        for i in range(n_e):
            z -= rows[k, i] * z_e[i]
        residual += z * z
    S = np.empty((m, m))
    for r in range(m):
        for c in range(m):
            S[r, c] = P[index[r], index[c]] + R[r, c]
    S_inv = _inverse(S)
    nis = 0.0
    for r in range(m):
        for c in range(m):
            nis += nu[r] * S_inv[r, c] * nu[c]
    K = np.empty((n, m))                    # P H^T S^-1
    for r in range(n):
        for c in range(m):
            s = 0.0
            for k in range(m):
                s += P[r, index[k]] * S_inv[k, c]
            K[r, c] = s
    for r in range(n):
        s = 0.0
        for k in range(m):
            s += K[r, k] * nu[k]
        x_new[r] = x[r] + s
    for r in range(n):
        for c in range(n):
            s = 0.0
            for k in range(m):
                s += K[r, k] * P[c, index[k]]
            P_new[r, c] = P[r, c] - s
    for r in range(n):
        for c in range(r + 1, n):
            v = 0.5 * (P_new[r, c] + P_new[c, r])
            P_new[r, c] = v
            P_new[c, r] = v
    return nis + residual / r_gauge


@njit(f'boolean({_VEC}, {_MAT})', cache=True)
def _finite(x, P) -> bool:
    """Whether the estimate x and its covariance P are finite (their sums: a blow-up shows in
    either)."""
    return math.isfinite(P.sum()) and math.isfinite(x.sum())
