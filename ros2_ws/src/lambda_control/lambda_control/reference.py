"""Reference samples indexed by the time they apply to, interpolated by stamp.

Used by the controller node (samples arrive over ROS ahead of time) and the offline closed loop
(samples come from a FeedforwardTrajectory): the same interpolation in both, so transport jitter
never misaligns a reference with the state it is compared to.
"""
from __future__ import annotations

import bisect
import math

import numpy as np

from .control_laws import Reference


class ReferenceBuffer:
    """Time-ordered reference samples; ``at(t, lead)`` interpolates linearly.

    Each sample: time t (s), q, qd, qdd (n_i,), force_ff (2,), tip (2,). Samples are appended in
    blocks in increasing time; a block that is malformed or not newer than the last sample is
    refused whole (returns False).
    """

    def __init__(self, n: int, capacity: int = 20000):
        self.n = n
        self.capacity = capacity
        self.times: list[float] = []
        self.rows: list[list[float]] = []   # q, qd, qdd, force_ff, tip

    def __len__(self) -> int:
        return len(self.times)

    def clear(self) -> None:
        self.times.clear()
        self.rows.clear()

    def extend(self, times, q, qd, qdd, force_ff, tip) -> bool:
        """Append a block of N samples: times (N,) in s, q, qd, qdd (N, n), force_ff and tip
        (N, 2). All or nothing: refused (False) unless the shapes fit, every value is finite
        and the times increase strictly, also across the last sample already held."""
        times = np.asarray(times, dtype=float).reshape(-1)
        try:
            rows = np.hstack([np.asarray(a, dtype=float).reshape(times.size, -1)
                              for a in (q, qd, qdd, force_ff, tip)])
        except ValueError:
            return False
        if (times.size == 0 or rows.shape[1] != 3 * self.n + 4
                or not (np.all(np.isfinite(times)) and np.all(np.isfinite(rows)))
                or np.any(np.diff(times) <= 0) or (self.times and times[0] <= self.times[-1])):
            return False
        self.times.extend(times.tolist())
        self.rows.extend(rows.tolist())
        if len(self.times) > self.capacity:
            del self.times[:len(self.times) - self.capacity]
            del self.rows[:len(self.rows) - self.capacity]
        return True

    @classmethod
    def from_trajectory(cls, traj, t_offset: float = 0.0) -> ReferenceBuffer:
        buf = cls(traj.q_i.shape[1], capacity=len(traj) + 1)
        buf.extend(traj.t + t_offset, traj.q_i, traj.qd_i, traj.qdd_i, traj.force, traj.tip)
        return buf

    @property
    def end_time(self) -> float:
        return self.times[-1] if self.times else -math.inf

    def covers(self, t: float) -> bool:
        return bool(self.times) and self.times[0] <= t <= self.times[-1]

    def _row(self, t: float) -> list[float]:
        times = self.times
        if t <= times[0]:
            return self.rows[0]
        if t >= times[-1]:
            return self.rows[-1]
        k = bisect.bisect_right(times, t) - 1
        a = (t - times[k]) / (times[k + 1] - times[k])
        r0, r1 = self.rows[k], self.rows[k + 1]
        return [x + a * (y - x) for x, y in zip(r0, r1)]

    def at(self, t: float, lead: float = 0.0) -> tuple[Reference, np.ndarray]:
        """Reference for a state sampled at t: desired q, qd at t; qdd and the feedforward force
        at t + lead (the time the command acts, given the command delay). Also the desired tip.
        """
        n = self.n
        now = self._row(t)
        ahead = self._row(t + lead) if lead else now
        ref = Reference(q=np.array(now[:n]), qd=np.array(now[n:2 * n]),
                        qdd=np.array(ahead[2 * n:3 * n]),
                        force_ff=np.array(ahead[3 * n:3 * n + 2]))
        return ref, np.array(now[3 * n + 2:])
