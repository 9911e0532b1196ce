"""``OracleEstimator`` (estimator ``oracle``): the true modal coordinates of the plant projected
onto the reduced model: a labelled research option for comparisons, impossible on hardware.
"""
from __future__ import annotations

import math

import numpy as np

from lambda_dynamics.linear_analysis import modal_projection
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import ModelConfig

from .estimate import Estimate


class OracleEstimator:
    """The plant's true modal coordinates projected onto the reduced model (research option).

    ``step(time, sled_position, sled_velocity, elastic_position, elastic_velocity, elastic_arm)``
    takes the ground truth (arrays in the plant's q order; elastic_arm: arm of each elastic
    coordinate) and returns an Estimate with zero variance and no disturbance force (d_hat
    zero: the laws compensate nothing).
    """

    name = 'oracle'

    def __init__(self, reduced: LambdaModel):
        self.model = reduced
        self.n_i = reduced.n_independent
        self._projections = {}

    def reset(self, *_args, **_kwargs) -> None:
        """Nothing to forget."""

    def step(self, time, sled_position, sled_velocity, elastic_position, elastic_velocity,
             elastic_arm) -> Estimate:
        arms = list(elastic_arm)
        key = (arms.count(1), arms.count(2))
        if key not in self._projections:
            plant = LambdaModel(self.model.params, ModelConfig('measured', key[0], key[1],
                                                               False, False))
            self._projections[key] = modal_projection(plant, self.model)
        P = self._projections[key]
        n_e = self.n_i - 2
        e = P @ np.asarray(elastic_position, dtype=float) if P.shape[1] else np.zeros(n_e)
        ed = P @ np.asarray(elastic_velocity, dtype=float) if P.shape[1] else np.zeros(n_e)
        q = np.concatenate([np.asarray(sled_position, dtype=float), e])
        qd = np.concatenate([np.asarray(sled_velocity, dtype=float), ed])
        finite = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and math.isfinite(time))
        return Estimate(time=float(time), q=q, qd=qd, variance=np.zeros(2 * self.n_i), nis=0.0,
                        nis_mean=0.0, measurements=0, rejected=0, failed_gauges=(), ready=True,
                        healthy=finite, reason='' if finite else 'non-finite ground truth',
                        encoders=q[:2])
