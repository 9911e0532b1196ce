"""Tracking metrics from series whose answers are known in closed form."""
import numpy as np
import pytest

from lambda_control.metrics import METRIC_NAMES, run_metrics, tracking_metrics
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters

PRE, MOTION, POST = 0, 1, 2        # the trajectory's phase codes


def series(n=1000, dt=0.001):
    t = dt * np.arange(n)
    phase = np.full(n, MOTION)
    phase[:200], phase[800:] = PRE, POST
    return t, phase


def test_known_errors_forces_and_saturation():
    t, phase = series()
    n = t.size
    desired = np.zeros((n, 2))
    tip = np.zeros((n, 2))
    tip[:, 0] = 0.003                      # 3 mm everywhere ...
    tip[900, 1] = 0.004                    # ... and 5 mm once, after the motion
    deflection = np.zeros((n, 2))
    deflection[:, 1] = 0.002               # 2 mm more than planned
    force = np.zeros((n, 2))
    force[100:150, 0] = 60.0
    force[300, 1] = -75.0
    saturated = np.zeros(n, bool)
    saturated[100:150] = True
    m = tracking_metrics(t, tip, desired, deflection, np.zeros((n, 2)), force, saturated, phase)
    assert set(m) == set(METRIC_NAMES)
    expected_rms = 1e3 * np.sqrt((0.003 ** 2 * (n - 1) + 0.005 ** 2) / n)
    assert m['rms_error_mm'] == pytest.approx(expected_rms)
    assert m['max_error_mm'] == pytest.approx(5.0)
    assert m['residual_vibration_mm'] == pytest.approx(5.0)
    assert m['max_oscillation_mm'] == pytest.approx(2.0)
    assert m['raw_peak_deflection_mm'] == pytest.approx(2.0)
    assert m['peak_force_n'] == 75.0
    assert m['saturated_s'] == pytest.approx(0.050)


def test_no_post_phase_means_no_residual_vibration():
    t, phase = series()
    phase[:] = MOTION
    n = t.size
    m = tracking_metrics(t, np.ones((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)),
                         np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n, bool), phase)
    assert m['residual_vibration_mm'] == 0.0


def test_run_metrics_takes_deflections_from_the_rigid_tip_and_the_force_limit():
    model = LambdaModel(default_parameters(), 'reduced')
    t, phase = series(200)
    n = t.size
    pose = np.tile(model.home()[0][:4], (n, 1))          # [s1, s2, beta1, beta2] at home
    rigid = model.rigid_tip_position(pose)
    assert rigid.shape == (n, 2)
    np.testing.assert_allclose(rigid[0], model.rigid_tip_position(model.home()[0]))
    tip = rigid + [0.0, -0.001]                          # deflected 1 mm more than planned
    force = np.zeros((n, 2))
    force[10:20, 1] = -model.params.force_limit          # at the limit: saturated
    m = run_metrics(model, t, tip, rigid, pose, pose[:, :3], force, phase)
    assert m['max_oscillation_mm'] == pytest.approx(1.0)
    assert m['rms_error_mm'] == pytest.approx(1.0)
    assert m['saturated_s'] == pytest.approx(0.010)
