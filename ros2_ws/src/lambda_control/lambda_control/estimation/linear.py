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

    The state is the filter's, x = [q_i, q_i', d] (n_x = 2 n_i + n_d; d the sleds' disturbance
    forces, N). With the prior x_pri (n_x,) at a sample and the measurements y = [s1, s2, strain
    of ``gauges``] (2 + G_used,): the estimate x = x_pri + gain (y - output_matrix x_pri), and
    the next prior transition @ x + input_matrix @ u, u (2,) the drives' force over the period
    (N). A law reads x[:2 n_i] and, compensating, subtracts x[2 n_i:] from its command.
    """

    transition: np.ndarray       # (n_x, n_x)
    input_matrix: np.ndarray     # (n_x, 2)
    output_matrix: np.ndarray    # (2 + G_used, n_x)
    gain: np.ndarray             # (n_x, 2 + G_used)
    covariance: np.ndarray       # (n_x, n_x) of the estimate, steady state
    gauges: tuple                # the layout's gauge indices in y[2:]
    n_d: int                     # disturbance forces at the end of the state


def linearize_observer(observer: KalmanObserver, q_i) -> LinearObserver:
    """``observer`` in steady state, linearized at rest at the reduced pose q_i (n_i,).

    The mean's step (acceleration held over the period, d entering as the force does) and the
    covariance's transition use the reduced model's Jacobian there, d a random walk; the gain
    is the steady-state Kalman gain of that transition with the filter's Q and R (discrete
    Riccati equation), for the encoders and the gauges the model uses, all accepted (no
    gating). The filter's update with the gauges' least-squares combination is a sufficient
    statistic of the gauges: the same gain.
    """
    n_i, n_d, h = observer.n_i, observer.n_d, observer.h
    lin = linearize(observer.model, np.asarray(q_i, dtype=float)[:n_i])
    Minv = np.linalg.inv(lin.mass)
    A21, A22, B2 = -Minv @ lin.stiffness, -Minv @ lin.damping, Minv @ lin.input_matrix
    eye, zero, zero_b = np.eye(n_i), np.zeros((n_d, n_i)), np.zeros((n_d, 2))
    # qd+ = qd + h (A21 q + A22 qd + B2 (u + d)); q+ = q + h (qd + qd+) / 2; d+ = d
    g = 0.5 * h * h
    mean = np.block([[eye + g * A21, h * eye + g * A22, g * B2],
                     [h * A21, eye + h * A22, h * B2],
                     [zero, zero, np.eye(n_d)]])
    mean_input = np.vstack([g * B2, h * B2, zero_b])
    covariance = np.block([[eye, h * eye, np.zeros((n_i, n_d))],
                           [h * A21, eye + h * A22, h * B2],
                           [zero, zero, np.eye(n_d)]])
    H = np.zeros((2 + len(observer.gauges), observer.n_x))
    H[:2, :2] = np.eye(2)
    H[2:, 2:n_i] = observer.C
    R = np.diag([observer.r_encoder] * 2 + [observer.r_gauge] * len(observer.gauges))
    # solved with the state in units of its initial standard deviations and the measurements in
    # units of their noise: positions (um), rates and forces (N), encoders and gauges differ by
    # 10^6 and more, too far apart for the solver's own balancing
    D, E = np.sqrt(np.diag(observer.P0)), np.sqrt(np.diag(R))
    scaled = scipy.linalg.solve_discrete_are(
        (covariance / D[:, None] * D[None, :]).T, (H / E[:, None] * D[None, :]).T,
        observer.Q / np.outer(D, D), R / np.outer(E, E))
    prior = scaled * np.outer(D, D)
    gain = prior @ H.T @ np.linalg.inv(H @ prior @ H.T + R)
    return LinearObserver(transition=mean, input_matrix=mean_input, output_matrix=H, gain=gain,
                          covariance=(np.eye(observer.n_x) - gain @ H) @ prior,
                          gauges=observer.gauges, n_d=n_d)
