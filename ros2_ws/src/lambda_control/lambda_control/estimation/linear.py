"""The observer as a linear system (ROS-free): the extended Kalman filter in steady state,
linearized at one pose, for the linear analysis of the loop (gain_design.sampled_closed_loop).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from lambda_dynamics.linear_analysis import linearize

if TYPE_CHECKING:
    from .ekf import KalmanObserver


@dataclass(frozen=True)
class LinearObserver:
    """The observer as a linear system at one pose (``linearize_observer``).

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


def linearize_observer(observer: KalmanObserver, q_i) -> LinearObserver:
    """``observer`` in steady state, linearized at rest at the reduced pose q_i (n_i,).

    The mean's step (acceleration held over the period) and the covariance's transition use
    the reduced model's Jacobian there; the gain is the steady-state Kalman gain of that
    transition with the filter's Q and R (discrete Riccati equation), for the encoders and the
    gauges the model uses, all accepted (no gating). The filter's update with the gauges'
    least-squares combination is a sufficient statistic of the gauges: the same gain.
    """
    n_i, h = observer.n_i, observer.h
    lin = linearize(observer.model, np.asarray(q_i, dtype=float)[:n_i])
    Minv = np.linalg.inv(lin.mass)
    A21, A22, B2 = -Minv @ lin.stiffness, -Minv @ lin.damping, Minv @ lin.input_matrix
    eye = np.eye(n_i)
    # qd+ = qd + h (A21 q + A22 qd + B2 u); q+ = q + h (qd + qd+) / 2
    g = 0.5 * h * h
    mean = np.block([[eye + g * A21, h * eye + g * A22], [h * A21, eye + h * A22]])
    mean_input = np.vstack([g * B2, h * B2])
    covariance = np.block([[eye, h * eye], [h * A21, eye + h * A22]])
    H = np.zeros((2 + len(observer.gauges), observer.n_x))
    H[:2, :2] = np.eye(2)
    H[2:, 2:n_i] = observer.C
    R = np.diag([observer.r_encoder] * 2 + [observer.r_gauge] * len(observer.gauges))
    prior = scipy.linalg.solve_discrete_are(covariance.T, H.T, observer.Q, R)
    gain = prior @ H.T @ np.linalg.inv(H @ prior @ H.T + R)
    return LinearObserver(transition=mean, input_matrix=mean_input, output_matrix=H, gain=gain,
                          covariance=(np.eye(observer.n_x) - gain @ H) @ prior,
                          gauges=observer.gauges)
