"""The in-process control loop, ROS-free: one thread per robot that reads the hardware
interface, runs the estimator and the controller by direct calls, writes the command and sleeps
to an absolute deadline (the pattern of ros2_control's controller manager).

Nothing on the loop's path takes a message, waits for an executor or builds a message object.
The edges are two bounded buffers:

* in: reference chunks and reset requests, posted by any thread (one lock, held for an
  append or a swap) and applied at the start of a period;
* out: one ``PeriodRecord`` per period for a publisher thread (``take_records``); in real time
  the oldest records are dropped when the publisher falls behind (counted: LoopMonitor
  ``dropped``), in lockstep the loop waits for room instead (a complete record, no deadline).

Period k (robot time t_k = k * period): read sample k (sensors and true state), estimate,
decide, hand the command answering k to the supervisor, then integrate [t_k, t_(k+1)] with the
command answering k - 1 (the robot's one sample of delay, as in the separate deployment and the
offline loop), hand the record over, sleep to t_(k+1). A deadline miss is a command written
after the next sampling instant; periods the loop wakes too late for are overruns (the robot's
clock then lags the wall clock, as the simulator's does).
"""
from __future__ import annotations

import collections
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from lambda_hardware.driver import PlantFault, RobotDriver, RobotSample
from lambda_hardware.loop_monitor import LoopMonitor, LoopWindow
from lambda_hardware.sensors import SensorReading
from lambda_hardware.supervisor import CommandSupervisor

from .closed_loop import make_observer
from .controller import Controller, Decision, ReferenceResult
from .observer import ESTIMATORS, KalmanObserver, ObserverSettings, OracleEstimator

CLOCK_MODES = ('realtime', 'lockstep')
PHASES = ('read', 'estimate', 'law', 'write', 'integrate', 'handoff')


@dataclass
class PeriodRecord:
    """What the loop did in one period: sample k as read, its estimate, the decision, the force
    applied over [t_k, t_(k+1)], the robot's status; ``compute_s``: read to command written."""

    counter: int
    time: float                    # s, robot time t_k
    reading: SensorReading
    sample: RobotSample
    estimate: object
    decision: Decision
    applied_force: tuple
    watchdog_active: bool
    fault: str
    compute_s: float
    window: LoopWindow | None = None     # a closed statistics window (every diagnostics period)


@dataclass
class PostedReference:
    """A reference chunk as ``Controller.offer_reference`` takes it."""

    goal_id: str
    t0: float
    time_offset: object
    q: object
    qd: object
    qdd: object
    force_ff: object
    tip: object


@dataclass
class DriverEstimator:
    """The state estimate of the newest sample, straight from the driver: ``observer`` on its
    sensors (estimator 'ekf') or ``oracle`` on its true state ('oracle')."""

    name: str
    observer: KalmanObserver | None
    oracle: OracleEstimator | None

    @classmethod
    def build(cls, name: str, reduced, settings: ObserverSettings | None = None):
        if name not in ESTIMATORS:
            raise ValueError(f"unknown estimator '{name}' (known: {', '.join(ESTIMATORS)})")
        if name == 'ekf':
            return cls(name, make_observer(reduced, settings), None)
        return cls(name, None, OracleEstimator(reduced))

    def __call__(self, driver: RobotDriver):
        if self.observer is not None:
            return self.observer.step(driver.measure())
        s = driver.sample()
        return self.oracle.step(s.time, s.q[:2], s.qd[:2], s.q[4:], s.qd[4:], driver.elastic_arm)

    def reset(self) -> None:
        """The robot was reset: the observer starts again at the next reading's sleds."""
        (self.observer or self.oracle).reset()


