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

Gauge offsets are removed at start-up while the robot is at rest (a tare, as strain-gauge
amplifiers are zeroed): the first ``tare_samples`` readings are averaged, with the sleds checked
to stay within ``rest_tolerance`` and every gauge to scatter by its white noise alone (the arm
at rest too; else the tare starts again), and the strain of the reduced model's static
deflection there is subtracted (zero in the horizontal plane; the sag under in-plane gravity).
Estimating offsets as states would add four weakly observable states (an offset and the static
deflection look alike) for a constant that a tare measures.

Health: every gauge's normalized innovation is gated (``gate`` standard deviations), an encoder
reading further than ``encoder_gate`` from its prediction and beyond ``gate`` standard deviations
of it is rejected (a jump no sled makes in one period; a statistical gate alone would reject the
best sensor exactly when the model is wrong, e.g. at the friction's breakaway, and a fixed one
alone after a gap between samples, when the prediction has spread); a rejected or non-finite
value is skipped. A gauge is taken out of the filter when it is non-finite or beyond
``fault_gate`` standard deviations (a fault, not the model error that the soft gate skips: near
the base joint the higher modes' strain reaches 13 standard deviations on the eight) for
``fail_samples`` samples in a row, or stuck (bit-identical for ``stuck_samples`` samples, with
noisy sensors).
The normalized innovation squared (NIS) averaged over ``nis_window`` samples and per measurement
is 1 for a consistent filter; above ``nis_limit`` the filter counts as inconsistent. Unhealthy
(latched until ``reset``): non-finite estimate, NIS above the limit, no working encoder for
``fail_samples`` samples, or no working gauge. The controller then stops commanding.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from lambda_dynamics.codegen import KERNEL_OK, loop_solve_error
from lambda_dynamics.linear_analysis import linearize
from lambda_dynamics.model import LambdaModel, LoopClosureError
from lambda_hardware.sensors import SensorLayout, SensorReading

from .estimate import Estimate
from .settings import ObserverSettings

# the longest gap between two sensor samples the filter predicts through (0.5 s at 1 kHz)
MAX_PREDICTION_PERIODS = 500


@dataclass(frozen=True)
class LinearObserver:
    """The observer as a linear system at one pose (``KalmanObserver.linearized``).

    With the prior x_pri (2 n_i,) at a sample and the measurements y = [s1, s2, strain of
    ``gauges``] (2 + G_used,): the estimate x = x_pri + gain (y - output_matrix x_pri), and the
    next prior transition @ x + input_matrix @ u, u (2,) the drives' force over the period (N).
    """

    transition: np.ndarray       # (2 n_i, 2 n_i)
    input_matrix: np.ndarray     # (2 n_i, 2)
    output_matrix: np.ndarray    # (2 + G_used, 2 n_i)
    gain: np.ndarray             # (2 n_i, 2 + G_used)
    covariance: np.ndarray       # (2 n_i, 2 n_i) of the estimate, steady state
    gauges: tuple                # the layout's gauge indices in y[2:]


class KalmanObserver:
    """Extended Kalman filter on the reduced model (see the module docstring).

    reduced: the controllers' model; layout: the robot's sensors; settings: the tuning;
    period: s per step (the control period). The per-period path works on Python floats
    where the arrays are tiny (numpy's per-call cost dominates at this size).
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
        self._gauge_rows = rows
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
        self.gate2 = settings.gate ** 2
        self._fault_gate2 = settings.fault_gate ** 2
        self._fd = [1e-6] * n_i + [1e-4] * n_i            # finite-difference steps
        self._F0 = np.eye(self.n_x)
        self._F0[:n_i, n_i:] += h * np.eye(n_i)
        self._accelerations = reduced.kernels.accelerations
        self._updates = {}
        self.offsets = [0.0] * layout.n_gauges
        self._tared, self._tare, self._tare_start = False, [], None
        self.reset()

    # --- state -----------------------------------------------------------------------------

    def reset(self, sled_position=None, elastic=None) -> None:
        """At rest at ``sled_position`` (default: where the first reading's encoders are) with
        elastic coordinates ``elastic`` (default: the static deflection there, zero without
        in-plane gravity), the initial covariance, health restored (gauges taken out get
        another chance). The tare (offsets) is kept once done: the offsets belong to the
        gauges, not to the run."""
        self._from_first_reading = sled_position is None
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
        self._nis = deque(maxlen=self.settings.nis_window)
        self._nis_sum = [0.0, 0]
        self._last_nis = 0.0
        self._enc_misses = [0, 0]
        self._gauge_misses = [0] * len(self.gauges)
        self._same = [0] * self.layout.n_gauges
        self._last_strain = [math.nan] * self.layout.n_gauges
        self.failed = set()
        self._failed_checked = 0
        self._last_time = None
        self._last_force = (0.0, 0.0)
        self.healthy, self.reason = True, ''

    @property
    def ready(self) -> bool:
        """The tare is done: the gauges (and with them the elastic state) are in the filter."""
        return self._tared

    @property
    def nis_mean(self) -> float:
        """Windowed normalized innovation squared per measurement (1: consistent)."""
        return self._nis_sum[0] / self._nis_sum[1] if self._nis_sum[1] else 0.0

    # --- one period --------------------------------------------------------------------------

    def step(self, reading: SensorReading, force=None) -> Estimate:
        """Predict from the previous sample to ``reading`` with ``force`` (2,) N held (default:
        the reading's drive_force, the force the drives applied) and update with ``reading``."""
        strain, enc = reading.strain, reading.sled_position
        force = reading.drive_force if force is None else force
        if len(strain) != self.layout.n_gauges or len(enc) != 2:
            self._fail(f'sensor reading of the wrong size ({len(enc)} encoders, {len(strain)} '
                       f'gauges; expected 2 and {self.layout.n_gauges})')
        if not self.healthy:
            return self._estimate(reading.time, 0, 0)
        strain = strain.tolist() if isinstance(strain, np.ndarray) else [float(v) for v in strain]
        enc = enc.tolist() if isinstance(enc, np.ndarray) else [float(v) for v in enc]
        if self._from_first_reading and all(math.isfinite(v) for v in enc):
            try:
                self._beta = tuple(float(b) for b in self.model.branch_angles(enc))
                self.x = np.concatenate([enc, self.x[2:]])
                self._from_first_reading = False
            except LoopClosureError:
                pass                            # no pose the robot can be in: wait for one
        if not self._tared:
            self._collect_tare(enc, strain)
        self._check_stuck(strain)
        u = (float(force[0]), float(force[1]))
        if not (math.isfinite(u[0]) and math.isfinite(u[1])):
            u = self._last_force            # a drive without a valid report: the last one
        self._last_force = u
        periods = 1
        if self._last_time is not None:
            periods = round((reading.time - self._last_time) / self.h)
            if not 0 <= periods <= MAX_PREDICTION_PERIODS:
                self._fail(f'sensor samples {reading.time - self._last_time:.3g} s apart: '
                           'the estimate is lost')
                return self._estimate(reading.time, 0, 0)
        self._last_time = reading.time
        for _ in range(periods):
            self._predict(u)
        used = rejected = 0
        if self.healthy:
            used, rejected = self._update(enc, strain)
        if not (math.isfinite(float(self.P.sum())) and math.isfinite(float(self.x.sum()))):
            self._fail('the estimate is not finite (filter diverged)')
        return self._estimate(reading.time, used, rejected)

    def _predict(self, u) -> None:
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
            self._fail(f'model evaluation failed: {error}')
            return
        if status != KERNEL_OK:
            error = loop_solve_error(status, float(x_now[0]), float(x_now[1]), b1, b2)
            self._fail(f'model evaluation failed: {error}')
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

    def _update(self, enc, strain) -> tuple[int, int]:
        n_i, P, gate2 = self.n_i, self.P, self.gate2
        x = self.x.tolist()
        block = P[:n_i, :n_i].tolist()
        rejected = 0
        enc_ok, nu = [], []
        for k in (0, 1):
            v = enc[k] - x[k]
            ok = math.isfinite(v)
            # a glitch is a jump beyond both the limit and what the prediction allows (after a
            # gap between samples its covariance has grown)
            if ok and abs(v) > self.settings.encoder_gate and \
                    v * v > gate2 * (block[k][k] + self.r_encoder):
                ok = False
                rejected += 1
            enc_ok.append(ok)
            self._enc_misses[k] = 0 if ok else self._enc_misses[k] + 1
            if ok:
                nu.append(v)
        if max(self._enc_misses) >= self.settings.fail_samples:
            self._fail(f'no valid encoder reading for {self.settings.fail_samples} samples')
            return 0, rejected
        g_ok, z = [], []
        if self._tared:
            e = x[2:n_i]
            n_e = n_i - 2
            for k, g in enumerate(self.gauges):
                c = self._rows[k]
                zk = strain[g] - self.offsets[g]
                v = zk
                for ci, ei in zip(c, e):
                    v -= ci * ei
                ok = g not in self.failed and math.isfinite(v)
                faulty = not ok
                if ok:
                    var = self.r_gauge
                    for a in range(n_e):
                        row = block[2 + a]
                        for b in range(n_e):
                            var += c[a] * row[2 + b] * c[b]
                    if v * v > gate2 * var:
                        ok = False
                        rejected += 1
                        faulty = v * v > self._fault_gate2 * var
                g_ok.append(ok)
                if ok:
                    z.append(zk)
                if not faulty:
                    self._gauge_misses[k] = 0
                elif g not in self.failed:
                    self._gauge_misses[k] += 1
                    if self._gauge_misses[k] >= self.settings.fail_samples:
                        self.failed.add(g)
        if len(self.failed) != self._failed_checked:
            self._check_observable()
            if not self.healthy:
                return 0, rejected
        update = self._update_for(tuple(enc_ok), tuple(g_ok))
        if update.index is None:
            return 0, rejected
        residual = 0.0
        if update.L is not None:
            z_e = []
            for row, xe in zip(update.L, x[2:n_i]):
                ze = 0.0
                for lk, zk in zip(row, z):
                    ze += lk * zk
                z_e.append(ze)
                nu.append(ze - xe)
            for zk, c in zip(z, update.rows):
                for ci, ze in zip(c, z_e):
                    zk -= ci * ze
                residual += zk * zk
        idx = update.index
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
        self._record_nis(nis + residual / self.r_gauge, update.measurements)
        return update.measurements, rejected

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
        if _determines(C):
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

    # --- health -----------------------------------------------------------------------------

    def _check_observable(self) -> None:
        """After a gauge was taken out: the working gauges must still determine the elastic
        coordinates."""
        self._failed_checked = len(self.failed)
        working = np.array([g not in self.failed for g in self.gauges], dtype=bool)
        if not _determines(self.C[working]):
            self._fail(f'too few working strain gauges (failed: '
                       f'{", ".join(map(str, sorted(self.failed)))}): the elastic state is not '
                       'observable')

    def _collect_tare(self, enc, strain) -> None:
        st = self.settings
        if self._tare_start is None or max(abs(a - b) for a, b in zip(enc, self._tare_start)) \
                > st.rest_tolerance:
            self._tare_start = list(enc)        # (re)start: the robot must be at rest
            self._tare = []
        self._tare.append(strain)
        if len(self._tare) >= st.tare_samples:
            samples = np.array(self._tare)
            finite = np.isfinite(samples)
            if not self._arm_at_rest(samples[:, finite.all(axis=0)]):
                self._tare = []                 # the arm still vibrates: start again
                return
            for g in np.flatnonzero(finite.mean(axis=0) < 0.5):
                self.failed.add(int(g))         # mostly invalid during the tare
            sums = np.where(finite, samples, 0.0).sum(axis=0)
            counts = np.maximum(finite.sum(axis=0), 1)
            rest = self.rest_deflection(enc)
            self.offsets = (sums / counts - self._gauge_rows @ rest).tolist()
            self.x = np.concatenate([self.x[:2], rest, self.x[self.n_i:]])
            self._tared = True
            self._tare = []

    @staticmethod
    def _arm_at_rest(samples: np.ndarray) -> bool:
        """Whether gauge readings (N, G) over the tare window scatter by their white noise
        alone. The noise is measured from the readings themselves (differences of consecutive
        samples: a vibration of the arm, at 2 Hz, hardly changes from one millisecond to the
        next), so the check holds for any noise level; a vibration adds A^2/2 to the variance
        and shows once its amplitude exceeds about 1.4 noise standard deviations."""
        if samples.size == 0:
            return True
        total = samples.var(axis=0)
        white = np.diff(samples, axis=0).var(axis=0) / 2.0
        return bool(np.all(total <= 2.0 * white + (0.5e-6) ** 2))

    def linearized(self, q_i) -> LinearObserver:
        """The filter in steady state, linearized at rest at the reduced pose q_i (n_i,), for
        the linear analysis of the loop (gain_design.sampled_closed_loop).

        The mean's step (acceleration held over the period) and the covariance's transition
        use the reduced model's Jacobian there; the gain is the steady-state Kalman gain of
        that transition with this filter's Q and R (discrete Riccati equation), for the
        encoders and the gauges the model uses, all accepted (no gating). The update with the
        gauges' least-squares combination (``_update``) is a sufficient statistic of the
        gauges: the same gain.
        """
        n_i, h = self.n_i, self.h
        lin = linearize(self.model, np.asarray(q_i, dtype=float)[:n_i])
        Minv = np.linalg.inv(lin.mass)
        A21, A22, B2 = -Minv @ lin.stiffness, -Minv @ lin.damping, Minv @ lin.input_matrix
        eye = np.eye(n_i)
        # qd+ = qd + h (A21 q + A22 qd + B2 u); q+ = q + h (qd + qd+) / 2
        g = 0.5 * h * h
        mean = np.block([[eye + g * A21, h * eye + g * A22], [h * A21, eye + h * A22]])
        mean_input = np.vstack([g * B2, h * B2])
        covariance = np.block([[eye, h * eye], [h * A21, eye + h * A22]])
        H = np.zeros((2 + len(self.gauges), self.n_x))
        H[:2, :2] = np.eye(2)
        H[2:, 2:n_i] = self.C
        R = np.diag([self.r_encoder] * 2 + [self.r_gauge] * len(self.gauges))
        prior = scipy.linalg.solve_discrete_are(covariance.T, H.T, self.Q, R)
        gain = prior @ H.T @ np.linalg.inv(H @ prior @ H.T + R)
        return LinearObserver(transition=mean, input_matrix=mean_input, output_matrix=H,
                              gain=gain, covariance=(np.eye(self.n_x) - gain @ H) @ prior,
                              gauges=self.gauges)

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

    def _check_stuck(self, strain) -> None:
        if self.layout.ideal or self.layout.gauge_noise == 0.0:
            return                          # exact readings at rest repeat legitimately
        limit = self.settings.stuck_samples
        for g, (v, last) in enumerate(zip(strain, self._last_strain)):
            self._same[g] = self._same[g] + 1 if v == last else 0
            if self._same[g] >= limit:
                self.failed.add(g)
        self._last_strain = strain

    def _record_nis(self, nis: float, m: int) -> None:
        if len(self._nis) == self._nis.maxlen:
            old_nis, old_m = self._nis[0]
            self._nis_sum[0] -= old_nis
            self._nis_sum[1] -= old_m
        self._nis.append((nis, m))
        self._nis_sum[0] += nis
        self._nis_sum[1] += m
        self._last_nis = nis
        if self._tared and len(self._nis) == self._nis.maxlen and self.nis_mean > \
                self.settings.nis_limit:
            self._fail(f'inconsistent filter: mean normalized innovation squared '
                       f'{self.nis_mean:.3g} per measurement over {len(self._nis)} samples '
                       f'(limit {self.settings.nis_limit})')

    def _fail(self, reason: str) -> None:
        if self.healthy:
            self.healthy, self.reason = False, reason

    def _estimate(self, time: float, used: int, rejected: int) -> Estimate:
        n_i, x = self.n_i, self.x
        # views: x and P are replaced, never changed in place, so these stay what they were
        return Estimate(time=float(time), q=x[:n_i], qd=x[n_i:],
                        variance=self.P.diagonal(), nis=self._last_nis if used else 0.0,
                        nis_mean=self.nis_mean, measurements=used, rejected=rejected,
                        failed_gauges=tuple(sorted(self.failed)), ready=self._tared,
                        healthy=self.healthy, reason=self.reason)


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


def _determines(C: np.ndarray) -> bool:
    """Whether gauge rows C (G, n_e) determine the elastic coordinates (full column rank)."""
    return C.shape[0] >= C.shape[1] > 0 and np.linalg.matrix_rank(C) == C.shape[1]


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
