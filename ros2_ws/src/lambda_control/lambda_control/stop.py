"""A smooth stop of the reduced model from any state of a trajectory (ROS-free).

Used when a goal is cancelled: the sleds decelerate with a C^4 velocity profile and then rest;
the elastic coordinates are the internal dynamics and follow the reduced model's elastic rows
driven by that sled motion, so the feedforward of the sled rows is consistent with them.
"""
from __future__ import annotations

import numpy as np

from lambda_dynamics.model import LambdaModel

from .inversion import FeedforwardTrajectory
from .paths import PHASE_STOP, blend, blend_integral


def stop_profile(model: LambdaModel, q0, v0, T: float, dt: float,
                 settle: float = 1.5) -> FeedforwardTrajectory:
    """Stop from (q0, v0) (reduced q_i and q_i') in T s, sampled every dt from dt on, then
    ``settle`` s at rest: a FeedforwardTrajectory (t from the start of the stop, phase
    PHASE_STOP, meta['duration_s'] = T).

    Sleds: velocity v0 (1 - sigma(t / T)), i.e. position q0 + v0 T (tau - int sigma). Elastic
    coordinates: the elastic rows Mbar_es s'' + Mbar_ee e'' = fbar_e integrated from the state
    at the cancel (semi-implicit Euler at dt).
    """
    q0, v0 = np.asarray(q0, dtype=float), np.asarray(v0, dtype=float)
    n_stop = int(round(T / dt))
    n = n_stop + int(round(settle / dt))
    e, ed = q0[2:].copy(), v0[2:].copy()
    rows = []
    for j in range(1, n + 1):
        x = np.array([min(j / n_stop, 1.0)])
        q, qd, qdd = q0.copy(), v0.copy(), np.zeros_like(q0)
        q[:2] = q0[:2] + v0[:2] * T * (x[0] - blend_integral(x)[0])
        qd[:2] = v0[:2] * (1 - blend(x)[0])
        qdd[:2] = -v0[:2] * blend(x, 1)[0] / T
        q[2:], qd[2:] = e, ed
        full, full_d = model.complete(q, qd)
        d = model.loop_free(q, qd, full[2:4])
        qdd[2:] = np.linalg.solve(d.mass[2:, 2:], d.force[2:] - d.mass[2:, :2] @ qdd[:2])
        force = (d.mass @ qdd - d.force)[:2]
        rows.append((j * T / n_stop, q, qd, qdd, full[2:4], force, model.tip_position(full),
                     model.tip_velocity(full, full_d)))
        ed = ed + dt * qdd[2:]
        e = e + dt * ed
    columns = [np.array(c) for c in zip(*rows)]
    return FeedforwardTrajectory(*columns, phase=np.full(n, PHASE_STOP, dtype=np.uint8),
                                 meta={'method': 'stop', 'duration_s': T})


def plan_stop(model: LambdaModel, q0, v0, T: float, dt: float, force_budget: float,
              attempts: int = 8) -> FeedforwardTrajectory:
    """The stop of ``stop_profile`` lasting T s, or 1.5x longer each time its feedforward needs
    more than ``force_budget`` N (stopping from full speed in 0.5 s can need more than the
    motors have); the last attempt is returned whatever its force."""
    for _ in range(attempts):
        stop = stop_profile(model, q0, v0, T, dt)
        if np.abs(stop.force).max() <= force_budget:
            break
        T *= 1.5
    return stop
