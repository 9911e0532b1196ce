"""The observer's compiled per-period path (``estimation.ekf``: ``_propagate``, ``_innovations``,
``_correct``) against the formulation it replaced, kept here as the reference: the same filter
(the sleds' disturbance forces in its state) on Python floats and numpy calls. Both run on one
replay of the eight with the events that take the filter off its usual path (a gauge gated, a
gauge taken out, an encoder glitch, gaps of several periods, a repeated sample, a drive without
a valid force report); every estimate must agree to rounding."""
import dataclasses
import math

import numpy as np
import pytest

from lambda_control.estimation import ObserverSettings, make_observer
from lambda_control.estimation.ekf import KERNEL_OK, KalmanObserver, loop_solve_error
from lambda_control.estimation.health import determines
from lambda_control.settings import load_controller_config
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import simulated_robot

PARAMS = default_parameters()
SETTINGS = ObserverSettings.from_config(load_controller_config())


class ReferenceObserver(KalmanObserver):
    """The filter's per-period path as it was before it was compiled (predict, gates' inputs,
    update structure, gauges' combination, update), everything else the filter's own."""

    def step(self, reading, force=None):
        health = self.health
        strain, enc = reading.strain, reading.sled_position
        self._encoders = enc
        force = reading.drive_force if force is None else force
        if len(strain) != self.layout.n_gauges or len(enc) != 2:
            health.fail('sensor reading of the wrong size')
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
            u = self._last_force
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

    def _predict(self, u):
        n_i, h, fd = self.n_i, self.h, self._fd
        j = self._A_col
        acc = self._accelerations
        x_now = self.x
        x_j = x_now.copy()
        x_j[j] += fd[j]
        r, d = n_i, 2 * n_i               # the rates, the disturbances d: force u + d on the sleds
        status, a, b1, b2 = acc(x_now[:r], x_now[r:d], u[0] + x_now[d], u[1] + x_now[d + 1],
                                *self._beta)
        if status == KERNEL_OK:
            status, a_j, b1_j, b2_j = acc(x_j[:r], x_j[r:d], u[0] + x_j[d], u[1] + x_j[d + 1],
                                          b1, b2)
            if status != KERNEL_OK:
                x_now, b1, b2 = x_j, b1_j, b2_j
        if status != KERNEL_OK:
            error = loop_solve_error(status, float(x_now[0]), float(x_now[1]), b1, b2)
            self.health.fail(f'model evaluation failed: {error}')
            return
        self._beta = (b1, b2)
        x, a, a_j = x_now.tolist(), a.tolist(), a_j.tolist()
        column = [h * (p - q) / fd[j] for p, q in zip(a_j, a)]
        if r <= j < d:
            column[j - n_i] += 1.0
        self._F[r:d, j] = column
        self._A_col = (j + 1) % self.n_x
        qd = [v + h * ai for v, ai in zip(x[r:d], a)]
        self.x = np.array([p + 0.5 * h * (v + w) for p, v, w in zip(x[:r], x[r:d], qd)] + qd
                          + x[d:])                                # d: a random walk
        F = self._F
        self.P = F @ self.P @ F.T + self.Q

    def _update(self, enc, strain):
        x = self.x.tolist()
        block = self.P[:self.n_i, :self.n_i].tolist()
        r = self.r_encoder
        innovations = [enc[0] - x[0], enc[1] - x[1]]
        enc_ok, rejected = self.health.gate_encoders(
            innovations, [block[0][0] + r, block[1][1] + r])
        nu = [v for v, ok in zip(innovations, enc_ok) if ok]
        if not self.health.healthy:
            return 0, rejected
        g_ok, z = (), []
        if self.tare.done:
            g_ok, z, gauges_rejected = self._gate_gauges(strain, x, block)
            rejected += gauges_rejected
        self.health.check_observable()
        if not self.health.healthy:
            return 0, rejected
        index, R, L, rows, measurements = self._structure(tuple(enc_ok), tuple(g_ok))
        if index is None:
            return 0, rejected
        residual = 0.0
        if L is not None:
            z_e = []
            for row, xe in zip(L, x[2:self.n_i]):
                ze = 0.0
                for lk, zk in zip(row, z):
                    ze += lk * zk
                z_e.append(ze)
                nu.append(ze - xe)
            for zk, c in zip(z, rows):
                for ci, ze in zip(c, z_e):
                    zk -= ci * ze
                residual += zk * zk
        P = self.P
        S = (P[np.ix_(index, index)] + np.array(R)).tolist()
        S_inv = _inverse(S)
        nis = 0.0
        for na, row in zip(nu, S_inv):
            for nb, sab in zip(nu, row):
                nis += na * sab * nb
        M = P[:, index]
        K = M @ np.array(S_inv)
        self.x = self.x + K @ np.array(nu)
        P = P - K @ M.T
        self.P = 0.5 * (P + P.T)
        self.health.record_nis(nis + residual / self.r_gauge, measurements, self.tare.done)
        return measurements, rejected

    def _gate_gauges(self, strain, x, block):
        n_i = self.n_i
        e, n_e, offsets, r = x[2:n_i], n_i - 2, self.tare.offsets, self.r_gauge
        readings, innovations, variances = [], [], []
        for c, g in zip(self.C.tolist(), self.gauges):
            zk = strain[g] - offsets[g]
            v = zk
            for ci, ei in zip(c, e):
                v -= ci * ei
            var = r
            for a in range(n_e):
                row = block[2 + a]
                for b in range(n_e):
                    var += c[a] * row[2 + b] * c[b]
            readings.append(zk)
            innovations.append(v)
            variances.append(var)
        accepted, rejected = self.health.gate_gauges(innovations, variances)
        return accepted, [zk for zk, ok in zip(readings, accepted) if ok], rejected

    def _structure(self, enc_ok, g_ok):
        n_i = self.n_i
        sleds = [k for k in (0, 1) if enc_ok[k]]
        working = np.array(g_ok, dtype=bool) if g_ok else np.zeros(len(self.gauges), bool)
        C = self.C[working]
        L = rows = None
        R_e = np.zeros((0, 0))
        if determines(C):
            G_inv = np.linalg.inv(C.T @ C)
            L = (G_inv @ C.T).tolist()
            rows = C.tolist()
            R_e = self.r_gauge * G_inv
        index = sleds + (list(range(2, n_i)) if L is not None else [])
        m = len(index)
        R = np.zeros((m, m))
        R[:len(sleds), :len(sleds)] = np.diag([self.r_encoder] * len(sleds))
        if L is not None:
            R[len(sleds):, len(sleds):] = R_e
        measurements = len(sleds) + (int(working.sum()) if L is not None else 0)
        return (index or None), R.tolist(), L, rows, measurements


