"""The controller's decisions for one sample, ROS-free: reference buffering, track or hold,
the tare's PD hold, the stop on an unhealthy estimator, the managed controller's activation.

One implementation for the controller node (samples over topics) and the in-process control
loop (``lambda_control.control_loop``): both hand it each estimate with the sample's time and
get the command (or none) and the mode to report.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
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
    """Sleds decelerating from position q0, velocity v0 and acceleration a0 (m, m/s, m/s^2;
    [s1, s2]) at time t0 to rest at t0 + duration T: v = v0 (1 - sigma(tau)) + a0 Tf h1(tau_f),
    tau = (t - t0) / T, with the paths' C^4 blend sigma; the path's acceleration fades out over
    Tf = ``fade`` (FADE_TIME, at most T; tau_f = (t - t0) / Tf) by h1 (``_fade_rate``: h1(0) = 0,
    h1'(0) = 1, zero with its first two derivatives at 1), so the desired acceleration goes on
    from the path's, without a step, and the stop costs a0 Tf^2 / 10 of extra way. ``elastic``
    (e, e', e''), the reduced model's elastic reference where the stop starts, goes to the
    arms at rest: e (1 - sigma(tau)), its rates fading over Tf; ``force_ff`` (2,) N, the
    feedforward there, as 1 - sigma(tau_f): the command has no step where the path's
    references end (``reference_at``). Closed form: it costs nothing to plan in the loop."""

    t0: float
    q0: np.ndarray
    v0: np.ndarray
    duration: float
    a0: np.ndarray = field(default_factory=lambda: np.zeros(2))
    elastic: tuple = ()
    force_ff: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @property
    def fade(self) -> float:
        """s over which the path's acceleration, elastic rates and feedforward fade out."""
        return min(FADE_TIME, self.duration)

    @classmethod
    def within(cls, travel: tuple, t0: float, q0, v0, duration: float,
               margin: float = STOP_MARGIN, a0=(0.0, 0.0), elastic: tuple = (),
               force_ff=(0.0, 0.0)) -> SledStop:
        """The stop lasting ``duration`` s, or shorter where that is needed for both sleds to
        come to rest ``margin`` m inside the rail's ``travel`` (lo, hi) (the way is v0 T / 2 +
        a0 Tf^2 / 10, each part monotone on the way), but not shorter than MIN_STOP_TIME."""
        q0, v0, a0 = (np.asarray(x, dtype=float) for x in (q0, v0, a0))
        lo, hi = travel
        duration = float(duration)
        for q, v, a in zip(q0, v0, a0):
            # towards each end: the largest T with  max(0, v) T / 2 + max(0, a) Tf^2 / 10 <= room
            for room, sign in ((hi - margin - q, 1.0), (q - lo - margin, -1.0)):
                way = max(sign * v, 0.0) / 2.0
                room = max(room - max(sign * a, 0.0) * FADE_DISTANCE * FADE_TIME ** 2, 0.0)
                if way > 0.0:
                    duration = min(duration, room / way)
        return cls(t0, q0, v0, max(duration, MIN_STOP_TIME), a0,
                   tuple(np.asarray(x, dtype=float) for x in elastic),
                   np.asarray(force_ff, dtype=float))

    @classmethod
    def from_reference(cls, travel: tuple, t0: float, ref: Reference, duration: float
                       ) -> SledStop:
        """The stop from the reference sample ``ref`` (the path's desired state at t0)."""
        return cls.within(travel, t0, ref.q[:2], ref.qd[:2], duration, a0=ref.qdd[:2],
                          elastic=(ref.q[2:], ref.qd[2:], ref.qdd[2:]),
                          force_ff=ref.force_ff)

    def _times(self, t: float) -> tuple[float, float]:
        """(tau, tau_f) at time t, each clamped to [0, 1]."""
        return (min(max((t - self.t0) / self.duration, 0.0), 1.0),
                min(max((t - self.t0) / self.fade, 0.0), 1.0))

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sled position, velocity, acceleration at time t (rest after the end)."""
        T, Tf = self.duration, self.fade
        tau, tau_f = self._times(t)
        tau_ = np.array([tau])
        h, dh, H = _fade_rate(tau_f)
        q = self.q0 + self.v0 * T * (tau - blend_integral(tau_)[0]) + self.a0 * Tf * Tf * H
        qd = self.v0 * (1.0 - blend(tau_)[0]) + self.a0 * Tf * h
        qdd = -self.v0 * blend(tau_, 1)[0] / T + self.a0 * dh
        return q, qd, qdd

    def reference_at(self, t: float, n: int) -> Reference:
        """The whole reference at time t, n reduced coordinates: the sleds' ``at``, the elastic
        reference and the feedforward faded out (zero and at rest after the end)."""
        q, qd, qdd = (np.zeros(n) for _ in range(3))
        q[:2], qd[:2], qdd[:2] = self.at(t)
        T, Tf = self.duration, self.fade
        tau, tau_f = self._times(t)
        s = [float(blend(np.array([tau]), k)[0]) for k in range(3)]
        if len(self.elastic):
            e, ed, edd = self.elastic
            h1, dh1, _ = _fade_rate(tau_f)
            h2, dh2, ddh2 = _fade_acceleration(tau_f)
            ddh1 = _fade_rate_curvature(tau_f)
            q[2:] = e * (1.0 - s[0]) + ed * Tf * h1 + edd * Tf * Tf * h2
            qd[2:] = -e * s[1] / T + ed * dh1 + edd * Tf * dh2
            qdd[2:] = -e * s[2] / (T * T) + ed * ddh1 / Tf + edd * ddh2
        fading = 1.0 - float(blend(np.array([tau_f]))[0])
        return Reference(q=q, qd=qd, qdd=qdd, force_ff=self.force_ff * fading)


# s over which a stop fades the path's acceleration (and its elastic rates and feedforward)
# out: the command's change where the references end spread over it (a peak of the
# full-speed eight, 25 m/s^2, about 3 N per sample, at 6 mm of extra way)
FADE_TIME = 0.05
FADE_DISTANCE = 0.1      # integral of h1 over [0, 1]: the way an initial a0 adds, x a0 Tf^2


def _fade_rate(tau: float) -> tuple[float, float, float]:
    """(h1, h1', integral of h1 from 0) at tau in [0, 1]: h1 = tau (1 - tau)^3 (1 + 3 tau) =
    tau - 6 tau^3 + 8 tau^4 - 3 tau^5, the fade of an initial rate (h1(0) = h1''(0) = 0,
    h1'(0) = 1; h1, h1', h1'' zero at 1)."""
    t2 = tau * tau
    return (tau - 6.0 * t2 * tau + 8.0 * t2 * t2 - 3.0 * t2 * t2 * tau,
            1.0 - 18.0 * t2 + 32.0 * t2 * tau - 15.0 * t2 * t2,
            0.5 * t2 - 1.5 * t2 * t2 + 1.6 * t2 * t2 * tau - 0.5 * t2 * t2 * t2)


def _fade_rate_curvature(tau: float) -> float:
    """h1''(tau) = -36 tau + 96 tau^2 - 60 tau^3."""
    return -36.0 * tau + 96.0 * tau * tau - 60.0 * tau ** 3


def _fade_acceleration(tau: float) -> tuple[float, float, float]:
    """(h2, h2', h2'') at tau in [0, 1]: h2 = tau^2 (1 - tau)^3 / 2, the fade of an initial
    second derivative (h2(0) = h2'(0) = 0, h2''(0) = 1; h2, h2', h2'' zero at 1)."""
    t2 = tau * tau
    return (0.5 * (t2 - 3.0 * t2 * tau + 3.0 * t2 * t2 - t2 * t2 * tau),
            0.5 * (2.0 * tau - 9.0 * t2 + 12.0 * t2 * tau - 5.0 * t2 * t2),
            1.0 - 9.0 * tau + 18.0 * t2 - 10.0 * t2 * tau)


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
            self.stop = SledStop.from_reference(self.reduced.params.travel, self.last_time,
                                                ref, duration)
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
            self.stop = SledStop.from_reference(self.reduced.params.travel, self.last_time,
                                                ref, self.stop_time)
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
            ref, tip_d = self.stop.reference_at(t, self.n), None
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
            self.stop = SledStop.from_reference(self.reduced.params.travel, t0, ref,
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
        elastic coordinates at 0 and no feedforward: the hold and the stop on the encoders."""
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
