"""The controller's decisions for one sample, ROS-free: reference buffering, track or hold,
the tare's PD hold, the stop on an unhealthy estimator, the managed controller's activation.

One implementation for the controller node (samples over topics) and the in-process control
loop (``lambda_control.control_loop``): both hand it each estimate with the sample's time and
get the command (or none) and the mode to report.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from lambda_dynamics.model import LambdaModel

from .control_laws import ControlLaw, Reference
from .paths import blend, blend_integral
from .reference import ReferenceBuffer


class Mode(IntEnum):
    """The controller's mode (the values of lambda_msgs/ControllerStatus MODE_*)."""

    HOLD = 0          # no active reference: the sled positions held
    TRACK = 1         # following references
    STOPPED = 2       # an unhealthy estimator: a controlled stop on the encoders to rest, then
                      # no commands (stale measurements: none at all)
    CALIBRATE = 3     # the observer's gauge tare at rest: a PD hold on the encoders
    INACTIVE = 4      # managed controller inactive: no commands before its first activation;
                      # after a deactivation a smooth stop, then the hold


@dataclass
class Decision:
    """What the controller does for one sample.

    force: command [F1, F2] in N, or None (no command: the robot's watchdog takes over);
    ref / tip_desired: the reference used (None in STOPPED; tip_desired None in hold);
    stopped_now: True only for the sample that stopped the controller (log it once).
    """

    mode: Mode
    force: tuple | None
    ref: Reference | None
    tip_desired: np.ndarray | None
    saturated: bool = False
    fallback_reason: str = ''
    stopped_now: bool = False


class ReferenceResult(IntEnum):
    ACCEPTED = 0
    REJECTED = 1      # malformed, non-finite, not newer than the buffer, or too far ahead
    LATE = 2          # accepted, but its first sample is older than the newest state
    INACTIVE = 3      # refused: the controller is inactive
    OUT_OF_TRAVEL = 4   # refused: a sled position outside the rail's travel (reference_error)


STOP_MARGIN = 0.002     # m inside the rail's travel a stop brings the sleds to rest
MIN_STOP_TIME = 0.05    # s: the shortest stop (its deceleration grows as 1 / duration)
ENCODER_STOP_HOLD = 0.2   # s an estimator's failure holds the sleds at rest before no command
MOVING_SPEED = 1e-4       # m/s: a desired sled speed above it is motion that needs a stop
NO_GOAL = 0               # a chunk of no goal (ReferenceChunk goal_id 0) ends the references