def _inverse(S):
    if len(S) != 3:
        return np.linalg.inv(np.array(S)).tolist()
    (a, b, c), (_, e, f), (_, _, i) = S
    if not (a > 0.0 and e > 0.0 and i > 0.0):
        return np.linalg.inv(np.array(S)).tolist()
    da, de, di = 1.0 / math.sqrt(a), 1.0 / math.sqrt(e), 1.0 / math.sqrt(i)
    b, c, f = b * da * de, c * da * di, f * de * di
    A, B, C = 1.0 - f * f, c * f - b, b * f - c
    det = A + b * B + c * C
    if not det > 1e-12:
        return np.linalg.inv(np.array(S)).tolist()
    E, F, G = 1.0 - c * c, b * c - f, 1.0 - b * b
    w = (da / det, de / det, di / det)
    return [[A * w[0] * da, B * w[0] * de, C * w[0] * di],
            [B * w[1] * da, E * w[1] * de, F * w[1] * di],
            [C * w[2] * da, F * w[2] * de, G * w[2] * di]]


GATED, TAKEN_OUT = 1, 0             # the gauge jumping for a few samples, the one going NaN
GLITCH = 1000                       # the sample of the encoder glitch


def eight_replay(trajectory):
    """The readings of the tare at rest, and (reading, force) along the eight after it (ffrf
    plant, default sensors) with the events of the module docstring."""
    robot = simulated_robot(PARAMS, 'ffrf')
    robot.reset(trajectory.q_i[0, :2])
    tare = []
    for _ in range(SETTINGS.tare_samples + 5):
        tare.append(robot.measure())
        robot.step((0.0, 0.0), PARAMS.control_period)
    replay = []
    for k, force in enumerate(trajectory.force[:2500]):
        robot.step(force, PARAMS.control_period)
        reading, force = robot.measure(), tuple(force)
        strain = reading.strain.copy()
        if 300 <= k < 306:
            strain[GATED] += 4e-5                   # about 11 sigma: beyond the gate
        if 400 <= k < 406:
            strain[GATED] += 2e-4                   # a fault, for fewer than fail_samples
        if 700 <= k < 730:
            strain[TAKEN_OUT] = np.nan              # 30 samples: taken out after 20
        if k == GLITCH:
            reading = dataclasses.replace(reading, sled_position=reading.sled_position
                                          + [5e-3, 0.0])          # a glitch: rejected
        if k == 1300:
            force = (float('nan'), 0.0)             # the last valid force instead
        reading = dataclasses.replace(reading, strain=strain)
        if k in (900, 901, 902, 1600, 1601):        # samples lost: gaps of 4 and 3 periods
            continue
        replay.append((reading, force))
        if k == 1100:
            replay.append((reading, force))         # the same sample again: no prediction
    return tare, replay


