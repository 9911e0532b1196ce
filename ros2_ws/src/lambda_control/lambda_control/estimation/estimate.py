"""What every estimator returns for one sample: the reduced state, the sleds' disturbance forces
and the estimator's health."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(slots=True)
class Estimate:
    """The estimated reduced state at ``time`` and the estimator's health.

    q, qd (n_i,): [s1, s2, e1] (m) and rates; variance (2 n_i,): diagonal of the covariance of
    [q, qd]; nis: this update's normalized innovation squared; nis_mean: windowed NIS per
    measurement (1 when consistent); measurements / rejected: used / gated in this update;
    failed_gauges: indices taken out; ready: tare done (the laws may use the elastic state);
    healthy False with ``reason`` when the controller must stop; encoders (2,): the sled
    positions (m) read with this sample, raw (the controlled stop of an unhealthy estimator
    runs on them; empty where none were read); d_hat (2,): the disturbance force on each sled
    (N, in Mbar q_i'' = fbar + Bbar (u + d)) that the laws compensate, d_variance (2,) its
    variance (N^2); zero where the estimator has none (the oracle).
    """

    time: float
    q: np.ndarray
    qd: np.ndarray
    variance: np.ndarray
    nis: float
    nis_mean: float
    measurements: int
    rejected: int
    failed_gauges: tuple
    ready: bool
    healthy: bool
    reason: str
    encoders: object = ()
    d_hat: object = (0.0, 0.0)
    d_variance: object = (0.0, 0.0)
