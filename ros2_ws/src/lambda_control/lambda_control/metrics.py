"""Tracking metrics of one run: one implementation for the offline comparison, the ROS
experiments (the trajectory node's result, recording analysis) and the robustness study.

Inputs are time series over the whole horizon (pre-actuation, motion, post-actuation), told
apart by the trajectory's phase codes. The metrics separate what happens during the motion
(path start to path end) from what is left after it:

* rms_error_mm, max_error_mm: tip error e(t) = |y(t) - y_d(t)| over the motion only (the rest
  before and after would dilute the RMS).
* max_oscillation_mm: the largest amplitude of the tip error's component around the arm's first
  natural frequency f1 (zero-phase Butterworth band-pass, order 4, f1/sqrt(2) to f1*sqrt(2)),
  over motion and post-actuation. The tip error of these laws is mostly quasi-static: the
  deflection the arm takes along the path differs from the planned one, at the path's own
  frequencies, and that part makes the max error. The vibration the laws differ in (active
  damping acts on it) is the first mode's; the band-pass keeps it and drops the slow part.
  The path's own components below the band are cut (the eight's 0.5 Hz entirely, its 1 Hz
  by a power gain of 0.011); the rest-to-rest blend's harmonics near f1 pass, so on a perfectly
  damped arm the measure is small, not zero. A band this narrow rings: a vibration that lasts
  only the 2 s of a motion reads about 10 % above its amplitude (the same for every law).
* static_offset_mm: the static error left after the path, |c| with c the mean of the error
  vector y(t) - y_d(t) over the last whole first-mode periods of post-actuation, as many as fit
  and at most STATIC_WINDOW_PERIODS = 2 (2/f1 = 1.11 s at 1.80 Hz: the comparison's 3 s after
  the path; one period, 0.56 s, of a goal's 1 s; all of post-actuation when shorter than a
  period): a sled held by friction short of its target leaves it. Whole periods average a
  steady vibration at f1 out exactly, a decaying one to zeta (its damping ratio) of its
  envelope there; one of frequency f and amplitude a shifts the mean by at most
  a |sin(pi f W)| / (pi f W) over the window W (two periods: 0.1 a within 10 % of f1). The
  second period halves that bound; more would reach back into the larger vibration and the
  motion's end.
* residual_vibration_mm: the largest error after the path (post-actuation) about the static
  offset, max |y(t) - y_d(t) - c|: the mean removed, not a fit or a band, so a constant offset
  reads zero and a vibration of any frequency, or a drift still under way, reads its full size.
* settling_time_s: from the path's end until |y(t) - y_d(t) - c| stays within SETTLING_BAND_MM
  = 0.1 mm (absolute, about the static offset: a band relative to the path's extent, 2 % of it
  1.4 to 3 mm, lies above the vibration every law leaves and tells none apart); NaN (not
  settled) when it is not inside for SETTLING_HOLD_PERIODS = 1 first-mode period (0.56 s)
  before the horizon's end: a vibration a little above the band passes through it twice a
  period. Without a post-actuation phase the three are NaN.
* raw_peak_deflection_mm: the largest elastic tip deflection (deformed minus rigid tip).
* peak_force_n, rms_force_n: the largest |F| over the run; the RMS over the motion of the sled
  force, the larger of the two sleds. saturated_s: time at the force limit.
"""
from __future__ import annotations

import functools
import math

import numpy as np
import scipy.signal

from lambda_dynamics.linear_analysis import natural_frequencies
from lambda_dynamics.model import LambdaModel

from .paths import PHASE_MOTION, PHASE_POST

METRIC_NAMES = ('rms_error_mm', 'max_error_mm', 'max_oscillation_mm', 'residual_vibration_mm',
                'static_offset_mm', 'settling_time_s', 'raw_peak_deflection_mm', 'peak_force_n',
                'rms_force_n', 'saturated_s')
