"""The in-process control loop, ROS-free: one thread per robot that reads the hardware
interface, runs the estimator and the controller by direct calls, writes the command and sleeps
to an absolute deadline (the pattern of ros2_control's controller manager).

Nothing on the loop's path takes a message, waits for an executor or builds a message object.
The edges are two bounded buffers:

* in: reference chunks, reset requests and the controller's activation, posted by any thread
  (one lock, held for an append or a swap) and applied at the start of a period;
* out: one ``PeriodRecord`` per period for a publisher thread (``take_records``); in real time
  the oldest records are dropped when the publisher falls behind (counted: LoopMonitor
  ``dropped``), in lockstep the loop waits for room instead (a complete record, no deadline).

Period k (robot time t_k): read sample k (sensors and true state), take the force for
[t_k, t_(k+1)] from the supervisor (the command answering k - d, d =
control.command_delay_samples: its delay line), estimate, decide, hand the command answering
k to the supervisor, integrate [t_k, t_(k+1)], hand the record over, sleep to t_(k+1). The
robot's side of that (numbering, robot time, delay line, integration, the plant's stop) is
``lambda_hardware.period.RobotPeriod``, which the separate deployment's simulator steps too;
the offline closed loop runs this same step. In lockstep t_(k+1) = t_k + period. In real time the
robot's clock is the wall clock, as a real robot's is: a command written after the next
sampling instant is a deadline miss, and the robot coasts on the command it holds through the
instants that passed (t_(k+1) is then the first instant after the write; the skipped periods
are overruns, counted).

The drives keep their own clock in real time, in a thread of their own (``_drive_clock``): a loop
that leaves its sample unread for ``watchdog_timeout`` while that thread runs (a law that hangs, a
thread that died) no longer holds the robot's time. The drives go on without it
(``RobotPeriod.coast``) on the held command, then the watchdog ramps the forces to zero and
latches a trip that only an acknowledge clears; a loop that comes back reads the coasted state
as its next sample (the instants in between are misses and overruns). Only a robot that cannot
keep up with the wall clock for MAX_CATCH_UP periods lets its clock fall behind.
"""
from __future__ import annotations

import collections
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from lambda_hardware.driver import RobotDriver, RobotSample
from lambda_hardware.loop_monitor import LoopMonitor, LoopWindow
from lambda_hardware.period import ZERO_FORCE, RobotPeriod
from lambda_hardware.sensors import SensorReading
from lambda_hardware.supervisor import CommandSupervisor

from .controller import Controller, Decision, ReferenceResult

CLOCK_MODES = ('realtime', 'lockstep')
MIN_SLEEP = 5e-5        # s the loop sleeps at least per period
MAX_CATCH_UP = 50       # periods the robot coasts on one command before its clock falls behind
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
    stamp: float                   # s, the sample's stamp: robot time on the loop's time base
    periods: int                   # control periods until the next sample (> 1: overrun)
    window: LoopWindow | None = None     # a closed statistics window (every statistics period)
    arms: list | None = None             # the arms' centre lines after the period (every
                                         # arms_every periods; the publisher's markers)
    drives_enabled: bool = True          # False: drives off (a managed loop not yet active)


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


def trajectory_chunks(goal_id: str, t0: float, traj, size: int = 20) -> list[PostedReference]:
    """A feedforward ``traj`` (lambda_control.inversion: t (N,) s, q_i, qd_i, qdd_i, force, tip
    per sample) from ``t0`` (s, the stamps' clock) on, in chunks of ``size`` samples as the
    trajectory node streams it; for ``ControlLoop.post_reference``."""
    out = []
    for a in range(0, len(traj), size):
        b = min(a + size, len(traj))
        out.append(PostedReference(
            goal_id, t0 + traj.t[a], traj.t[a:b] - traj.t[a], traj.q_i[a:b].ravel(),
            traj.qd_i[a:b].ravel(), traj.qdd_i[a:b].ravel(), traj.force[a:b].ravel(),
            traj.tip[a:b].ravel()))
    return out


