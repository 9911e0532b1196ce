"""The extended Kalman filter of the estimator ``ekf`` (ROS-free).

``KalmanObserver`` (estimator ``ekf``, the default): an extended Kalman filter on the reduced
model Mbar q_i'' = fbar + Bbar u (lambda_dynamics.model) with the state x = [q_i, q_i'] =
[s1, s2, e1, s1', s2', e1'] (m, m/s), run once per sensor sample with the drives' force of the
last period (the sample's ``drive_force``) as input, predicting over the time since the previous
sample (several periods when samples were skipped), and the robot's sensors
(lambda_hardware.sensors) as measurements:

- encoders: z = s_k (quantization as noise, resolution^2 / 12);
- strain gauges: z = (h/2) phi''(x_g) e (+ offset), the reduced model's shape-function curvature
  at the gauge. A gauge on an arm without elastic coordinates in the reduced model (arm 2 with
  the default model) has a zero row: it is not used (``unused_gauges``).

Why an EKF and not a UKF: the measurement model is linear, and over one 1 ms period the
dynamics are close to linear, so the EKF's first-order covariance propagation loses nothing a
UKF would keep, at a fraction of the cost (a UKF needs 2n + 1 = 13 model evaluations per period,
the EKF 2). The mean is propagated with the full nonlinear model, the acceleration held over the
period (exact for a held force; a semi-implicit Euler step would bias the velocity estimate by
half a period's acceleration against the encoders); the Jacobian of the accelerations is
refreshed by finite differences one column per period (all six every six periods: the pose
moves by millimetres in that time, the Jacobian by a fraction of a percent), which keeps the
cost per period constant.

The filter owns its parts, one module each: the gauge tare at rest (``tare``: the offsets),
the health bookkeeping (``health``: gates, gauges taken out, NIS, the unhealthy latch) and its
steady-state linearization for the loop analysis (``linear``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from operator import attrgetter

import numpy as np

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


class KalmanObserver:
    """Extended Kalman filter on the reduced model (see the module docstring).

    reduced: the controllers' model; layout: the robot's sensors; settings: the tuning;
    period: s per step (the control period). The per-period path works on Python floats
    where the arrays are tiny (numpy's per-call cost dominates at this size). ``tare`` (the
    gauge offsets) and ``health`` (gates, gauges taken out, NIS, the latch) are its parts.
    """

    name = 'ekf'

    def __init__(self, reduced: LambdaModel, layout: SensorLayout, settings: ObserverSettings,
                 period: float):
        self.model = reduced
        self.layout = layout
        self.settings = settings
        self.h = h = float(period)
        n_i = reduced.n_independent
        self.n_i, self.n_x = n_i, 2 * n_i
        n_e = n_i - 2
        rows = layout.strain_matrix(reduced)           # strain per elastic coordinate
        nonzero = np.any(rows != 0.0, axis=1)
        #: indices of the gauges the model can use, and of those it cannot (zero rows)
        self.gauges = tuple(int(g) for g in np.flatnonzero(nonzero))
        self.unused_gauges = tuple(int(g) for g in np.flatnonzero(~nonzero))
        self.C = rows[list(self.gauges)]
        self._rows = [tuple(float(v) for v in r) for r in self.C]
        self.r_encoder = max(layout.encoder_resolution ** 2 / 12.0, 1e-18)
        self.r_gauge = layout.gauge_noise ** 2 + settings.gauge_model_noise ** 2
        sig = np.array([settings.sled_acceleration_noise] * 2
                       + [settings.elastic_acceleration_noise] * n_e)
        # an unmodelled acceleration of standard deviation sigma, constant over each period
        # (piecewise-constant white noise): G G^T sigma^2 with G = [h^2/2, h]
        self.Q = np.block([[np.diag(sig ** 2 * h ** 4 / 4), np.diag(sig ** 2 * h ** 3 / 2)],
                           [np.diag(sig ** 2 * h ** 3 / 2), np.diag(sig ** 2 * h ** 2)]])
        s0 = settings.initial_sigma
        self.P0 = np.diag(np.array([s0[0]] * 2 + [s0[1]] * n_e + [s0[2]] * 2 + [s0[3]] * n_e)
                          ** 2)
        self._fd = [1e-6] * n_i + [1e-4] * n_i            # finite-difference steps
        self._F0 = np.eye(self.n_x)
        self._F0[:n_i, n_i:] += h * np.eye(n_i)
        self._accelerations = reduced.kernels.accelerations
        self._updates = {}
        self.tare = GaugeTare(rows, self.rest_deflection, settings.tare_samples,
                              settings.rest_tolerance)
        # exact readings at rest repeat legitimately: no stuck gauges without noise
        self.health = FilterHealth(settings, self.C, self.gauges, layout.n_gauges,
                                   detect_stuck=not (layout.ideal or layout.gauge_noise == 0.0))
        self.reset()

    # --- state -----------------------------------------------------------------------------

    def reset(self, sled_position=None, elastic=None) -> None:
        """At rest at ``sled_position`` (default: where the first reading's encoders are) with
        elastic coordinates ``elastic`` (default: the static deflection there, zero without
        in-plane gravity), the initial covariance, health restored (gauges taken out get
        another chance). The tare (offsets) is kept once done: the offsets belong to the
        gauges, not to the run."""
        self._from_first_reading = sled_position is None
        self._encoders = ()
        n_i = self.n_i
        q = self.model.home()[0][self.model.independent].copy()
        if sled_position is not None:
            q[:2] = sled_position
        q[2:] = self.rest_deflection(q[:2]) if elastic is None else elastic
        self.x = np.concatenate([q, np.zeros(n_i)])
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
        if not (math.isfinite(float(self.P.sum())) and math.isfinite(float(self.x.sum()))):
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
        """One period's prediction of x and P with the force u (2,) N held over it."""
        n_i, h, fd = self.n_i, self.h, self._fd
        j = self._A_col
        acc = self._accelerations
        x_now = self.x
        # one column of the acceleration Jacobian per period (see the module docstring)
        x_j = x_now.copy()
        x_j[j] += fd[j]
        try:
            status, a, b1, b2 = acc(x_now[:n_i], x_now[n_i:], u[0], u[1], *self._beta)
            if status == KERNEL_OK:
                status, a_j, b1_j, b2_j = acc(x_j[:n_i], x_j[n_i:], u[0], u[1], b1, b2)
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
        x, a, a_j = x_now.tolist(), a.tolist(), a_j.tolist()
        # F = I + h [[0, I], [da/dq, da/dq']]: column j of its lower half
        column = [h * (p - q) / fd[j] for p, q in zip(a_j, a)]
        if j >= n_i:
            column[j - n_i] += 1.0
        self._F[n_i:, j] = column
        self._A_col = (j + 1) % self.n_x
        # the acceleration held over the period, as the drives hold the force: exact for it
        qd = [v + h * ai for v, ai in zip(x[n_i:], a)]
        self.x = np.array([p + 0.5 * h * (v + w) for p, v, w in zip(x[:n_i], x[n_i:], qd)] + qd)
        F = self._F
        self.P = F @ self.P @ F.T + self.Q

    # --- the update, in its parts -------------------------------------------------------------

    def _update(self, enc, strain) -> tuple[int, int]:
        """The update with the readings (encoders (2,) m, gauges (G,) strain) that pass the
        gates; (scalar measurements used, readings rejected)."""
        x = self.x.tolist()
        block = self.P[:self.n_i, :self.n_i].tolist()      # the prior covariance of q_i
        enc_ok, nu, rejected = self._gate_encoders(enc, x, block)
        if not self.health.healthy:
            return 0, rejected
        g_ok, z = (), []
        if self.tare.done:
            g_ok, z, gauges_rejected = self._gate_gauges(strain, x, block)
            rejected += gauges_rejected
        self.health.check_observable()
        if not self.health.healthy:
            return 0, rejected
        update = self._update_for(tuple(enc_ok), tuple(g_ok))
        if update.index is None:
            return 0, rejected
        residual = self._combine_gauges(update, z, x, nu)
        nis = self._apply_update(update, nu, block)
        self.health.record_nis(nis + residual / self.r_gauge, update.measurements,
                               self.tare.done)
        return update.measurements, rejected

    def _gate_encoders(self, enc, x, block) -> tuple[list, list, int]:
        """The encoders' innovations (m) against the prior x (2 n_i,) with its covariance
        block (n_i, n_i), through the health's gate; (accepted (2,), innovations of the
        accepted, rejected)."""
        r = self.r_encoder
        innovations = [enc[0] - x[0], enc[1] - x[1]]
        accepted, rejected = self.health.gate_encoders(
            innovations, [block[0][0] + r, block[1][1] + r])
        return accepted, [v for v, ok in zip(innovations, accepted) if ok], rejected

    def _gate_gauges(self, strain, x, block) -> tuple[list, list, int]:
        """The used gauges' tared readings and innovations (strain) against the prior's
        elastic coordinates, through the health's gate; (accepted (G_used,), the accepted
        tared readings, rejected)."""
        n_i = self.n_i
        e, n_e, offsets, r = x[2:n_i], n_i - 2, self.tare.offsets, self.r_gauge
        readings, innovations, variances = [], [], []
        for c, g in zip(self._rows, self.gauges):
            zk = strain[g] - offsets[g]
            v = zk
            for ci, ei in zip(c, e):
                v -= ci * ei
            var = r                         # c^T P_ee c + R of the scalar reading
            for a in range(n_e):
                row = block[2 + a]
                for b in range(n_e):
                    var += c[a] * row[2 + b] * c[b]
            readings.append(zk)
            innovations.append(v)
            variances.append(var)
        accepted, rejected = self.health.gate_gauges(innovations, variances)
        return accepted, [zk for zk, ok in zip(readings, accepted) if ok], rejected

    def _update_for(self, enc_ok: tuple, g_ok: tuple) -> _UpdateStructure:
        """The update's structure for this combination of usable measurements (cached)."""
        key = (enc_ok, g_ok)
        found = self._updates.get(key)
        if found is not None:
            return found
        n_i = self.n_i
        sleds = [k for k in (0, 1) if enc_ok[k]]
        r = [self.r_encoder] * len(sleds)
        working = np.array(g_ok, dtype=bool) if g_ok else np.zeros(len(self.gauges), bool)
        C = self.C[working]
        L = rows = None
        R_e = np.zeros((0, 0))
        if determines(C):
            G_inv = np.linalg.inv(C.T @ C)
            L = (G_inv @ C.T).tolist()
            rows = [tuple(v) for v in C.tolist()]
            R_e = self.r_gauge * G_inv
        index = sleds + (list(range(2, n_i)) if L is not None else [])
        m = len(index)
        R = np.zeros((m, m))
        R[:len(sleds), :len(sleds)] = np.diag(r)
        if L is not None:
            R[len(sleds):, len(sleds):] = R_e
        full = index == list(range(n_i))
        found = _UpdateStructure(
            index=(slice(0, n_i) if full else index) if index else None, R=R.tolist(), L=L,
            rows=rows,
            measurements=len(sleds) + (int(working.sum()) if L is not None else 0))
        self._updates[key] = found
        return found

    def _combine_gauges(self, update: _UpdateStructure, z: list, x: list, nu: list) -> float:
        """The accepted gauges' tared readings z as one least-squares measurement of the
        elastic coordinates, L z: its innovations against the prior x appended to ``nu``;
        returns the square sum (strain^2) of the residual no elastic state explains (0 without
        enough gauges)."""
        residual = 0.0
        if update.L is None:
            return residual
        z_e = []
        for row, xe in zip(update.L, x[2:self.n_i]):
            ze = 0.0
            for lk, zk in zip(row, z):
                ze += lk * zk
            z_e.append(ze)
            nu.append(ze - xe)
        for zk, c in zip(z, update.rows):
            for ci, ze in zip(c, z_e):
                zk -= ci * ze
            residual += zk * zk
        return residual

    def _apply_update(self, update: _UpdateStructure, nu: list, block: list) -> float:
        """The Kalman update of x and P with the innovations nu of ``update``'s measurements
        (block: the prior covariance of q_i as lists); returns their NIS."""
        n_i, P, idx = self.n_i, self.P, update.index
        if isinstance(idx, slice):
            S = [[v + r for v, r in zip(row, r_row)] for row, r_row in zip(block, update.R)]
            M = P[:, :n_i]
        else:
            S = (P[np.ix_(idx, idx)] + np.array(update.R)).tolist()
            M = P[:, idx]
        S_inv = _inverse(S)
        nis = 0.0
        for na, row in zip(nu, S_inv):
            for nb, sab in zip(nu, row):
                nis += na * sab * nb
        K = M @ np.array(S_inv)
        self.x = self.x + K @ np.array(nu)
        P = P - K @ M.T
        self.P = 0.5 * (P + P.T)           # round-off must not build up an asymmetric part
        return nis

    def _estimate(self, time: float, used: int, rejected: int) -> Estimate:
        n_i, x, health = self.n_i, self.x, self.health
        # views: x and P are replaced, never changed in place, so these stay what they were
        return Estimate(time=float(time), q=x[:n_i], qd=x[n_i:],
                        variance=self.P.diagonal(), nis=health.last_nis if used else 0.0,
                        nis_mean=health.nis_mean, measurements=used, rejected=rejected,
                        failed_gauges=tuple(sorted(health.failed)), ready=self.tare.done,
                        healthy=health.healthy, reason=health.reason, encoders=self._encoders)


@dataclass(frozen=True)
class _UpdateStructure:
    """For one set of usable measurements: the observed state indices (a slice when all
    n_i are), their measurement covariance R, the gauges' least-squares map L (None without
    enough gauges) and rows, the number of scalar measurements."""

    index: object
    R: list
    L: list | None
    rows: list | None
    measurements: int


def _inverse(S: list) -> list:
    """Inverse (nested lists) of a small symmetric positive definite matrix (nested lists);
    3x3 in closed form on the equilibrated matrix D^-1 S D^-1 (D = sqrt(diag S): the encoders'
    and the gauges' variances differ by 10^6), since numpy's inv costs ~10 us of call overhead
    at this size."""
    if len(S) != 3:
        return np.linalg.inv(np.array(S)).tolist()
    (a, b, c), (_, e, f), (_, _, i) = S
    if not (a > 0.0 and e > 0.0 and i > 0.0):
        return np.linalg.inv(np.array(S)).tolist()
    da, de, di = 1.0 / math.sqrt(a), 1.0 / math.sqrt(e), 1.0 / math.sqrt(i)
    b, c, f = b * da * de, c * da * di, f * de * di          # unit diagonal
    A, B, C = 1.0 - f * f, c * f - b, b * f - c
    det = A + b * B + c * C
    if not det > 1e-12:
        return np.linalg.inv(np.array(S)).tolist()
    E, F, G = 1.0 - c * c, b * c - f, 1.0 - b * b     # (the cofactors of e, f and i)
    w = (da / det, de / det, di / det)
    return [[A * w[0] * da, B * w[0] * de, C * w[0] * di],
            [B * w[1] * da, E * w[1] * de, F * w[1] * di],
            [C * w[2] * da, F * w[2] * de, G * w[2] * di]]
