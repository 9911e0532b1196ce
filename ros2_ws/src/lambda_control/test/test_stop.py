"""The controller's stops of the sleds (SledStop, closed form): inside the rail, from the last
desired state where references end in motion, and where a cancel ends them."""
import numpy as np
import pytest

from lambda_control.controller import NO_GOAL, Mode, ReferenceResult
from lambda_control.paths import blend


def test_a_sled_stop_near_the_rails_end_is_shortened_to_end_inside_it():
    from lambda_control.controller import MIN_STOP_TIME, STOP_MARGIN, SledStop
    travel = (-0.5, 0.7)
    far = SledStop.within(travel, 0.0, [0.0, 0.35], [0.1, 0.2], 0.5)
    assert far.duration == 0.5                       # room enough: the stop asked for
    near = SledStop.within(travel, 2.0, [0.0, 0.66], [-0.05, 0.19], 0.5)
    q_end, qd_end, _ = near.at(2.0 + near.duration)
    assert near.duration < 0.5 and np.abs(qd_end).max() < 1e-12
    assert q_end[1] == pytest.approx(0.7 - STOP_MARGIN)          # at rest at the margin
    left = SledStop.within(travel, 0.0, [-0.499, 0.0], [-0.3, 0.0], 0.5)
    assert left.duration == MIN_STOP_TIME            # no room: the shortest stop


def pd_controller(reduced):
    """The pd law's controller on the oracle, and the control period (s)."""
    from lambda_control import assembly
    from lambda_control.settings import load_controller_config
    from lambda_dynamics.parameters import default_parameters
    built = assembly.build(default_parameters(), 'pd', 'oracle', load_controller_config(),
                           reduced=reduced)
    return built.controller, reduced.params.control_period


def decide_on(ctl, traj, dt, k):
    """The decision at sample k (time k dt), with the robot exactly on ``traj``'s reference."""
    from lambda_control.estimation.estimate import Estimate
    i = min(max(k, 0), len(traj) - 1)
    est = Estimate(k * dt, traj.q_i[i], traj.qd_i[i], np.zeros(6), 0.0, 0.0, 0, 0, (),
                   True, True, '', traj.q_i[i, :2])
    return ctl.decide(k * dt, est)


def offer(ctl, chunk):
    return ctl.offer_reference(chunk.goal_id, chunk.t0, chunk.time_offset, chunk.q, chunk.qd,
                               chunk.qdd, chunk.force_ff, chunk.tip)


def test_references_that_end_in_motion_end_in_a_stop_not_a_jump_to_hold(reduced, line):
    """A trajectory that stops streaming mid-path (its node killed, interrupted): the sleds'
    reference goes on from the last desired state and decelerates to rest within stop_time
    (SledStop), instead of the hold snapping to where the sleds were; a path's own end, at
    rest, is held at once."""
    from lambda_control.control_loop import trajectory_chunks
    ctl, dt = pd_controller(reduced)
    cut = len(line) // 2                          # mid-path: the sleds move
    for chunk in trajectory_chunks('g', 0.0, line)[:cut // 20]:
        offer(ctl, chunk)
    end = cut // 20 * 20 - 1                      # the last sample streamed
    decisions = [decide_on(ctl, line, dt, k)
                 for k in range(end + 1 + round(ctl.stop_time / dt) + 50)]
    assert decisions[end].mode == Mode.TRACK and decisions[end + 2].mode == Mode.HOLD
    v_last = decisions[end].ref.qd[:2]
    assert np.abs(v_last).max() > 0.01              # m/s: it was moving
    after = decisions[end + 2].ref
    np.testing.assert_allclose(after.qd[:2], v_last, rtol=0.05)   # no jump in speed
    # and none in position: the first stop sample is one period on from the last desired
    np.testing.assert_allclose(decisions[end + 1].ref.q[:2],
                               decisions[end].ref.q[:2] + v_last * dt, atol=1e-7)
    rest = [d.ref for d in decisions[end + 1 + round(ctl.stop_time / dt) + 1:]]
    assert all(np.abs(r.qd[:2]).max() < 1e-12 for r in rest)       # at rest, held
    assert all(np.allclose(r.q[:2], rest[0].q[:2]) for r in rest)
    # it went on along the path's direction: v T / 2 beyond the last desired position
    np.testing.assert_allclose(rest[0].q[:2] - decisions[end].ref.q[:2],
                               v_last * ctl.stop_time / 2, rtol=0.05, atol=1e-4)


@pytest.mark.parametrize('arrives', ['before', 'after'])
def test_a_chunk_of_no_goal_ends_the_references_at_its_time_never_late(reduced, line,
                                                                       arrives):
    """A cancel: the whole line streamed ahead, then a chunk of NO_GOAL stamped at the cancel
    (the path's sample there) that reaches the controller before or 30 samples after that
    instant. The references end at it all the same: what was buffered beyond is dropped (not
    tracked), the chunk is accepted, not counted late, and the sleds stop from the desired
    state at the end (or where the controller had got to) without a jump in the desired
    speed; a chunk of a new goal afterwards is buffered as usual."""
    from lambda_control.control_loop import PostedReference, trajectory_chunks
    ctl, dt = pd_controller(reduced)
    for chunk in trajectory_chunks('g', 0.0, line):
        assert offer(ctl, chunk) == ReferenceResult.ACCEPTED
    cut = len(line) // 2
    end = PostedReference(NO_GOAL, cut * dt, [0.0], line.q_i[cut], line.qd_i[cut],
                          line.qdd_i[cut], line.force[cut], line.tip[cut])
    # malformed: refused, and nothing dropped
    assert ctl.offer_reference(NO_GOAL, end.t0, [0.0], end.q[:-1], end.qd, end.qdd,
                               end.force_ff, end.tip) == ReferenceResult.REJECTED
    offered_at = cut - 10 if arrives == 'before' else cut + 30
    decisions = [decide_on(ctl, line, dt, k) for k in range(offered_at + 1)]
    assert offer(ctl, end) == ReferenceResult.ACCEPTED              # never LATE
    decisions += [decide_on(ctl, line, dt, k)
                  for k in range(offered_at + 1, offered_at + round(ctl.stop_time / dt) + 50)]
    last_tracked = cut if arrives == 'before' else offered_at
    assert all(d.mode == Mode.TRACK for d in decisions[:last_tracked + 1])
    assert all(d.mode == Mode.HOLD for d in decisions[last_tracked + 1:])
    v = np.array([d.ref.qd[:2] for d in decisions])
    assert np.abs(v[last_tracked]).max() > 0.01                      # m/s: it was moving
    # the desired speed goes on: across the end no change larger than the line's own per
    # sample, and then the stop's blend (its steepest deceleration)
    own = np.abs(np.diff(line.qd_i[:, :2], axis=0)).max()
    assert np.abs(v[last_tracked + 1] - v[last_tracked]).max() <= own
    steepest = np.abs(blend(np.linspace(0.0, 1.0, 1001), 1)).max()
    braking = np.abs(v[last_tracked]).max() * steepest * dt / ctl.stop_time
    assert np.abs(np.diff(v, axis=0)).max() <= max(own, 1.001 * braking)
    assert np.abs(v[last_tracked + 1 + round(ctl.stop_time / dt):]).max() < 1e-12   # at rest
    # a new goal's chunk starts a new buffer
    nxt = trajectory_chunks('h', (offered_at + 1000) * dt, line)[0]
    assert offer(ctl, nxt) == ReferenceResult.ACCEPTED and ctl.refs.times[0] == nxt.t0