class ControlLoop:
    """The control loop of one robot.

    driver: the robot (RobotDriver); controller: its decisions; estimator: a callable
    (reading, sample, elastic_arm) -> estimate of the sample just read
    (``lambda_control.estimation.StateEstimator``: the observer on the sensor reading, or the
    oracle on the true sample); supervisor: the command's
    saturation and watchdog; clock_mode: 'realtime' (absolute deadlines on CLOCK_MONOTONIC)
    or 'lockstep' (as fast as the computation goes); statistics_every: periods per statistics
    window; outbox_size: records buffered for the publisher; priority: SCHED_FIFO priority of
    the loop thread (0: normal scheduling; in lockstep too, where the loop cannot run away:
    it sleeps whenever its outbox is full, so the threads that empty it get the CPU);
    arms_every: periods between the arms' shapes in the records (0: never; read in the loop,
    since the driver is not to be touched from another thread while it steps);
    reset_estimator: called after a reset of the robot; late_stop: (share, window) in real
    time: when more than ``share`` of the last ``window`` sampling instants passed without a
    fresh command, the controller stops the robot in a controlled way (``Controller.halt``,
    in ``stop_time`` s) and the reason is latched (``late_reason``) instead of running on
    with a growing effective delay (None: never); wait_for_activation: in lockstep, no
    period runs before the first ``request_activation(True)`` (robot time starts then, as the
    separate lockstep simulator's starts with the first command: deterministic); in real time
    the loop runs from the start, as a robot's clock does.

    Stamps: robot time plus a time base, the wall clock (time.time) at start and at each
    reset in real time, 0 in lockstep; ``stamp_time`` maps that to the time the stamps carry
    (ROS: whole nanoseconds). References are stamped on that clock, so the controller decides
    on it: the same numbers a controller node reads from the sample's stamp.
    """

    def __init__(self, driver: RobotDriver, controller: Controller,
                 estimator: Callable[[SensorReading, RobotSample, object], object],
                 supervisor: CommandSupervisor,
                 period: float, clock_mode: str = 'realtime', statistics_every: int = 1000,
                 outbox_size: int = 2000, priority: int = 0,
                 reset_estimator: Callable[[], None] | None = None, arms_every: int = 0,
                 stamp_time: Callable[[float], float] | None = None,
                 wait_for_activation: bool = False,
                 late_stop: tuple[float, int] | None = None, stop_time: float = 0.5):
        if clock_mode not in CLOCK_MODES:
            raise ValueError(f"unknown clock mode '{clock_mode}' (known: "
                             f"{', '.join(CLOCK_MODES)})")
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f'period must be positive and finite, got {period}')
        self.controller = controller
        self.estimator = estimator
        self.reset_estimator = reset_estimator
        self.supervisor = supervisor
        self.period = period
        self.clock_mode = clock_mode
        self.statistics_every = max(1, int(statistics_every))
        self.priority = priority
        self.arms_every = max(0, int(arms_every))
        self.robot_period = RobotPeriod(driver, supervisor, period)
        self.waiting = wait_for_activation and clock_mode == 'lockstep'
        self.stamp_time = stamp_time or (lambda t: t)
        self.time_base = 0.0
        self.monitor = LoopMonitor()
        self.acknowledged = ''             # the trip the last acknowledge cleared
        self.priority_error = ''
        self.references_rejected = 0
        self.references_late = 0
        self.references_inactive = 0     # refused: the controller was inactive
        self.references_out_of_travel = 0    # refused: past the rail (controller.reference_error)
        self.reset_error = ''            # why the last reset request was refused ('' if not)
        self.late_stop, self.stop_time = late_stop, stop_time
        self.clock = time.monotonic      # the deadlines' clock (a test may step its own)
        self.late_reason = ''            # why the loop stopped the robot for being late
        self._instants: collections.deque = collections.deque(
            maxlen=late_stop[1] if late_stop else 1)     # missed (1) or met (0), per instant
        self._missed = 0
        self._inbox: list = []
        self._inbox_lock = threading.Lock()
        self._outbox: collections.deque = collections.deque()
        self._taking = threading.Lock()     # a record taken is the publisher's (window carry)
        self._outbox_size = max(1, int(outbox_size))
        self._records_ready = threading.Event()
        self._room = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._drives: threading.Thread | None = None      # the drives' own clock (real time)
        self._robot = threading.Lock()      # the robot period: the loop's thread or the drives'
        # (monotonic s, ticks) of the sample the next period reads (real time)
        self._mark: tuple[float, int] | None = None
        self.error: BaseException | None = None      # what ended the thread, if anything
        self._cpu_mark: tuple[float, float] | None = None    # thread CPU s, perf_counter s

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

    def request_acknowledge(self) -> threading.Event:
        """Queue the acknowledge of a drive trip (``CommandSupervisor.acknowledge``); the
        returned event is set once done, ``acknowledged`` then holds the reason cleared ('' if
        none was latched)."""
        done = threading.Event()
        with self._inbox_lock:
            self._inbox.append(('acknowledge', None, done))
        return done

    def request_activation(self, active: bool, stop_time: float = 0.5) -> threading.Event:
        """Queue the managed loop's transition: ``active`` enables the drives and lets the
        controller command (``Controller.activate``); inactive, the controller refuses
        references and stops the sleds smoothly in ``stop_time`` s, then holds them
        (``Controller.deactivate``); before the first activation the drives are off. The
        returned event is set once applied."""
        done = threading.Event()
        with self._inbox_lock:
            self._inbox.append(('activate' if active else 'deactivate', stop_time, done))
        return done

    def take_records(self, timeout: float = 0.1) -> list[PeriodRecord]:
        """The records since the last call (oldest first); waits up to ``timeout`` s for one."""
        if not self._outbox and not self._records_ready.wait(timeout):
            return []
        self._records_ready.clear()
        out = []
        with self._taking:
            while self._outbox:
                out.append(self._outbox.popleft())
        self._room.set()
        return out

    # --- the thread -------------------------------------------------------------------------

    def start(self) -> None:
        self.time_base = time.time() if self.clock_mode == 'realtime' else 0.0
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='control_loop', daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._room.set()
        for thread in (self._thread, self._drives):
            if thread is not None:
                thread.join(timeout)

    @property
    def driver(self) -> RobotDriver:
        """The robot's driver (the robot period's: one object steps it)."""
        return self.robot_period.driver

    @property
    def counter(self) -> int:
        """k: the number of the sample the next period reads."""
        return self.robot_period.counter

    @property
    def ticks(self) -> int:
        """Robot time of that sample in periods."""
        return self.robot_period.ticks

    @property
    def fault(self) -> str:
        """Why the plant stopped ('' while it runs)."""
        return self.robot_period.fault

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def native_id(self) -> int | None:
        """The loop thread's OS thread id (its scheduling policy and CPU: /proc, os.sched_*);
        None before it started."""
        return None if self._thread is None else self._thread.native_id

    def _run(self) -> None:
        self._cpu_mark = (time.thread_time(), time.perf_counter())
        if self.priority:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
            except (PermissionError, OSError) as error:
                self.priority_error = f'SCHED_FIFO {self.priority} not applied: {error}'
        try:
            if self.clock_mode == 'realtime':
                self._run_realtime()
            else:
                while not self._stop.is_set():
                    if self.waiting:            # until the first activation
                        with self._robot:
                            self._apply_inbox()
                        time.sleep(0.001)
                        continue
                    self.step()
        except BaseException as error:  # noqa: BLE001 - reported by the node, the loop ends
            self.error = error

    def _run_realtime(self) -> None:
        period, clock = self.period, self.clock
        deadline = clock()                 # the instant of the next sample
        with self._robot:
            self._mark = (deadline, self.robot_period.ticks)
        # a loop thread that hangs or ends by an error leaves the drives going on by this
        # thread, until ``stop``
        self._drives = threading.Thread(target=self._drive_clock, name='drive_clock',
                                        daemon=True)
        self._drives.start()
        while not self._stop.is_set():
            # to the absolute deadline (no drift); when late, still a short sleep: it hands
            # the GIL to the edges' threads (references in, records out), which an
            # overloaded loop would otherwise starve
            time.sleep(max(deadline - clock(), MIN_SLEEP))
            self.step(next_deadline=deadline + period)
            deadline = self._mark[0]
            if clock() - deadline > MAX_CATCH_UP * period:
                # the robot's clock could not keep up with the wall clock (its drives coast
                # a silent loop): it falls behind from here on (counted as overruns)
                lag = int((clock() - deadline) / period)
                self.monitor.overrun(lag)
                deadline += lag * period
                with self._robot:
                    self._mark = (deadline, self.robot_period.ticks)

    # --- one period -------------------------------------------------------------------------

    def step(self, next_deadline: float | None = None) -> PeriodRecord:
        """One period (the thread calls it; tests may call it directly, without the thread).
        ``next_deadline``: monotonic time of the next sampling instant (real time)."""
        clock = time.perf_counter
        t0 = clock()
        robot = self.robot_period
        with self._robot:
            self._apply_inbox()
            # the drives coasted by themselves while the loop was away: sample k is read late
            away = robot.take_coast()
            if away:
                self._late_instants(away)
                if next_deadline is not None:
                    next_deadline += away * self.period
            k, t = robot.counter, robot.time
            # the window of the periods before this one, complete with their phases
            window = self.monitor.take_window() if k and k % self.statistics_every == 0 \
                else None
            if window is not None:
                window.thread_cpu_percent = self._thread_cpu_percent(t0)
            reading, sample = self.driver.measure(), robot.sample()
            # the force over [t_k, t_(k+1)]: the command answering k - d (held or ramped)
            force = robot.force()
        t1 = clock()
        self.monitor.sample_published(k, t0)
        estimate = self.estimator(reading, sample, self.driver.elastic_arm)
        t2 = clock()
        # references are stamped on the stamps' clock (the wall clock in real time)
        decision = self.controller.decide(self.stamp_time(self.time_base + t), estimate)
        t3 = clock()
        with self._robot:
            if decision.force is not None:        # the command answering k, for the next period
                if not self.supervisor.offer(k, decision.force, k, robot.now):
                    self.monitor.command_received(k, clock())
            t4 = clock()
            periods = robot.ahead           # > 0: the drives coasted while this law ran
            if periods:
                self._late_instants(periods)
                force = ZERO_FORCE if robot.fault else force
            else:
                periods = 1
                if next_deadline is not None:
                    late = self.clock() - next_deadline
                    self.monitor.deadline_check(k if late <= 0 else k - 1, k)
                    if late > 0:     # sample k + 1's instant has passed: the robot coasted
                        periods = min(MAX_CATCH_UP, 2 + int(late / self.period))
                        self.monitor.overrun(periods - 1)
                    self._count_instants(periods - 1 if late > 0 else 0, periods)
                force = robot.integrate(force, periods)      # zero once the plant stopped
            t5 = clock()
            robot.next_sample(periods)
            if next_deadline is not None:     # the instant of the sample the next period reads
                self._mark = (next_deadline + (periods - 1) * self.period, robot.ticks)
            self.monitor.step_done(t5 - t4)
            arms = self.driver.deformed_arms() \
                if self.arms_every and robot.counter % self.arms_every == 0 else None
            record = PeriodRecord(k, t, reading, sample, estimate, decision, force,
                                  self.supervisor.watchdog_active, robot.robot_fault, t4 - t0,
                                  self.time_base + t, periods, window, arms,
                                  self.supervisor.enabled)
        self._hand_over(record)
        t6 = clock()
        for name, a, b in zip(PHASES, (t0, t1, t2, t3, t4, t5), (t1, t2, t3, t4, t5, t6)):
            self.monitor.phase(name, b - a)
        return record

    def _late_instants(self, periods: int) -> None:
        """``periods`` sampling instants the drives went through by themselves: missed."""
        self.monitor.deadline_check(-1, 0)
        if periods > 1:
            self.monitor.overrun(periods - 1)
        self._count_instants(periods, periods)

    def _drive_clock(self) -> None:
        """The drives' own clock (real time, a thread of its own): when the loop has not read
        its sample for ``watchdog_timeout`` s of this thread's own running time, the robot goes
        on without it, up to the present instant, as real drives do: on the held command, then
        the watchdog's ramp to zero and its latched trip (in robot time, from the last command).
        Silence is judged while this thread runs: a process that was not scheduled at all
        (the loop and its drives stalled alike) is the loop's own catch-up, not a hang."""
        period, timeout = self.period, self.supervisor.watchdog_timeout
        seen = None                 # (mark, when this thread first saw its sample unread)
        while not self._stop.wait(max(timeout / 2, period)):
            mark, now = self._mark, self.clock()
            if mark is None or now - mark[0] <= period:
                seen = None
                continue
            if seen is None or seen[0] is not mark:
                seen = (mark, now)
                continue
            if now - seen[1] < timeout:
                continue
            with self._robot:
                if self._mark is mark:      # else the loop came back meanwhile
                    self.robot_period.coast(mark[1] + int((self.clock() - mark[0]) / period))

    def _count_instants(self, missed: int, instants: int) -> None:
        """The last ``instants`` sampling instants, ``missed`` of them without a fresh command;
        past the late-stop share of the window: the controlled stop, latched."""
        if self.late_stop is None:
            return
        line = self._instants
        for i in range(instants):          # no list built: this runs every period
            flag = 1 if i < missed else 0
            if len(line) == line.maxlen:   # the append drops the oldest instant
                self._missed -= line[0]
            line.append(flag)
            self._missed += flag
        share, window = self.late_stop
        if self._missed > share * window and not self.late_reason \
                and self.controller.active:
            self.late_reason = (f'the loop missed {self._missed} of its last {window} '
                                f'sampling instants (more than {100 * share:g} %): '
                                'controlled stop')
            self.controller.halt(self.late_reason, self.stop_time)

    def _thread_cpu_percent(self, now: float) -> float:
        """CPU of the calling thread since the last window, % of one core (NaN at the first:
        a step called without the thread)."""
        cpu = time.thread_time()
        mark, self._cpu_mark = self._cpu_mark, (cpu, now)
        if mark is None or now <= mark[1]:
            return math.nan
        return 100.0 * (cpu - mark[0]) / (now - mark[1])

    def _hand_over(self, record: PeriodRecord) -> None:
        box = self._outbox
        if len(box) >= self._outbox_size:
            if self.clock_mode == 'lockstep':        # no deadline: wait for the publisher
                while len(box) >= self._outbox_size and not self._stop.is_set():
                    self._room.clear()
                    self._room.wait(0.05)
            else:
                self._drop_oldest(record)
        box.append(record)
        self._records_ready.set()

    def _drop_oldest(self, newest: PeriodRecord) -> None:
        """Drop the oldest record (counted). Its statistics window goes on with the record after
        it (merged into that one's own, which follows it): the statistics, misses and drops of
        a second are never lost with a period, least of all under the overload that drops
        periods. Under the lock: the publisher may be taking the records meanwhile."""
        with self._taking:
            if not self._outbox:
                return
            old = self._outbox.popleft()
            self.monitor.dropped(1)
            if old.window is not None:
                after = self._outbox[0] if self._outbox else newest
                after.window = old.window if after.window is None \
                    else old.window.merged(after.window)

    def _apply_inbox(self) -> None:
        if not self._inbox:
            return
        with self._inbox_lock:
            items, self._inbox = self._inbox, []
        for item in items:
            if isinstance(item, tuple):
                self._request(*item)
                continue
            result = self.controller.offer_reference(item.goal_id, item.t0, item.time_offset,
                                                     item.q, item.qd, item.qdd, item.force_ff,
                                                     item.tip)
            self.references_rejected += result == ReferenceResult.REJECTED
            self.references_late += result == ReferenceResult.LATE
            self.references_inactive += result == ReferenceResult.INACTIVE
            self.references_out_of_travel += result == ReferenceResult.OUT_OF_TRAVEL

    def _request(self, kind: str, argument, done: threading.Event) -> None:
        t = self.robot_period.time
        if kind == 'reset':
            self._reset(argument, done)
            return
        if kind == 'acknowledge':
            self.acknowledged = self.supervisor.acknowledge(t)
        elif kind == 'activate':            # also the acknowledge of a late stop
            self.supervisor.enable(t)
            self.controller.activate()
            self.waiting = False
            self.late_reason, self._missed = '', 0
            self._instants.clear()
        else:                     # the drives stay on: the controller holds the robot
            self.controller.deactivate(argument)
        done.set()

    def _reset(self, sled_position, done: threading.Event) -> None:
        try:
            self.robot_period.reset(sled_position)
        except ValueError as error:
            self.reset_error = str(error)
        else:
            self.reset_error = ''
            self.time_base = time.time() if self.clock_mode == 'realtime' else 0.0
            self.monitor.reset()
            self.controller.reset()
            if self.reset_estimator is not None:
                self.reset_estimator()
        done.set()
