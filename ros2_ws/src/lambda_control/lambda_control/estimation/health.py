"""The observer's health (ROS-free): the innovation gates and their counters, the gauges taken
out, the windowed normalized innovation squared (NIS), and the unhealthy latch with its first
reason. The filter (``ekf``) computes the innovations and their predicted variances;
``FilterHealth`` decides which readings enter.

Every gauge's normalized innovation is gated (``gate`` standard deviations), an encoder reading
further than ``encoder_gate`` from its prediction and beyond ``gate`` standard deviations of it
is rejected (a jump no sled makes in one period; a statistical gate alone would reject the best
sensor exactly when the model is wrong, e.g. at the friction's breakaway, and a fixed one alone
after a gap between samples, when the prediction has spread); a rejected or non-finite value is
skipped. A gauge is taken out of the filter when it is non-finite or beyond ``fault_gate``
standard deviations (a fault, not the model error that the soft gate skips: near the base joint
the higher modes' strain reaches 13 standard deviations on the eight) for ``fail_samples``
samples in a row, or stuck (bit-identical for ``stuck_samples`` samples, with noisy sensors).
The NIS averaged over ``nis_window`` samples and per measurement is 1 for a consistent filter;
above ``nis_limit`` the filter counts as inconsistent. Unhealthy (latched, the first reason
kept, until ``reset``): NIS above the limit, no working encoder for ``fail_samples`` samples,
too few working gauges to determine the elastic state, or what the filter itself reports (a
non-finite estimate, a failed model evaluation, a lost or malformed sample). The controller
then stops commanding.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from .settings import ObserverSettings


def determines(C: np.ndarray) -> bool:
    """Whether gauge rows C (G, n_e) determine the elastic coordinates (full column rank)."""
    return C.shape[0] >= C.shape[1] > 0 and np.linalg.matrix_rank(C) == C.shape[1]


class FilterHealth:
    """The health bookkeeping of one filter.

    settings: the tuning (gates, counts, NIS window and limit); C (G_used, n_e): the strain per
    elastic coordinate of the gauges the model uses, ``gauges`` (G_used,) their indices among
    the ``n_gauges`` of the layout; ``detect_stuck``: whether bit-identical readings are a
    fault (not with exact readings, which repeat legitimately at rest).
    """

    def __init__(self, settings: ObserverSettings, C: np.ndarray, gauges: tuple, n_gauges: int,
                 detect_stuck: bool):
        self.settings = settings
        self.C = C
        self.gauges = gauges
        self.n_gauges = n_gauges
        self.detect_stuck = detect_stuck
        self.gate2 = settings.gate ** 2
        self.fault_gate2 = settings.fault_gate ** 2
        self.reset()

    def reset(self) -> None:
        """Healthy again, every gauge back in, counters and the NIS window empty."""
        self.healthy, self.reason = True, ''
        self.failed = set()                 # layout indices of the gauges taken out
        self._failed_checked = 0            # how many of them the observability check saw
        self._encoder_misses = [0, 0]
        self._gauge_misses = [0] * len(self.gauges)
        self._same = [0] * self.n_gauges
        self._last_strain = [math.nan] * self.n_gauges
        self._nis = deque(maxlen=self.settings.nis_window)
        self._nis_sum = [0.0, 0]
        self.last_nis = 0.0

    def fail(self, reason: str) -> None:
        """Unhealthy for ``reason``; the first reason is kept until ``reset``."""
        if self.healthy:
            self.healthy, self.reason = False, reason

    @property
    def nis_mean(self) -> float:
        """Windowed normalized innovation squared per measurement (1: consistent)."""
        return self._nis_sum[0] / self._nis_sum[1] if self._nis_sum[1] else 0.0

    # --- gates ----------------------------------------------------------------------------------

    def gate_encoders(self, innovations: list, variances: list) -> tuple[list, int]:
        """Which of the two encoder readings enter, from their innovations (m) and predicted
        variances (m^2, the prior's plus the quantization's); (accepted (2,) bool, rejected).
        No valid reading of an encoder for ``fail_samples`` samples fails the filter."""
        gate, gate2 = self.settings.encoder_gate, self.gate2
        accepted, rejected = [], 0
        for k, (v, var) in enumerate(zip(innovations, variances)):
            ok = math.isfinite(v)
            # a glitch is a jump beyond both the limit and what the prediction allows (after a
            # gap between samples its covariance has grown)
            if ok and abs(v) > gate and v * v > gate2 * var:
                ok = False
                rejected += 1
            accepted.append(ok)
            self._encoder_misses[k] = 0 if ok else self._encoder_misses[k] + 1
        if max(self._encoder_misses) >= self.settings.fail_samples:
            self.fail(f'no valid encoder reading for {self.settings.fail_samples} samples')
        return accepted, rejected

    def gate_gauges(self, innovations: list, variances: list) -> tuple[list, int]:
        """Which gauge readings (of ``gauges``) enter, from their innovations and predicted
        variances (strain, strain^2); (accepted (G_used,) bool, rejected). A gauge non-finite
        or beyond ``fault_gate`` for ``fail_samples`` samples in a row is taken out."""
        gate2, fault_gate2, failed = self.gate2, self.fault_gate2, self.failed
        accepted, rejected = [], 0
        for k, (g, v, var) in enumerate(zip(self.gauges, innovations, variances)):
            ok = g not in failed and math.isfinite(v)
            faulty = not ok
            if ok and v * v > gate2 * var:
                ok = False
                rejected += 1
                faulty = v * v > fault_gate2 * var
            accepted.append(ok)
            if not faulty:
                self._gauge_misses[k] = 0
            elif g not in failed:
                self._gauge_misses[k] += 1
                if self._gauge_misses[k] >= self.settings.fail_samples:
                    failed.add(g)
        return accepted, rejected

    # --- gauges taken out -----------------------------------------------------------------------

    def take_out(self, gauges) -> None:
        """Take the gauges (layout indices) out of the filter."""
        self.failed.update(int(g) for g in gauges)

    def check_stuck(self, strain: list) -> None:
        """Take out a gauge (of the layout's) whose readings stayed bit-identical for
        ``stuck_samples`` samples."""
        if not self.detect_stuck:
            return
        limit = self.settings.stuck_samples
        for g, (v, last) in enumerate(zip(strain, self._last_strain)):
            self._same[g] = self._same[g] + 1 if v == last else 0
            if self._same[g] >= limit:
                self.failed.add(g)
        self._last_strain = strain

    def check_observable(self) -> None:
        """When gauges were taken out since the last check: the working ones must still
        determine the elastic coordinates, else the filter fails."""
        if len(self.failed) == self._failed_checked:
            return
        self._failed_checked = len(self.failed)
        working = np.array([g not in self.failed for g in self.gauges], dtype=bool)
        if not determines(self.C[working]):
            self.fail(f'too few working strain gauges (failed: '
                      f'{", ".join(map(str, sorted(self.failed)))}): the elastic state is not '
                      'observable')

    # --- consistency ----------------------------------------------------------------------------

    def record_nis(self, nis: float, measurements: int, judged: bool) -> None:
        """One update's NIS over ``measurements`` scalar measurements into the window;
        ``judged`` (the tare done): a full window above ``nis_limit`` per measurement fails the
        filter."""
        if len(self._nis) == self._nis.maxlen:
            old_nis, old_m = self._nis[0]
            self._nis_sum[0] -= old_nis
            self._nis_sum[1] -= old_m
        self._nis.append((nis, measurements))
        self._nis_sum[0] += nis
        self._nis_sum[1] += measurements
        self.last_nis = nis
        if judged and len(self._nis) == self._nis.maxlen and self.nis_mean > \
                self.settings.nis_limit:
            self.fail(f'inconsistent filter: mean normalized innovation squared '
                      f'{self.nis_mean:.3g} per measurement over {len(self._nis)} samples '
                      f'(limit {self.settings.nis_limit})')