SETTLING_BAND_MM = 0.1                               # about the static offset
STATIC_WINDOW_PERIODS = 2                            # of the first mode, at the horizon's end
SETTLING_HOLD_PERIODS = 1                            # of the first mode, inside the band
OSCILLATION_BAND = (1 / math.sqrt(2), math.sqrt(2))  # x f1
OSCILLATION_ORDER = 4


def tracking_metrics(t, tip, tip_desired, deflection, force, saturated, phase,
                     first_mode_hz: float) -> dict:
    """Metrics (see METRIC_NAMES and the module docstring). Arrays over N samples at a fixed
    step: t (N,) s, tip, tip_desired, deflection (N, 2) m, force (N, 2) N, saturated (N,)
    bool, phase (N,) phase codes; first_mode_hz: the arm's first natural frequency (Hz).
    Lengths in mm, forces in N, times in s. ValueError on mismatched shapes or no motion."""
    t = np.asarray(t, dtype=float)
    tip, tip_desired = np.asarray(tip, dtype=float), np.asarray(tip_desired, dtype=float)
    force, phase = np.asarray(force, dtype=float), np.asarray(phase)
    n = t.size
    shapes = {'tip': (tip.shape, (n, 2)), 'tip_desired': (tip_desired.shape, (n, 2)),
              'deflection': (np.shape(deflection), (n, 2)), 'force': (force.shape, (n, 2)),
              'saturated': (np.shape(saturated), (n,)), 'phase': (phase.shape, (n,))}
    for name, (shape, expected) in shapes.items():
        if shape != expected:
            raise ValueError(f'metrics: {name} has shape {shape}, expected {expected}')
    motion, post = phase == PHASE_MOTION, phase == PHASE_POST
    if not motion.any():
        raise ValueError('metrics: no sample of the motion phase')
    dt = float(np.median(np.diff(t))) if n > 1 else 0.0
    error_xy = tip - tip_desired
    err = np.linalg.norm(error_xy, axis=1)
    oscillation = oscillation_amplitude(error_xy, dt, first_mode_hz, motion | post)
    if post.any():
        offset = static_offset(t, error_xy, post, first_mode_hz)
        about_offset = np.linalg.norm(error_xy - offset, axis=1)
        residual = float(about_offset[post].max())
        settling = settling_time(t, about_offset, post, 1e-3 * SETTLING_BAND_MM,
                                 SETTLING_HOLD_PERIODS / first_mode_hz)
    else:       # nothing after the path was measured
        offset, residual, settling = np.full(2, math.nan), math.nan, math.nan
    return {
        'rms_error_mm': float(1e3 * np.sqrt(np.mean(err[motion] ** 2))),
        'max_error_mm': float(1e3 * err[motion].max()),
        'max_oscillation_mm': 1e3 * oscillation,
        'residual_vibration_mm': 1e3 * residual,
        'static_offset_mm': float(1e3 * np.linalg.norm(offset)),
        'settling_time_s': settling,
        'raw_peak_deflection_mm': float(1e3 * np.linalg.norm(deflection, axis=1).max()),
        'peak_force_n': float(np.abs(force).max()),
        'rms_force_n': float(np.sqrt(np.mean(force[motion] ** 2, axis=0)).max()),
        'saturated_s': float(np.count_nonzero(saturated) * dt),
    }


def oscillation_amplitude(error_xy, dt: float, first_mode_hz: float, inside) -> float:
    """Largest |band-passed tip error| (m) over the samples ``inside`` (N,) bool; error_xy
    (N, 2) m at step dt s; the band is OSCILLATION_BAND around first_mode_hz."""
    if not (first_mode_hz > 0 and dt > 0 and first_mode_hz * OSCILLATION_BAND[1] < 0.5 / dt):
        raise ValueError(f'metrics: first mode {first_mode_hz} Hz at step {dt} s')
    sos = scipy.signal.butter(OSCILLATION_ORDER, [first_mode_hz * b for b in OSCILLATION_BAND],
                              btype='bandpass', fs=1.0 / dt, output='sos')
    # odd extension by the whole series: the filter's start-up transient lasts seconds
    band = scipy.signal.sosfiltfilt(sos, error_xy, axis=0, padlen=len(error_xy) - 1)
    return float(np.linalg.norm(band[inside], axis=1).max())