@pytest.fixture(scope='module')
def runs(reduced, trajectories):
    tare, replay = eight_replay(trajectories['eight'])
    out = {}
    for name, cls in (('compiled', KalmanObserver), ('reference', ReferenceObserver)):
        probe = make_observer(reduced)
        observer = cls(reduced, probe.layout, probe.settings, probe.h)
        observer.reset(trajectories['eight'].q_i[0, :2])
        estimates = [observer.step(r, (0.0, 0.0)) for r in tare]
        assert observer.ready
        estimates += [observer.step(r, f) for r, f in replay]
        out[name] = (observer, estimates)
    return out


def test_the_compiled_path_is_the_reference_formulation(runs):
    compiled, new = runs['compiled']
    reference, old = runs['reference']
    assert len(new) == len(old)
    for a, b in zip(new, old):
        assert (a.time, a.measurements, a.rejected, a.failed_gauges, a.ready, a.healthy) \
            == (b.time, b.measurements, b.rejected, b.failed_gauges, b.ready, b.healthy)
    # to rounding: relative to each coordinate's largest value along the run, and to its
    # standard deviation (positions and rates differ by 1e6)
    x_new = np.array([np.concatenate([e.q, e.qd, e.d_hat]) for e in new])
    x_old = np.array([np.concatenate([e.q, e.qd, e.d_hat]) for e in old])
    var_new = np.array([np.concatenate([e.variance, e.d_variance]) for e in new])
    var_old = np.array([np.concatenate([e.variance, e.d_variance]) for e in old])
    assert x_new.shape[1] == var_new.shape[1] == reference.n_x
    error = np.abs(x_new - x_old) / np.abs(x_old).max(axis=0)
    n = 2 * reference.n_i
    assert np.max(error[:, :n]) < 1e-12
    # d from innovations of a micrometre on positions of decimetres (as the NIS below)
    assert np.max(error[:, n:]) < 1e-9
    assert np.max(np.abs(x_new - x_old) / np.sqrt(var_old)) < 1e-9
    np.testing.assert_allclose(var_new, var_old, rtol=5e-12)
    # the NIS from innovations of a micrometre on positions of decimetres: 1e5 times the
    # rounding of the positions
    np.testing.assert_allclose([e.nis for e in new], [e.nis for e in old], rtol=1e-9)
    np.testing.assert_allclose([e.nis_mean for e in new], [e.nis_mean for e in old],
                               rtol=1e-9)
    scale = np.sqrt(np.diag(reference.P))
    np.testing.assert_allclose(compiled.P / np.outer(scale, scale),
                               reference.P / np.outer(scale, scale), rtol=0, atol=1e-12)


def test_the_replay_takes_the_filter_off_its_usual_path(runs):
    """The events happened: a gauge gated (rejected, kept), the NaN gauge taken out, the
    encoder glitch rejected, predictions over several periods and none, healthy to the end."""
    observer, estimates = runs['compiled']
    times = np.array([e.time for e in estimates])
    periods = np.round(np.diff(times) / PARAMS.control_period)
    assert {0, 3, 4} <= set(periods.tolist())
    gated = [e for e in estimates if e.rejected and e.failed_gauges == ()]
    assert len(gated) >= 6
    assert estimates[-1].failed_gauges == (TAKEN_OUT,)
    assert observer.healthy and all(e.healthy for e in estimates)
    glitch = SETTINGS.tare_samples + 5 + GLITCH - 3         # (3 samples lost before it)
    before, at = estimates[glitch - 1], estimates[glitch]
    assert at.rejected >= 1 and at.measurements == before.measurements - 1
