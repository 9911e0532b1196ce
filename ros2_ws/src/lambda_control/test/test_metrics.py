"""Tracking metrics from series whose answers are known in closed form."""
import math

import numpy as np
import pytest

from lambda_control.metrics import (
    METRIC_NAMES,
    SETTLING_BAND_MM,
    STATIC_WINDOW_PERIODS,
    first_mode_hz,
    run_metrics,
    settling_time,
    tracking_metrics,
)
from lambda_control.paths import PHASE_MOTION, PHASE_POST, PHASE_PRE
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters

F1 = 1.8        # Hz, about the arm's first mode


def series(n=4000, dt=0.001):
    """A quarter of rest, half of motion, a quarter of rest (4 s at 1 kHz by default)."""
    t = dt * np.arange(n)
    phase = np.full(n, PHASE_MOTION)
    phase[: n // 4], phase[3 * n // 4:] = PHASE_PRE, PHASE_POST
    return t, phase


def metrics_of(t, phase, error, tip_desired=None, force=None, saturated=None, deflection=None):
    n = t.size
    desired = np.zeros((n, 2)) if tip_desired is None else tip_desired
    return tracking_metrics(t, desired + error, desired,
                            np.zeros((n, 2)) if deflection is None else deflection,
                            np.zeros((n, 2)) if force is None else force,
                            np.zeros(n, bool) if saturated is None else saturated, phase, F1)


def test_errors_count_over_the_motion_only_and_forces_over_the_run():
    t, phase = series()
    n = t.size
    error = np.zeros((n, 2))
    error[phase == PHASE_MOTION, 0] = 0.003            # 3 mm during the motion ...
    error[t < 0.5, 1] = 0.050                          # ... 50 mm in the rest before: ignored
    force = np.zeros((n, 2))
    force[phase == PHASE_MOTION, 0] = 6.0              # RMS over the motion: 6 N on sled 1
    force[200, 1] = -75.0                              # the peak, before the motion
    saturated = np.zeros(n, bool)
    saturated[1100:1150] = True
    deflection = np.zeros((n, 2))
    deflection[2000, 1] = 0.060
    m = metrics_of(t, phase, error, force=force, saturated=saturated, deflection=deflection)
    assert set(m) == set(METRIC_NAMES)
    assert m['rms_error_mm'] == pytest.approx(3.0)
    assert m['max_error_mm'] == pytest.approx(3.0)
    assert m['residual_vibration_mm'] == pytest.approx(0.0, abs=1e-12)
    assert m['static_offset_mm'] == pytest.approx(0.0, abs=1e-12)
    assert m['peak_force_n'] == 75.0 and m['rms_force_n'] == pytest.approx(6.0)
    assert m['saturated_s'] == pytest.approx(0.050)
    assert m['raw_peak_deflection_mm'] == pytest.approx(60.0)


def test_oscillation_is_the_first_mode_band_not_the_slow_error():
    t, phase = series()
    n = t.size
    motion = phase == PHASE_MOTION
    slow = np.zeros((n, 2))                    # rest to rest, 10 mm at its peak: the path's 0.5 Hz
    slow[motion, 0] = 0.010 * np.sin(np.pi * (t[motion] - 1.0) / 2.0) ** 2
    m_slow = metrics_of(t, phase, slow)
    vibration = np.zeros((n, 2))               # 2 mm at the first mode from the motion's start,
    after = np.clip(t - 3.0, 0.0, None)        # decaying after its end
    vibration[:, 1] = 0.002 * np.sin(2 * np.pi * F1 * (t - 1.0)) * (phase != PHASE_PRE) \
        * np.exp(-after / 0.3)
    m_both = metrics_of(t, phase, slow + vibration)
    assert m_slow['max_error_mm'] == pytest.approx(10.0, rel=1e-3)
    assert m_slow['max_oscillation_mm'] < 0.2                 # under 2 % of the slow error
    assert 1.9 < m_both['max_oscillation_mm'] < 2.3           # (the band's ringing: < 15 %)
    assert m_both['max_error_mm'] > 10.0


def phases(pre=0.5, motion=1.0, post=3.0, dt=0.001):
    """(t, phase, s): rest, motion and rest of the given lengths (s) at step dt; s: the time
    from the first post-actuation sample (one step after the motion's last; negative before)."""
    t = dt * np.arange(round((pre + motion + post) / dt) + 1)
    phase = np.where(t < pre, PHASE_PRE, np.where(t <= pre + motion, PHASE_MOTION, PHASE_POST))
    return t, phase, t - t[phase == PHASE_MOTION][-1] - dt


def after_path(t, phase, offset_mm, vibration_mm):
    """A tip error (N, 2) m: a slow 5 mm bump during the motion, then the constant offset
    (2,) mm plus vibration_mm (N, 2) after the path."""
    error = np.zeros((t.size, 2))
    motion, post = phase == PHASE_MOTION, phase == PHASE_POST
    error[motion, 0] = 0.005 * np.sin(np.pi * (t[motion] - t[motion][0])) ** 2
    error[post] = 1e-3 * (np.asarray(offset_mm) + vibration_mm[post])
    return error


def along(direction, signal):
    """signal (N,) along the unit vector ``direction`` (2,): (N, 2)."""
    return np.outer(signal, direction)


def test_an_offset_with_a_decaying_first_mode_splits_into_offset_and_vibration():
    t, phase, s = phases()
    amplitude, tau = 2.0, 0.4                 # mm, s
    vibration = along([0.0, 1.0], amplitude * np.exp(-s / tau) * np.cos(2 * np.pi * F1 * s))
    m = metrics_of(t, phase, after_path(t, phase, [0.3, 0.4], vibration))
    # the window's mean of the vibration is at most its envelope where the window starts
    window_start = s[-1] - STATIC_WINDOW_PERIODS / F1
    bound = amplitude * math.exp(-window_start / tau)           # 0.018 mm
    assert m['static_offset_mm'] == pytest.approx(0.5, abs=bound)
    assert m['residual_vibration_mm'] == pytest.approx(amplitude, abs=bound)


def test_a_lightly_damped_first_mode_is_vibration_and_does_not_settle():
    """1 % damping: the envelope falls to 71 % in the 3 s after the path."""
    t, phase, s = phases()
    zeta, amplitude = 0.01, 1.0
    omega = 2 * np.pi * F1
    vibration = along([0.6, 0.8], amplitude * np.exp(-zeta * omega * s) * np.cos(omega * s))
    m = metrics_of(t, phase, after_path(t, phase, [0.0, 0.0], vibration))
    # over whole periods the mean of the decaying cosine is at most zeta x its envelope there
    # (the integral's closed form), the window's one extra sample adds dt / window of it
    window = STATIC_WINDOW_PERIODS / F1
    bound = amplitude * math.exp(-zeta * omega * (s[-1] - window)) * (zeta + 0.001 / window)
    assert bound < 0.01
    assert m['static_offset_mm'] == pytest.approx(0.0, abs=bound)
    assert m['residual_vibration_mm'] == pytest.approx(amplitude, abs=bound)
    assert math.isnan(m['settling_time_s'])


def test_a_pure_offset_is_static_with_no_vibration_and_settled_at_the_paths_end():
    """A sled stuck short of its target: the error steps to a constant at the path's end."""
    t, phase, _ = phases()
    m = metrics_of(t, phase, after_path(t, phase, [0.3, -0.4], np.zeros((t.size, 2))))
    assert m['static_offset_mm'] == pytest.approx(0.5, rel=1e-12)
    assert m['residual_vibration_mm'] == pytest.approx(0.0, abs=1e-12)
    assert m['settling_time_s'] == 0.0


def test_settling_time_is_the_analytical_crossing_of_the_band_about_the_offset():
    """e = c + A exp(-s/tau) d after the path: the offset estimate is c + b d, b the window's
    mean of the decay (closed form), so |e - c_est| = A exp(-s/tau) - b falls through the band
    at s* = tau ln(A / (band + b)); the result is the first sample at or after s*."""
    t, phase, s = phases()
    amplitude, tau, band = 1.0, 0.3, SETTLING_BAND_MM
    decay = along([0.6, 0.8], amplitude * np.exp(-s / tau))
    m = metrics_of(t, phase, after_path(t, phase, [0.2, 0.0], decay))
    window = STATIC_WINDOW_PERIODS / F1
    end = s[-1]
    b = amplitude * tau * (math.exp(-(end - window) / tau) - math.exp(-end / tau)) / window
    crossing = tau * math.log(amplitude / (band + b))           # 0.689 s
    # the samples' mean differs from the integral's by about dt / (2 tau) of b
    sampled = b * 0.001 / tau
    assert crossing <= m['settling_time_s'] < crossing + 0.001 + tau * sampled / band
    assert m['residual_vibration_mm'] == pytest.approx(amplitude - b, abs=sampled)
    assert m['static_offset_mm'] == pytest.approx(np.hypot(0.2 + 0.6 * b, 0.8 * b), abs=sampled)


def test_the_offset_is_the_mean_of_the_last_whole_periods_at_most_two():
    def offset_and_residual(post, late_s, early_mm, late_mm):
        """An early level, then the late one for the last late_s s of post-actuation (x, mm)."""
        t, phase, s = phases(post=post)
        level = np.where(s >= s[-1] - late_s, late_mm, early_mm)
        m = metrics_of(t, phase, after_path(t, phase, [0.0, 0.0], along([1.0, 0.0], level)))
        return m['static_offset_mm'], m['residual_vibration_mm'], m['settling_time_s'], s
    period = 1 / F1                                                  # 0.556 s
    # 3 s: two periods (1.11 s), all of them on the late level
    offset, residual, settling, s = offset_and_residual(3.0, 1.2, 1.0, 0.2)
    assert (offset, residual) == (pytest.approx(0.2), pytest.approx(0.8))
    assert settling == pytest.approx(s[s >= s[-1] - 1.2][0])
    # 1 s: one period fits (not two, not all of the 1 s)
    offset, residual, _, _ = offset_and_residual(1.0, 0.6, 1.0, 0.2)
    assert (offset, residual) == (pytest.approx(0.2), pytest.approx(0.8))
    offset, _, _, _ = offset_and_residual(1.0, period / 2, 1.0, 0.2)  # half the period late
    assert offset == pytest.approx(0.6, abs=0.002)                   # (one sample's share)
    # 0.5 s, shorter than a period: all of it, 250 samples early and 250 late
    offset, residual, _, _ = offset_and_residual(0.5, 0.2495, 0.3, 0.1)
    assert (offset, residual) == (pytest.approx(0.2), pytest.approx(0.1))


def test_without_post_actuation_nothing_after_the_path_is_measured():
    t, phase, _ = phases(post=0.0)
    assert not np.any(phase == PHASE_POST)
    m = metrics_of(t, phase, np.zeros((t.size, 2)))
    for name in ('static_offset_mm', 'residual_vibration_mm', 'settling_time_s'):
        assert math.isnan(m[name])


def test_settling_time_edge_cases():
    t = np.arange(10.0)
    post = t >= 5                                                     # 5 s .. 9 s
    assert settling_time(t, np.zeros(10), post, 1.0, 4.0) == 0.0       # never left the band
    assert math.isnan(settling_time(t, np.zeros(10), post, 1.0, 4.1))  # too short to tell
    back = np.where(t < 7, 2.0, 0.0)                                  # inside from 7 s
    assert settling_time(t, back, post, 1.0, 2.0) == 2.0
    assert math.isnan(settling_time(t, back, post, 1.0, 2.1))         # not held long enough
    assert math.isnan(settling_time(t, np.full(10, 2.0), post, 1.0, 0.0))   # never came back
    assert math.isnan(settling_time(t, np.zeros(10), np.zeros(10, bool), 1.0, 0.0))


def test_a_vibration_above_the_band_is_not_settled_where_it_passes_through_it():
    """0.15 mm at f1 about the offset, ending at a zero crossing: the last samples lie inside
    the 0.1 mm band, the vibration does not."""
    t, phase, s = phases()
    end = s[-1]
    vibration = along([1.0, 0.0], 0.15 * np.sin(2 * np.pi * F1 * (s - end)))
    m = metrics_of(t, phase, after_path(t, phase, [0.0, 0.5], vibration))
    assert np.abs(vibration[-40:, 0]).max() < SETTLING_BAND_MM        # inside at the end (mm)
    assert m['residual_vibration_mm'] == pytest.approx(0.15, rel=1e-3)
    assert math.isnan(m['settling_time_s'])


def test_bad_input_is_refused_with_the_reason():
    t, phase = series(1000)
    n = t.size
    with pytest.raises(ValueError, match='tip has shape'):
        tracking_metrics(t, np.zeros((n, 3)), np.zeros((n, 2)), np.zeros((n, 2)),
                         np.zeros((n, 2)), np.zeros(n, bool), phase, F1)
    with pytest.raises(ValueError, match='no sample of the motion'):
        tracking_metrics(t, np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)),
                         np.zeros((n, 2)), np.zeros(n, bool), np.zeros(n), F1)
    with pytest.raises(ValueError, match='first mode'):
        tracking_metrics(t, np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)),
                         np.zeros((n, 2)), np.zeros(n, bool), phase, 0.0)


def test_run_metrics_takes_deflections_from_the_rigid_tip_and_the_force_limit():
    model = LambdaModel(default_parameters(), 'reduced')
    assert 1.0 < first_mode_hz(model) < 3.0
    t, phase = series(1000)
    n = t.size
    pose = np.tile(model.home()[0][:4], (n, 1))          # [s1, s2, beta1, beta2] at home
    rigid = model.rigid_tip_position(pose)
    assert rigid.shape == (n, 2)
    np.testing.assert_allclose(rigid[0], model.rigid_tip_position(model.home()[0]))
    tip = rigid + [0.0, -0.001]                          # deflected 1 mm
    force = np.zeros((n, 2))
    force[100:110, 1] = -model.params.force_limit        # at the limit: saturated
    m = run_metrics(model, t, tip, rigid, pose, force, phase)
    assert m['raw_peak_deflection_mm'] == pytest.approx(1.0)
    assert m['rms_error_mm'] == pytest.approx(1.0)
    assert m['saturated_s'] == pytest.approx(0.010)