def static_offset(t, error_xy, post, first_mode_hz: float) -> np.ndarray:
    """The static tip error (2,) m: the mean of ``error_xy`` (N, 2) m over the last whole
    periods of ``first_mode_hz`` (Hz) of the post-actuation samples (``post`` (N,) bool, at
    least one; t (N,) s at a fixed step), as many as fit, at most STATIC_WINDOW_PERIODS; all
    of post-actuation when not one period fits."""
    t_post = t[post]
    step = t_post[1] - t_post[0] if t_post.size > 1 else 0.0
    periods = min(STATIC_WINDOW_PERIODS,
                  math.floor((t_post[-1] - t_post[0] + step) * first_mode_hz + 1e-9))
    window = post if periods == 0 else post & (t >= t_post[-1] - periods / first_mode_hz)
    return error_xy[window].mean(axis=0)


def settling_time(t, err, post, band: float, hold_s: float) -> float:
    """Seconds from the first post-actuation sample until ``err`` (N,) stays within ``band``
    (t (N,) s, post (N,) bool): 0 when it never leaves it; NaN when it is not inside for at
    least ``hold_s`` s before the last sample (a vibration just above the band passes through
    it twice a period and may be inside at the horizon's end)."""
    if not post.any():
        return math.nan
    t_post, e_post = t[post], err[post]
    outside = np.flatnonzero(e_post > band)
    settled = 0 if outside.size == 0 else outside[-1] + 1
    if settled == e_post.size or t_post[-1] - t_post[settled] < hold_s:
        return math.nan
    return float(t_post[settled] - t_post[0])


@functools.cache
def first_mode_hz(model: LambdaModel) -> float:
    """The arm's first natural frequency (Hz) at home with the sleds held (the controllers hold
    them far stiffer than the arm); once per model."""
    return float(natural_frequencies(model)[0])


def run_metrics(model: LambdaModel, t, tip, tip_desired, pose, force, phase) -> dict:
    """Metrics of one run from what every consumer has: the measured and desired tip (N, 2),
    the measured pose as rows [s1, s2, beta1, ...] (N, k >= 3, m and rad; the deflection is the
    tip minus ``model.rigid_tip_position`` of the pose), the applied force (N, 2) in N
    (saturated where |F| reaches the model's force limit) and the phase codes (N,). The one
    builder of the offline loop, the trajectory node, recording analysis and the robustness
    study."""
    tip = np.asarray(tip, dtype=float)
    force = np.asarray(force, dtype=float)
    limit = model.params.force_limit
    saturated = np.any(np.abs(force) >= limit * (1 - 1e-9), axis=1)
    return tracking_metrics(t, tip, tip_desired, tip - model.rigid_tip_position(pose), force,
                            saturated, phase, first_mode_hz(model))


def estimation_metrics(elastic_true, elastic_estimated, tip, tip_estimated) -> dict:
    """Estimation errors of one run: the reduced elastic coordinate(s) (N, n_e), true (the
    plant projected onto the reduced model) and estimated, and the tip (N, 2), true and computed
    from the estimate through the reduced model. RMS and max in mm."""
    de = np.asarray(elastic_estimated, dtype=float) - np.asarray(elastic_true, dtype=float)
    dt = np.linalg.norm(np.asarray(tip_estimated, dtype=float) - np.asarray(tip, dtype=float),
                        axis=1)
    e1 = de[:, 0] if de.ndim == 2 and de.shape[1] else np.zeros(len(dt))
    return {'elastic_rms_mm': float(1e3 * np.sqrt(np.mean(e1 ** 2))),
            'elastic_max_mm': float(1e3 * np.abs(e1).max()),
            'tip_rms_mm': float(1e3 * np.sqrt(np.mean(dt ** 2))),
            'tip_max_mm': float(1e3 * dt.max())}
