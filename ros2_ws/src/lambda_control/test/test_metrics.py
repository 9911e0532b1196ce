"""Tracking metrics from series whose answers are known in closed form."""
import math

import numpy as np
import pytest

from lambda_control.metrics import (
    METRIC_NAMES,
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


def test_residual_vibration_and_settling_time_after_the_path():
    t, phase = series()
    n = t.size
    tip_desired = np.zeros((n, 2))
    tip_desired[:, 0] = 0.1 * np.clip(t - 1.0, 0, 2) / 2      # a 100 mm line: 2 mm band
    error = np.zeros((n, 2))
    after = t - 3.0
    decaying = 0.008 * np.exp(-after / 0.5) * np.cos(2 * np.pi * F1 * after)
    error[phase == PHASE_POST, 1] = decaying[phase == PHASE_POST]
    m = metrics_of(t, phase, error, tip_desired=tip_desired)
    assert m['residual_vibration_mm'] == pytest.approx(8.0, rel=0.01)
    outside = np.flatnonzero((phase == PHASE_POST) & (np.abs(error[:, 1]) > 0.002))
    assert m['settling_time_s'] == pytest.approx(t[outside[-1] + 1] - t[phase == PHASE_POST][0])
    # the last peak above 2 mm (0.556 s: 2.6 mm) and before the envelope's 2 mm time (0.69 s)
    assert 0.556 < m['settling_time_s'] < 0.5 * math.log(4)


def test_settling_time_edge_cases():
    t = np.arange(10.0)
    post = t >= 5
    assert settling_time(t, np.zeros(10), post, 1.0) == 0.0        # never left the band
    assert math.isnan(settling_time(t, np.full(10, 2.0), post, 1.0))   # never came back
    assert math.isnan(settling_time(t, np.zeros(10), np.zeros(10, bool), 1.0))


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
