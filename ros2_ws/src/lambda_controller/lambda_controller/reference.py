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

    Each sample: time t (s), q, qd, qdd (n_i,), force_ff (2,), tip (2,). Samples must be appended
    in increasing time; a sample not newer than the last is refused (returns False).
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

    def append(self, t: float, q, qd, qdd, force_ff, tip) -> bool:
        row = [*map(float, q), *map(float, qd), *map(float, qdd), *map(float, force_ff),
               *map(float, tip)]
        if (len(row) != 3 * self.n + 4 or not math.isfinite(t)
                or not all(math.isfinite(v) for v in row)
                or (self.times and t <= self.times[-1])):
            return False
        self.times.append(float(t))
        self.rows.append(row)
        if len(self.times) > self.capacity:
            del self.times[:len(self.times) - self.capacity]
            del self.rows[:len(self.rows) - self.capacity]
        return True

    @classmethod
    def from_trajectory(cls, traj, t_offset: float = 0.0) -> 'ReferenceBuffer':
        buf = cls(traj.q_i.shape[1], capacity=len(traj) + 1)
        for k in range(len(traj)):
            buf.append(traj.t[k] + t_offset, traj.q_i[k], traj.qd_i[k], traj.qdd_i[k],
                       traj.force[k], traj.tip[k])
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
