"""The robot's side of the control period, one engine for every deployment: the in-process loop
(lambda_control.control_loop, which the offline closed loop runs too) and the simulator node's
two clocks (lambda_robot_sim) call it, so sample numbering, robot time, the force's delay line
and the plant's stop are written once.

Period k: sample k, at robot time t_k, is read; the force over [t_k, t_(k+1)] comes from the
supervisor's delay line (the command answering k - d, held or ramped by its watchdog); the plant
is integrated over the period with that force; the next sample is k + 1. A ``PlantFault`` (the
solver failed, a sled left the rail travel) stops the plant: no more integration, zero force,
the reason latched until a reset.

When the loop falls silent (a hang, a dead thread), the drives go on by their own clock, as real
drives do: ``coast`` integrates period by period with the supervisor's force (the held command,
its watchdog ramp, zero and the latched trip), and the loop numbers the coasted state as its
next sample when it comes back (``ahead``: periods integrated past the newest sample).
"""
from __future__ import annotations

import dataclasses

from .driver import PlantFault, RobotDriver, RobotSample
from .supervisor import CommandSupervisor

ZERO_FORCE = (0.0, 0.0)


class RobotPeriod:
    """The periods of one robot: ``driver`` (RobotDriver), ``supervisor`` (its command's delay
    line, saturation and watchdog), ``period`` (s).

    Not thread-safe: the threads that step it, coast it or offer commands to its supervisor
    hold one lock of theirs around each call.
    """

    def __init__(self, driver: RobotDriver, supervisor: CommandSupervisor, period: float):
        self.driver = driver
        self.supervisor = supervisor
        self.period = period
        self.counter = 0          # k: the number of the newest sample
        self.ticks = 0            # its robot time in periods (> counter after overruns)
        self.fault = ''           # why the plant stopped ('' while it runs)
        self.ahead = 0            # periods integrated past the newest sample (a coast)
        self.latched = None       # the force taken for the period from robot time ``now``
        self.coasted = 0          # periods the drives coasted by themselves, since the start

    @property
    def time(self) -> float:
        """t_k (s): robot time of the newest sample."""
        return self.ticks * self.period

    @property
    def now(self) -> float:
        """Robot time (s) the plant has reached: t_k, or later while the drives coast."""
        return (self.ticks + self.ahead) * self.period

    @property
    def robot_fault(self) -> str:
        """The plant's stop or the drives' latched trip ('' if neither)."""
        return self.fault or self.supervisor.fault

    def force(self) -> tuple:
        """The force (N, per sled) over the period from ``now`` ([t_k, t_(k+1)]): the
        supervisor's delay line (one call per sampling instant)."""
        self.latched = self.supervisor.force_for_step(self.now)
        return self.latched

    def sample(self) -> RobotSample:
        """The newest true sample; with zero applied force once the plant stopped."""
        sample = self.driver.sample()
        return dataclasses.replace(sample, applied_force=ZERO_FORCE) if self.fault else sample

    def integrate(self, force, periods: int = 1) -> tuple:
        """Integrate ``periods`` periods from t_k with ``force`` held (the next sample's state;
        ``next_sample`` numbers it). Returns the force applied: ``force``, or zero once the
        plant stopped (this call's ``PlantFault`` latched in ``fault``)."""
        if not self.fault:
            try:
                self.driver.step(force, periods * self.period)
            except PlantFault as error:
                self.fault = str(error)
        return ZERO_FORCE if self.fault else tuple(force)

    def next_sample(self, periods: int = 1) -> None:
        """The integrated state becomes sample k + 1, ``periods`` periods after t_k."""
        self.counter += 1
        self.ticks += periods
        self.ahead, self.latched = 0, None

    def coast(self, ticks: int) -> int:
        """The drives' own periods while their loop is silent: integrate period by period up to
        robot time ``ticks`` periods, each with the supervisor's force at its start (the force
        already taken for the first, if the loop took it). The state stays unnumbered
        (``ahead``) until the loop reads it. Returns the periods coasted."""
        n = 0
        while self.ticks + self.ahead < ticks:
            force = self.latched if self.latched is not None else self.force()
            self.integrate(force)
            self.ahead, self.latched = self.ahead + 1, None
            n += 1
        self.coasted += n
        return n

    def take_coast(self) -> int:
        """Before a period begins from the newest sample (no force taken yet): the periods
        the drives coasted since it become its own time, as if the loop had read it late.
        Returns those periods (0 if none)."""
        n = self.ahead if self.latched is None else 0
        self.ticks += n
        self.ahead -= n
        return n

    def reset(self, sled_position=None) -> RobotSample:
        """The robot at rest at home (or at ``sled_position``, m), sample 0 at time 0, the plant's
        stop and the supervisor's delay line cleared (a drive trip stays: only its acknowledge
        clears it). ValueError, with nothing changed, if the robot cannot rest there."""
        sample = self.driver.reset(sled_position)
        self.counter = self.ticks = self.ahead = 0
        self.latched = None
        self.fault = ''
        self.supervisor.reset(0.0)
        return sample