@dataclass(frozen=True)
class SledStop:
    """Sleds decelerating from position q0 and velocity v0 (m, m/s; [s1, s2]) at time t0 to
    rest at t0 + duration with the paths' C^4 blend: v = v0 (1 - sigma(tau)), tau = (t - t0) /
    duration; closed form, so it costs nothing to plan in the loop."""

    t0: float
    q0: np.ndarray
    v0: np.ndarray
    duration: float

    @classmethod
    def within(cls, travel: tuple, t0: float, q0, v0, duration: float,
               margin: float = STOP_MARGIN) -> SledStop:
        """The stop lasting ``duration`` s, or shorter where that is needed for both sleds to
        come to rest ``margin`` m inside the rail's ``travel`` (lo, hi) (the blend covers
        v0 duration / 2), but not shorter than MIN_STOP_TIME."""
        q0, v0 = np.asarray(q0, dtype=float), np.asarray(v0, dtype=float)
        lo, hi = travel
        for q, v in zip(q0, v0):
            room = (hi - q if v > 0 else q - lo) - margin
            if v != 0:
                duration = min(duration, 2.0 * max(room, 0.0) / abs(v))
        return cls(t0, q0, v0, max(duration, MIN_STOP_TIME))

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sled position, velocity, acceleration at time t (rest after the end)."""
        tau = np.array([min(max((t - self.t0) / self.duration, 0.0), 1.0)])
        q = self.q0 + self.v0 * self.duration * (tau[0] - blend_integral(tau)[0])
        qd = self.v0 * (1.0 - blend(tau)[0])
        qdd = -self.v0 * blend(tau, 1)[0] / self.duration
        return q, qd, qdd


class Controller:
    """Decisions of one control law on a stream of estimates.

    lead: s the feedforward terms are taken ahead (the middle of the period a command acts
    over); max_reference_ahead: s a chunk may start after the buffered ones; active: whether
    it commands from the start (a managed controller starts inactive: ``activate``).
    """

    def __init__(self, law: ControlLaw, reduced: LambdaModel, lead: float,
                 max_reference_ahead: float = 30.0, active: bool = True,
                 stop_time: float = 0.5):
        self.law = law
        self.reduced = reduced
        self.lead = lead
        self.max_ahead = max_reference_ahead
        self.n = reduced.n_independent
        self.refs = ReferenceBuffer(self.n)
        self.goal_id: str | None = None
        self.hold: np.ndarray | None = None      # sled positions held while not tracking
        self.stop_reason = ''                   # latched STOPPED (no commands) and why
        self.halt_reason = ''                   # latched controlled stop (``halt``) and why
        self.last_time = -math.inf               # s: stamp of the newest sample decided on
        self.active = active
        self.commanding = active                 # inactive after a deactivation: still holds
        self.stop: SledStop | None = None        # the smooth stop of a deactivation
        self._last_ref: Reference | None = None
        self._last_ref_time = -math.inf          # s: the sample ``_last_ref`` was decided on
        self._beta = None                        # loop angles of the last tip estimate
        self.reference_error = ''                # why the last chunk out of travel was refused
        self.refused_goal: str | None = None     # the goal whose reference left the travel
        self.stop_time = stop_time               # s of a stop (a refused goal, a failure)
        self.encoder_stop: SledStop | None = None  # the stop of a failed estimator
        self._tracked = False                    # the last sample decided on tracked
        self._healthy = None                     # the newest healthy estimate
        self._encoders_before = (-math.inf, [0.0, 0.0])   # (s, m) for the stop's velocity

    def activate(self) -> None:
        """Command from the next sample on: hold, or track the references that arrive; the
        acknowledge of a controlled stop (``halt``)."""
        self.active = self.commanding = True
        self.halt_reason = ''

    def halt(self, reason: str, duration: float) -> None:
        """A controlled stop the controller latches (e.g. the loop missing its deadlines): as
        ``deactivate`` (references refused, the sleds brought to rest in ``duration`` s from
        the desired state, then held), with ``reason`` reported until ``activate``."""
        if not self.halt_reason:
            self.halt_reason = reason
        self.deactivate(duration)

    @property
    def reason(self) -> str:
        """Why the controller does not track: its latched stop or halt ('' if neither)."""
        return self.stop_reason or self.halt_reason

    def deactivate(self, duration: float) -> None:
        """Refuse references from now on; when it commands, bring the sleds from the desired
        state of the newest sample to rest in ``duration`` s (``SledStop``), then hold them
        (a deactivated controller never lets go of a moving robot)."""
        if not self.active:
            return
        self.active = False
        ref = self._last_ref
        if self.commanding and ref is not None and math.isfinite(self.last_time):
            self.stop = SledStop.within(self.reduced.params.travel, self.last_time, ref.q[:2],
                                        ref.qd[:2], duration)
        self.refs.clear()
        self.goal_id = None

    def _refuse_goal(self, goal_id: str, reason: str) -> None:
        """A goal whose reference leaves the rail: the rest of it is refused too, what is
        buffered of it dropped, and the sleds brought to rest from the desired state in
        ``stop_time`` s, or sooner where the rail's end needs it (``SledStop.within``, as a
        deactivation does; the controller stays active and holds them there)."""
        self.reference_error = reason
        self.refused_goal = goal_id
        ref = self._last_ref
        if self.commanding and self.refs and ref is not None and math.isfinite(self.last_time):
            self.stop = SledStop.within(self.reduced.params.travel, self.last_time, ref.q[:2],
                                        ref.qd[:2], self.stop_time)
        self.refs.clear()
        self.goal_id = None

    def reset(self) -> None:
        """The robot was reset: forget the hold, the references and a stop."""
        self.hold = None
        self.refs.clear()
        self.goal_id = None
        self.stop_reason = ''
        self.last_time = -math.inf
        self.stop = None
        self._last_ref = None
        self._last_ref_time = -math.inf
        self.refused_goal = None
        self.encoder_stop = self._healthy = None
        self._tracked = False

    def release_hold(self) -> None:
        """The next sample takes a new hold position (after a pause in the stream)."""
        self.hold = None

    def offer_reference(self, goal_id: str, t0: float, time_offset, q, qd, qdd, force_ff,
                        tip) -> ReferenceResult:
        """A chunk of N reference samples at t0 + time_offset (s): q, qd, qdd flat (N * n_i,),
        force_ff and tip flat (N * 2,). A new goal id replaces what is buffered. A chunk of
        NO_GOAL ends the references at t0 (``_end_references``)."""
        if not self.active:
            return ReferenceResult.INACTIVE
        N = len(time_offset)
        ok = (N > 0 and len(q) == len(qd) == len(qdd) == N * self.n
              and len(force_ff) == len(tip) == 2 * N and math.isfinite(t0))
        if ok and goal_id == NO_GOAL:
            return self._end_references(t0, time_offset, q, qd, qdd, force_ff, tip)
        newest = self.refs.end_time if goal_id == self.goal_id else -math.inf
        if ok and newest > -math.inf and t0 > newest + self.max_ahead:
            ok = False
        if ok and goal_id == self.refused_goal:
            return ReferenceResult.OUT_OF_TRAVEL          # the rest of a refused goal
        if ok:
            # the edge's own check: a reference past the rail's end would drive a sled into
            # its limit switch, one past the workspace would stretch the arms into their
            # singular pose (the trajectory node refuses such paths; a controller cannot rely
            # on every sender doing so). Non-finite values are the buffer's to refuse.
            sleds = np.asarray(q, dtype=float).reshape(N, self.n)[:, :2]
            outside = self.reduced.params.outside_workspace(sleds) \
                if np.all(np.isfinite(sleds)) else ''
            if outside:
                self._refuse_goal(goal_id, f'reference of goal {goal_id}: {outside}')
                return ReferenceResult.OUT_OF_TRAVEL
        if ok and goal_id != self.goal_id:
            self.refs.clear()
            self.goal_id = goal_id
        if ok:
            ok = self.refs.extend(t0 + np.asarray(time_offset, dtype=float), q, qd, qdd,
                                  force_ff, tip)
        if not ok:
            return ReferenceResult.REJECTED
        return ReferenceResult.LATE if t0 < self.last_time else ReferenceResult.ACCEPTED

    def _end_references(self, t0: float, time_offset, q, qd, qdd, force_ff, tip
                        ) -> ReferenceResult:
        """A well-formed chunk of NO_GOAL (a cancel): the samples buffered after t0 are
        dropped, its own are not buffered, so the goal's references end at t0 whenever the
        chunk arrives, before or after that instant (a chunk sent to end them is never late);
        where they end in motion the sleds stop from the last desired state
        (``_stop_where_references_end``). The next chunk of any goal starts a new buffer."""
        check = ReferenceBuffer(self.n, capacity=len(time_offset))
        if not check.extend(t0 + np.asarray(time_offset, dtype=float), q, qd, qdd, force_ff,
                            tip):
            return ReferenceResult.REJECTED
        keep = bisect.bisect_right(self.refs.times, t0)
        del self.refs.times[keep:], self.refs.rows[keep:]
        self.goal_id = NO_GOAL
        return ReferenceResult.ACCEPTED

    def decide(self, t: float, estimate) -> Decision:
        """The command for the sample at time t (s) from its estimate (an observer's or the
        oracle's ``Estimate``)."""
        self.last_time = t
        if not estimate.healthy or self.stop_reason:   # stays stopped until a reset
            first = not self.stop_reason
            if first:
                self.stop_reason = f'estimator unhealthy: {estimate.reason}'
                self.hold = None
                self.encoder_stop = self._plan_encoder_stop(t, estimate)
            force, ref = self._stop_on_encoders(t, estimate)
            return Decision(Mode.STOPPED, force, ref, None, stopped_now=first)
        self._healthy = estimate
        if not self.commanding:
            return Decision(Mode.INACTIVE, None, None, None)
        q, qd = estimate.q, estimate.qd
        tracking = self.active and estimate.ready and self.refs.covers(t)
        if self._tracked and not tracking and self.stop is None:
            self._stop_where_references_end(t)
        self._tracked = tracking
        if tracking:
            ref, tip_d = self.refs.at(t, self.lead)
            self.hold = self.stop = None     # (references back after a gap: the path again)
        elif self.stop is not None and estimate.ready:
            ref, tip_d = self._sled_reference(*self.stop.at(t)), None
            self.hold = None
            if t >= self.stop.t0 + self.stop.duration:      # at rest: hold there
                self.hold, self.stop = ref.q[:2].copy(), None
        else:
            if self.hold is None:       # entering hold: keep the sleds where they are
                self.hold = np.array(q[:2])
            ref, tip_d = self._sled_reference(self.hold), None
        if not estimate.ready:    # the tare: the elastic state is not known yet
            force = self.law.safe_command(q.tolist(), qd.tolist(), ref.q.tolist(),
                                          ref.qd.tolist())
            return Decision(Mode.CALIBRATE if self.active else Mode.INACTIVE, tuple(force),
                            ref, None)
        self._last_ref, self._last_ref_time = ref, t
        out = self.law.compute(q, qd, ref, estimate.d_hat)     # the sleds' disturbance too
        mode = Mode.INACTIVE if not self.active else Mode.TRACK if tracking else Mode.HOLD
        return Decision(mode, tuple(out.force), ref, tip_d, out.saturated, out.fallback_reason)

    def _stop_where_references_end(self, t: float) -> None:
        """References that end with the sleds in motion (a cancel, a trajectory node that died
        or was stopped mid-path, a stream that fell behind): a stop from the last desired state
        to rest within ``stop_time`` s and the rail, then the hold there. The stop starts at
        the sample that state was desired for when that is the sample before (the reference at
        t goes on from it instead of lagging one period behind), else at t. A path's own end
        is at rest: the hold at once."""
        ref = self._last_ref
        if ref is not None and float(np.max(np.abs(ref.qd[:2]))) > MOVING_SPEED:
            previous = t - self._last_ref_time <= 1.5 * self.reduced.params.control_period
            t0 = self._last_ref_time if previous else t
            self.stop = SledStop.within(self.reduced.params.travel, t0, ref.q[:2], ref.qd[:2],
                                        self.stop_time)

    def _plan_encoder_stop(self, t: float, estimate) -> SledStop | None:
        """The controlled stop of an estimator that failed at time t: from the desired state of
        the last sample decided on (or from the last healthy estimate's sleds) to rest within
        ``stop_time`` s and the rail. None where nothing commands or nothing is known."""
        last = self._healthy
        if not self.commanding or last is None:
            return None
        ref = self._last_ref
        q0, v0 = (ref.q[:2], ref.qd[:2]) if ref is not None else (last.q[:2], last.qd[:2])
        if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(v0))):
            return None
        read = last.encoders if len(last.encoders) == 2 else last.q[:2]
        self._encoders_before = (last.time, [float(v) for v in read])
        return SledStop.within(self.reduced.params.travel, t, q0, v0, self.stop_time)

    def _stop_on_encoders(self, t: float, estimate) -> tuple:
        """(force, reference) of the encoder-only law (the sleds' PD, ``safe_command``) on
        the stop to rest, with the sled velocities from the encoders' differences; (None, None)
        (no command: the drives' watchdog takes over) once at rest for ENCODER_STOP_HOLD s,
        without a stop, or when the encoders give no finite reading."""
        stop = self.encoder_stop
        enc = estimate.encoders
        if stop is None or len(enc) != 2 or t > stop.t0 + stop.duration + ENCODER_STOP_HOLD:
            return None, None
        enc = [float(enc[0]), float(enc[1])]
        t_before, enc_before = self._encoders_before
        if not (all(map(math.isfinite, enc)) and t > t_before) \
                or self.reduced.params.outside_travel(np.array([enc])):
            return None, None          # encoders that read nothing a stop could act on
        velocity = [(a - b) / (t - t_before) for a, b in zip(enc, enc_before)]
        self._encoders_before = (t, enc)
        ref = self._sled_reference(*stop.at(t))
        return self.law.safe_command(enc, velocity, ref.q.tolist(), ref.qd.tolist()), ref

    def _sled_reference(self, s, sd=None, sdd=None) -> Reference:
        """A reference of the sleds alone (position, velocity, acceleration; None: 0) with the
        elastic coordinates at 0 and no feedforward: the hold and the smooth stop."""
        def full(x):
            out = np.zeros(self.n)
            if x is not None:
                out[:2] = x
            return out
        return Reference(q=full(s), qd=full(sd), qdd=full(sdd), force_ff=np.zeros(2))

    def estimated_tip(self, estimate) -> list[float]:
        """Tip position (m) the estimate implies through the reduced model ([nan, nan] where
        the loop does not close). Positions only: the status needs no velocities, and the
        loop's process computes this beside the loop."""
        m = self.reduced
        try:
            beta = m.solve_dependent(estimate.q[:2], self._beta)
        except (ValueError, np.linalg.LinAlgError):
            return [math.nan, math.nan]
        self._beta = beta
        q = np.empty(m.n)
        q[m.independent] = estimate.q
        q[2:4] = beta
        return m.tip_position(q).tolist()
