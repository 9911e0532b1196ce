"""Timing of the robot's control loop, measured where the robot is (ROS-free).

The simulator (or a hardware driver) tells the monitor when it publishes sample k, when the
command answering k arrives, whether the command answering the previous sample was there when a
step latched its force, and how long each step took. ``take_window`` returns the figures of one
reporting window and starts the next; totals accumulate since start-up.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class LoopWindow:
    """Figures of one reporting window (times in microseconds)."""

    first_counter: int
    last_counter: int
    overruns: int
    deadline_misses: int
    latency_us: list = field(default_factory=list)
    step_time_us: list = field(default_factory=list)
    phase_us: dict = field(default_factory=dict)     # phase name -> [us per period]
    dropped: int = 0                                 # records the publisher did not get
    thread_cpu_percent: float = math.nan             # the loop thread's CPU, % of one core

    def merged(self, later: LoopWindow) -> LoopWindow:
        """This window and the ``later`` one after it as one window (its CPU share: the
        later's)."""
        phases = {name: [*self.phase_us.get(name, []), *later.phase_us.get(name, [])]
                  for name in {**self.phase_us, **later.phase_us}}
        return LoopWindow(self.first_counter, later.last_counter,
                          self.overruns + later.overruns,
                          self.deadline_misses + later.deadline_misses,
                          [*self.latency_us, *later.latency_us],
                          [*self.step_time_us, *later.step_time_us], phases,
                          self.dropped + later.dropped, later.thread_cpu_percent)


class LoopMonitor:
    """Publish times of the last ``ring`` samples, command latencies, deadline misses, overruns.

    Times are seconds of one monotonic clock (``time.perf_counter``). Deadline misses count only
    once the loop is closed: after the first command since start-up or ``reset``.
    """

    def __init__(self, ring: int = 4096):
        self._published = np.full(ring, np.nan)
        self.total_steps = 0
        self.total_overruns = 0
        self.total_deadline_misses = 0
        self.total_dropped = 0
        self.reset()

    def reset(self) -> None:
        """The sample counter starts again at 0 (robot reset): forget publish times."""
        self._published[:] = np.nan
        self.loop_closed = False
        self.newest = -1
        self._window = LoopWindow(0, -1, 0, 0)

    def sample_published(self, counter: int, now: float) -> None:
        self._published[counter % self._published.size] = now
        self.newest = counter
        if self._window.last_counter < self._window.first_counter:
            self._window.first_counter = counter
        self._window.last_counter = counter

    def command_received(self, counter: int, now: float) -> float | None:
        """A valid command answering sample ``counter`` arrived; returns its latency in s."""
        self.loop_closed = True
        if not 0 <= self.newest - counter < self._published.size:
            return None
        latency = now - float(self._published[counter % self._published.size])
        if not math.isfinite(latency):
            return None
        self._window.latency_us.append(latency * 1e6)
        return latency

    def deadline_check(self, answered: int, required: int) -> bool:
        """At a latch: ``answered`` is the newest sample with a command; True on a miss."""
        missed = self.loop_closed and answered < required
        if missed:
            self._window.deadline_misses += 1
            self.total_deadline_misses += 1
        return missed

    def step_done(self, seconds: float) -> None:
        self._window.step_time_us.append(seconds * 1e6)
        self.total_steps += 1

    def phase(self, name: str, seconds: float) -> None:
        """Time one phase of the period took (phases keep the order of their first call)."""
        self._window.phase_us.setdefault(name, []).append(seconds * 1e6)

    def dropped(self, records: int = 1) -> None:
        self._window.dropped += records
        self.total_dropped += records

    def overrun(self, periods: int) -> None:
        self._window.overruns += periods
        self.total_overruns += periods

    def take_window(self) -> LoopWindow:
        window, self._window = self._window, LoopWindow(self.newest + 1, self.newest, 0, 0)
        return window
