"""Command supervision of the robot: validation, zero-order hold, saturation, watchdog and the
command delay line (ROS-free).

Hardware-independent safety layer between the command topic and the driver. Times are the
robot's own time base in s (the simulation time in the simulator). Every deployment and study
(the in-process loop, the simulator node, the offline closed loop) takes the force of each
period from ``force_for_step``, so the command delay is applied here and nowhere else.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

WATCHDOG_TIMEOUT = 0.005    # s without a valid command before the ramp (the nodes' default)
WATCHDOG_RAMP_TIME = 0.02   # s of the ramp to zero (the nodes' default)
IMPLAUSIBLE = 2.0           # a command beyond this many times the force limit trips the drives


@dataclass
class CommandCounts:
    accepted: int = 0
    rejected_non_finite: int = 0
    rejected_length: int = 0
    rejected_stale: int = 0
    rejected_future: int = 0
    rejected_malformed: int = 0   # bytes that are no ActuatorCommand (refuse_malformed)
    rejected_implausible: int = 0  # beyond IMPLAUSIBLE x the force limit (a trip)
    rejected_slew: int = 0        # changing faster than the drive's slew rate (a trip)
    not_applied: int = 0          # valid, but the drives were disabled or tripped

    @property
    def rejected(self) -> int:
        return (self.rejected_non_finite + self.rejected_length + self.rejected_stale
                + self.rejected_future + self.rejected_malformed + self.rejected_implausible
                + self.rejected_slew)


@dataclass
class CommandSupervisor:
    """Holds the last valid command and decides the force applied in each step.

    force_limit: |F| in N; watchdog_timeout: s without a valid command before the forces are
    ramped to zero; ramp_time: s of that linear ramp; max_age: oldest state (in samples behind the
    newest published one) a command may still answer; delay_samples: d >= 1, the command
    answering sample k acts over [t_(k+d), t_(k+d+1)] (robot.yaml, control.command_delay_samples):
    ``force_for_step``, called once at each sampling instant, latches the newest command and
    passes it through a line of d - 1 periods (zero force at first and after a reset).

    Drives disabled (``disable``, a managed simulator that is inactive): the force ramps to
    zero as the watchdog ramps it, and valid commands still count as answers (``last_counter``:
    a lockstep clock keeps its pace) but are not applied until ``enable``.

    Drives tripped (``trip``: the reason, latched): a command no controller can mean, a
    non-finite force or one beyond IMPLAUSIBLE x the force limit, is refused, not clamped, and
    trips the drives: the held force ramps to zero as the watchdog ramps it, and valid commands
    count as answers but are not applied until ``acknowledge``. So does a command that changes
    by more than ``max_slew`` N per sample since the last one applied (the drive's slew rate
    times the period; counted over the samples between the two). A reset of the robot does not
    clear it. The watchdog trips them too, as a drive's heartbeat monitor does: once a command
    was applied, a watchdog ramp that reaches zero force (no valid command for
    ``watchdog_timeout`` + ``ramp_time``) latches the trip; a command within the ramp resumes.
    """

    force_limit: float
    watchdog_timeout: float
    ramp_time: float
    max_age: int = 50
    delay_samples: int = 1
    max_slew: float = math.inf     # N per sample: the largest change between two commands
    counts: CommandCounts = field(default_factory=CommandCounts)

    def __post_init__(self):
        if int(self.delay_samples) != self.delay_samples or self.delay_samples < 1:
            # the command answering sample k is computed after t_k: it cannot act before t_(k+1)
            raise ValueError(f'delay_samples must be an integer >= 1, got {self.delay_samples}')
        self.enabled = True
        self.trip = ''
        self.reset(0.0)

    @classmethod
    def for_robot(cls, params, watchdog_timeout: float, ramp_time: float,
                  **options) -> CommandSupervisor:
        """The supervisor of the robot ``params`` (lambda_dynamics RobotParameters) describes:
        its force limit and command delay."""
        return cls(params.force_limit, watchdog_timeout, ramp_time,
                   delay_samples=params.command_delay_samples,
                   max_slew=params.drive['max_slew_rate'] * params.control_period, **options)

    def reset(self, now: float) -> None:
        """Forget the command (the robot was reset); the drives stay as they are."""
        self.held = (0.0, 0.0)
        self._heartbeat = False       # a command was applied: the watchdog may trip
        self._applied = None          # (counter, force) of the last command applied
        self.last_counter = -1
        self.last_valid_time = now
        self.watchdog_active = False
        self._ramp_start_force = (0.0, 0.0)
        self._ramp_start_time = None if self.enabled and not self.trip else now
        self._line = collections.deque([(0.0, 0.0)] * (int(self.delay_samples) - 1))

    def refuse_malformed(self) -> None:
        """Count bytes the receiver could not read as a command."""
        self.counts.rejected_malformed += 1

    def offer(self, counter: int, force, newest_published: int, now: float) -> str:
        """Validate a command answering state ``counter``; '' if accepted, else the reason."""
        if len(force) != 2:
            self.counts.rejected_length += 1
            return f'force must have 2 entries, got {len(force)}'
        f0, f1 = float(force[0]), float(force[1])
        if not (math.isfinite(f0) and math.isfinite(f1)):
            self.counts.rejected_non_finite += 1
            return self._trip(f'non-finite force ({f0!r}, {f1!r})', now)
        lim = self.force_limit
        if max(abs(f0), abs(f1)) > IMPLAUSIBLE * lim:
            self.counts.rejected_implausible += 1
            return self._trip(f'force ({f0:g}, {f1:g}) N beyond {IMPLAUSIBLE:g} x the '
                              f'{lim:g} N limit', now)
        if counter > newest_published:
            self.counts.rejected_future += 1
            return f'counter {counter} answers no published state (newest {newest_published})'
        if counter <= self.last_counter or counter < newest_published - self.max_age:
            self.counts.rejected_stale += 1
            return f'stale counter {counter} (last accepted {self.last_counter})'
        if self._applied is not None and self.enabled and not self.trip:
            step = max(abs(f0 - self._applied[1][0]), abs(f1 - self._applied[1][1]))
            if step > self.max_slew * (counter - self._applied[0]) + 1e-9:
                self.counts.rejected_slew += 1
                return self._trip(f'force ({f0:g}, {f1:g}) N changed by {step:g} N in '
                                  f'{counter - self._applied[0]} sample(s), beyond the drive\'s '
                                  f'{self.max_slew:g} N per sample', now)
        self.last_counter = counter
        if not self.enabled or self.trip:
            self.counts.not_applied += 1
            return ''
        self._applied = (counter, (f0, f1))
        self.held = (max(-lim, min(lim, f0)), max(-lim, min(lim, f1)))
        self._heartbeat = True
        self.last_valid_time = now
        self.counts.accepted += 1
        self.watchdog_active = False
        self._ramp_start_time = None
        return ''

    def _trip(self, reason: str, now: float) -> str:
        """Latch a trip (the first reason stays) and ramp the held force to zero from ``now``;
        returns the refusal."""
        if not self.trip:
            self.trip = reason
            if self._ramp_start_time is None:
                self._ramp_start_time = now
                self._ramp_start_force = self.held
        return f'{reason}: drives tripped'

    @property
    def fault(self) -> str:
        """The latched trip as the robot's fault ('' while none is latched)."""
        return f'drives tripped: {self.trip}' if self.trip else ''

    def acknowledge(self, now: float) -> str:
        """Clear a trip (the operator's acknowledge): the drives go on at zero force and the
        next valid command is applied. Returns the reason cleared ('' if none was latched)."""
        reason, self.trip = self.trip, ''
        if reason and self.enabled:
            self.held = (0.0, 0.0)
            self._heartbeat = False
            self._applied = None
            self.last_valid_time = now
            self.watchdog_active = False
            self._ramp_start_time = None
        return reason

    def disable(self, now: float) -> None:
        """Drives off from ``now``: the held force ramps to zero over ``ramp_time``."""
        if self.enabled:
            self.enabled = False
            self._heartbeat = False
            self._ramp_start_time = now
            self._ramp_start_force = self.held

    def enable(self, now: float) -> None:
        """Drives on from ``now`` at zero force; the next valid command is applied (the
        watchdog counts from now)."""
        if not self.enabled:
            self.enabled = True
            if self.trip:                 # stays at zero until acknowledged
                return
            self.held = (0.0, 0.0)
            self._applied = None
            self.last_valid_time = now
            self.watchdog_active = False
            self._ramp_start_time = None

    def force_for_step(self, now: float) -> tuple[float, float]:
        """Force to apply over the step starting at ``now``: the held command (or watchdog
        ramp, or the ramp to zero of disabled drives) latched now, out of the delay line.
        Call it once per sampling instant."""
        force = self._latched(now)
        if not self._line:
            return force
        self._line.append(force)
        return self._line.popleft()

    def _latched(self, now: float) -> tuple[float, float]:
        if self.enabled and not self.trip \
                and now - self.last_valid_time <= self.watchdog_timeout + 1e-12:
            return self.held
        if self._ramp_start_time is None:
            self.watchdog_active = True
            self._ramp_start_time = now
            self._ramp_start_force = self.held
        a = 1.0 - (now - self._ramp_start_time) / self.ramp_time if self.ramp_time > 0 else 0.0
        a = max(0.0, a)
        self.held = (self._ramp_start_force[0] * a, self._ramp_start_force[1] * a)
        if a == 0.0 and self.watchdog_active and self._heartbeat and not self.trip:
            self._trip(f'drive watchdog: no valid command for '
                       f'{1e3 * (now - self.last_valid_time):.0f} ms', now)
        return self.held
