"""The controller's messages filled from lambda_control's results: one implementation for the
controller node and the in-process control loop node."""
from __future__ import annotations

import math

from lambda_control.controller import Controller, Decision, ReferenceResult
from lambda_msgs.msg import ControllerStatus, ReferenceChunk, StateEstimate


def fill_estimate(m: StateEstimate, counter: int, stamp, estimate) -> StateEstimate:
    m.header.stamp = stamp
    m.counter = counter
    m.q = estimate.q.tolist()
    m.qd = estimate.qd.tolist()
    m.variance = estimate.variance.tolist()
    m.nis, m.nis_mean = float(estimate.nis), float(estimate.nis_mean)
    m.measurements, m.rejected = estimate.measurements, estimate.rejected
    m.failed_gauges = list(estimate.failed_gauges)
    m.ready, m.healthy, m.reason = estimate.ready, estimate.healthy, estimate.reason
    return m


def fill_status(st: ControllerStatus, counter: int, stamp, decision: Decision, estimate,
                tip: list, stop_reason: str, compute_time: float) -> ControllerStatus:
    """``tip``: the tip the estimate implies (Controller.estimated_tip); compute_time in s."""
    st.header.stamp = stamp
    st.state_counter = counter
    st.mode = int(decision.mode)
    st.stop_reason = stop_reason
    st.tip_estimate = tip
    tip_d, ref = decision.tip_desired, decision.ref
    st.tip_error = math.hypot(tip[0] - tip_d[0], tip[1] - tip_d[1]) \
        if tip_d is not None else 0.0
    st.coordinate_error = (estimate.q - ref.q).tolist() if ref is not None else []
    st.force = list(decision.force) if decision.force is not None else [0.0, 0.0]
    st.force_ff = ref.force_ff.tolist() if ref is not None else [0.0, 0.0]
    st.saturated = decision.saturated
    st.fallback_reason = decision.fallback_reason
    st.compute_time = compute_time
    return st


def stale_status(control_law: str, estimator: str, mode: int, stamp) -> ControllerStatus:
    """The status of a controller whose measurement stream went stale: no estimate, so no
    tip (NaN: a reader must not take the message's default zeros for a position)."""
    st = ControllerStatus(control_law=control_law, estimator=estimator, mode=mode,
                          stop_reason='measurement stream stale',
                          tip_estimate=[math.nan, math.nan])
    st.header.stamp = stamp
    return st


def offer_chunk(controller: Controller, msg: ReferenceChunk, t0: float) -> ReferenceResult:
    """Hand a reference chunk stamped t0 (s) to ``controller``; a chunk whose declared shape
    does not match is rejected whole."""
    N = len(msg.time_offset)
    if msg.n_coordinates != controller.n or len(msg.phase) != N:
        return ReferenceResult.REJECTED
    return controller.offer_reference(msg.goal_id, t0, msg.time_offset, msg.q, msg.qd, msg.qdd,
                                      msg.force_ff, msg.tip_position)
