"""Tracking metrics of one run, shared by the offline comparison and the ROS experiments.

Inputs are time series over the whole horizon (pre-actuation, motion, post-actuation):
tip error e_tip(t) = |y(t) - y_d(t)|; elastic tip deflection d(t) = deformed minus rigid tip
position of the same pose, and d_d(t) the deflection the feedforward planned (the inversion
deflects the arm on purpose, so the raw deflection would not tell controllers apart).
"""
from __future__ import annotations

import numpy as np

from lambda_dynamics.model import LambdaModel

METRIC_NAMES = ('rms_error_mm', 'max_error_mm', 'max_oscillation_mm', 'raw_peak_deflection_mm',
                'residual_vibration_mm', 'peak_force_n', 'saturated_s')


def tracking_metrics(t, tip, tip_desired, deflection, deflection_desired, force, saturated,
                     phase, post_phase: int = 2) -> dict:
    """Metrics (see METRIC_NAMES). Arrays over N samples: t (N,), tip, tip_desired, deflection,
    deflection_desired, force (N, 2) in SI units, saturated (N,) bool, phase (N,) as the
    trajectory's phase codes. Lengths in mm, forces in N, times in s.

    residual_vibration_mm: the largest tip error after the motion ended (post-actuation phase).
    saturated_s: time during which the command was saturated.
    """
    t = np.asarray(t, dtype=float)
    err = np.linalg.norm(np.asarray(tip) - np.asarray(tip_desired), axis=1)
    osc = np.linalg.norm(np.asarray(deflection) - np.asarray(deflection_desired), axis=1)
    post = np.asarray(phase) == post_phase
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    return {
        'rms_error_mm': float(1e3 * np.sqrt(np.mean(err ** 2))),
        'max_error_mm': float(1e3 * err.max()),
        'max_oscillation_mm': float(1e3 * osc.max()),
        'raw_peak_deflection_mm': float(1e3 * np.linalg.norm(deflection, axis=1).max()),
        'residual_vibration_mm': float(1e3 * err[post].max()) if post.any() else 0.0,
        'peak_force_n': float(np.abs(force).max()),
        'saturated_s': float(np.count_nonzero(saturated) * dt),
    }


def run_metrics(model: LambdaModel, t, tip, tip_desired, pose, pose_desired, force,
                phase) -> dict:
    """Metrics of one run from what every consumer has: the measured and desired tip (N, 2),
    the measured and desired pose as rows [s1, s2, beta1, ...] (N, k >= 3, m and rad; the
    deflections are the tips minus ``model.rigid_tip_position`` of these poses), the applied
    force (N, 2) in N (saturated where |F| reaches the model's force limit) and the phase codes
    (N,). The one builder of the offline loop, the trajectory node and recording analysis."""
    tip, tip_desired = np.asarray(tip, dtype=float), np.asarray(tip_desired, dtype=float)
    force = np.asarray(force, dtype=float)
    limit = model.params.force_limit
    saturated = np.any(np.abs(force) >= limit * (1 - 1e-9), axis=1)
    return tracking_metrics(t, tip, tip_desired, tip - model.rigid_tip_position(pose),
                            tip_desired - model.rigid_tip_position(pose_desired), force,
                            saturated, phase)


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