class ControlLoop:
    """The control loop of one robot.

    driver: the robot (RobotDriver); controller: its decisions; estimator: a callable that
    returns the estimate of the newest sample from the driver (the observer on
    ``driver.measure()``, or the oracle on ``driver.sample()``); supervisor: the command's
    saturation and watchdog; clock_mode: 'realtime' (absolute deadlines on CLOCK_MONOTONIC)
    or 'lockstep' (as fast as the computation goes); statistics_every: periods per statistics
    window; outbox_size: records buffered for the publisher; priority: SCHED_FIFO priority of
    the loop thread (0: normal scheduling; not applied in lockstep).
    """

    def __init__(self, driver: RobotDriver, controller: Controller,
                 estimator: Callable[[RobotDriver], object], supervisor: CommandSupervisor,
                 period: float, clock_mode: str = 'realtime', statistics_every: int = 1000,
                 outbox_size: int = 2000, priority: int = 0,
                 reset_estimator: Callable[[], None] | None = None):
        if clock_mode not in CLOCK_MODES:
            raise ValueError(f"unknown clock mode '{clock_mode}' (known: "
                             f"{', '.join(CLOCK_MODES)})")
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f'period must be positive and finite, got {period}')
        self.driver = driver
        self.controller = controller
        self.estimator = estimator
        self.reset_estimator = reset_estimator
        self.supervisor = supervisor
        self.period = period
        self.clock_mode = clock_mode
        self.statistics_every = max(1, int(statistics_every))
        self.priority = priority
        self.monitor = LoopMonitor()
        self.counter = 0
        self.fault = ''
        self.priority_error = ''
        self.references_rejected = 0
        self.references_late = 0
        self.reset_error = ''            # why the last reset request was refused ('' if not)
        self._inbox: list = []
        self._inbox_lock = threading.Lock()
        self._outbox: collections.deque = collections.deque()
        self._outbox_size = max(1, int(outbox_size))
        self._records_ready = threading.Event()
        self._room = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None      # what ended the thread, if anything

    # --- the edges (any thread) -------------------------------------------------------------

    def post_reference(self, chunk: PostedReference) -> None:
        """Queue a reference chunk; it is applied at the start of the next period."""
        with self._inbox_lock:
            self._inbox.append(chunk)

    def request_reset(self, sled_position=None) -> threading.Event:
        """Queue a reset of the robot (home, or the given sled positions); the returned event
        is set once done, ``reset_error`` then holds '' or why it was refused."""
        done = threading.Event()
        with self._inbox_lock:
            self._inbox.append(('reset', sled_position, done))
        return done

    def take_records(self, timeout: float = 0.1) -> list[PeriodRecord]:
        """The records since the last call (oldest first); waits up to ``timeout`` s for one."""
        if not self._outbox and not self._records_ready.wait(timeout):
            return []
        self._records_ready.clear()
        out = []
        while self._outbox:
            out.append(self._outbox.popleft())
        self._room.set()
        return out

    # --- the thread -------------------------------------------------------------------------

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='control_loop', daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._room.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        if self.priority and self.clock_mode == 'realtime':
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
            except (PermissionError, OSError) as error:
                self.priority_error = f'SCHED_FIFO {self.priority} not applied: {error}'
        try:
            if self.clock_mode == 'realtime':
                self._run_realtime()
            else:
                while not self._stop.is_set():
                    self.step()
        except BaseException as error:  # noqa: BLE001 - reported by the node, the loop ends
            self.error = error

    def _run_realtime(self) -> None:
        period, clock = self.period, time.monotonic
        deadline = clock()
        while not self._stop.is_set():
            delay = deadline - clock()
            if delay > 0:
                time.sleep(delay)          # to the absolute deadline: no drift
            self.step(next_deadline=deadline + period)
            deadline += period
            late = clock() - deadline
            if late > period:              # woke too late for whole periods: skip them
                skipped = int(late / period)
                self.monitor.overrun(skipped)
                deadline += skipped * period

    # --- one period -------------------------------------------------------------------------

    def step(self, next_deadline: float | None = None) -> PeriodRecord:
        """One period (the thread calls it; tests may call it directly, without the thread).
        ``next_deadline``: monotonic time of the next sampling instant (real time)."""
        clock = time.perf_counter
        t0 = clock()
        self._apply_inbox()
        k, t = self.counter, self.counter * self.period
        # the window of the periods before this one, complete with their phases
        window = self.monitor.take_window() if k and k % self.statistics_every == 0 else None
        reading, sample = self.driver.measure(), self.driver.sample()
        t1 = clock()
        self.monitor.sample_published(k, t0)
        estimate = self.estimator(self.driver)
        t2 = clock()
        decision = self.controller.decide(t, estimate)
        t3 = clock()
        # the force over [t_k, t_(k+1)]: the command answering k - 1 (held or ramped), then
        # the command answering k for the next period
        force = self.supervisor.force_for_step(t)
        if decision.force is not None:
            if not self.supervisor.offer(k, decision.force, k, t):
                self.monitor.command_received(k, clock())
        t4 = clock()
        if next_deadline is not None:
            written = time.monotonic()
            self.monitor.deadline_check(k if written <= next_deadline else k - 1, k)
        if not self.fault:
            try:
                self.driver.step(force, self.period)
            except PlantFault as error:
                self.fault = str(error)
        t5 = clock()
        self.counter += 1
        self.monitor.step_done(t5 - t4)
        record = PeriodRecord(k, t, reading, sample, estimate, decision, tuple(force),
                              self.supervisor.watchdog_active, self.fault, t4 - t0, window)
        self._hand_over(record)
        t6 = clock()
        for name, a, b in zip(PHASES, (t0, t1, t2, t3, t4, t5), (t1, t2, t3, t4, t5, t6)):
            self.monitor.phase(name, b - a)
        return record

    def _hand_over(self, record: PeriodRecord) -> None:
        box = self._outbox
        if len(box) >= self._outbox_size:
            if self.clock_mode == 'lockstep':        # no deadline: wait for the publisher
                while len(box) >= self._outbox_size and not self._stop.is_set():
                    self._room.clear()
                    self._room.wait(0.05)
            else:
                box.popleft()
                self.monitor.dropped(1)
        box.append(record)
        self._records_ready.set()

    def _apply_inbox(self) -> None:
        if not self._inbox:
            return
        with self._inbox_lock:
            items, self._inbox = self._inbox, []
        for item in items:
            if isinstance(item, tuple):
                self._reset(*item[1:])
                continue
            result = self.controller.offer_reference(item.goal_id, item.t0, item.time_offset,
                                                     item.q, item.qd, item.qdd, item.force_ff,
                                                     item.tip)
            self.references_rejected += result == ReferenceResult.REJECTED
            self.references_late += result == ReferenceResult.LATE

    def _reset(self, sled_position, done: threading.Event) -> None:
        try:
            self.driver.reset(sled_position)
        except ValueError as error:
            self.reset_error = str(error)
        else:
            self.reset_error = ''
            self.counter = 0
            self.fault = ''
            self.supervisor.reset(0.0)
            self.monitor.reset()
            self.controller.reset()
            if self.reset_estimator is not None:
                self.reset_estimator()
        done.set()
