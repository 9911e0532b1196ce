"""The controller's stops of the sleds (SledStop, closed form): inside the rail, from the last
desired state where references end in motion, and where a cancel ends them."""
import numpy as np
import pytest

from lambda_control.controller import (
    FADE_DISTANCE,
    FADE_TIME,
    NO_GOAL,
    Mode,
    ReferenceResult,
)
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
    # and none in position: the first stop sample is one period on from the last desired,
    # at its speed and acceleration (the stop goes on with the path's acceleration)
    a_last = decisions[end].ref.qdd[:2]
    np.testing.assert_allclose(decisions[end + 1].ref.q[:2],
                               decisions[end].ref.q[:2] + v_last * dt + a_last * dt * dt / 2,
                               atol=1e-9)
    rest = [d.ref for d in decisions[end + 1 + round(ctl.stop_time / dt) + 1:]]
    assert all(np.abs(r.qd[:2]).max() < 1e-12 for r in rest)       # at rest, held
    assert all(np.allclose(r.q[:2], rest[0].q[:2]) for r in rest)
    # it went on along the path's direction: v T / 2 + a Tf^2 / 10 beyond the last desired
    # position (the blend of the speed, the fade of the acceleration)
    np.testing.assert_allclose(rest[0].q[:2] - decisions[end].ref.q[:2],
                               v_last * ctl.stop_time / 2
                               + a_last * FADE_TIME ** 2 * FADE_DISTANCE, rtol=0.01, atol=1e-5)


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
    # sample, and then the stop's (its steepest deceleration of the speed, plus the path's
    # acceleration where it ended, which it fades out: at most as steep as at the start)
    own = np.abs(np.diff(line.qd_i[:, :2], axis=0)).max()
    assert np.abs(v[last_tracked + 1] - v[last_tracked]).max() <= own
    steepest = np.abs(blend(np.linspace(0.0, 1.0, 1001), 1)).max()
    a_end = np.abs(decisions[last_tracked].ref.qdd[:2])
    braking = (np.abs(v[last_tracked]) * steepest / ctl.stop_time + a_end).max() * dt
    assert np.abs(np.diff(v, axis=0)).max() <= max(own, 1.001 * braking)
    assert np.abs(v[last_tracked + 1 + round(ctl.stop_time / dt):]).max() < 1e-12   # at rest
    # a new goal's chunk starts a new buffer
    nxt = trajectory_chunks('h', (offered_at + 1000) * dt, line)[0]
    assert offer(ctl, nxt) == ReferenceResult.ACCEPTED and ctl.refs.times[0] == nxt.t0


@pytest.mark.parametrize('law', ['r-nlc', 'nlc-lqr', 'pd', 'ff'])
def test_a_stop_where_the_path_accelerates_hardest_goes_on_without_a_command_step(
        reduced, trajectories, law):
    """A deactivation at the full-speed eight's largest sled acceleration (25 m/s^2), the
    robot on the reference: the stop goes on from the path's acceleration, elastic reference
    and feedforward (SledStop.from_reference), so the first command of the stop differs from
    the last of the path by no more than the path's own largest change per sample (it stepped
    by 55-70 N when the stop started at zero acceleration, the arms' reference at rest and no
    feedforward); and the stop still ends at rest within stop_time."""
    from lambda_control import assembly
    from lambda_control.control_loop import trajectory_chunks
    from lambda_control.paths import PHASE_MOTION
    from lambda_control.settings import load_controller_config
    eight = trajectories['eight']
    ctl = assembly.build(reduced.params, law, 'oracle', load_controller_config(),
                         reduced=reduced).controller
    dt = reduced.params.control_period
    for chunk in trajectory_chunks('g', 0.0, eight):
        offer(ctl, chunk)
    motion = np.flatnonzero(eight.phase == PHASE_MOTION)
    hardest = int(motion[np.argmax(np.abs(eight.qdd_i[motion, :2]).max(axis=1))])
    assert np.abs(eight.qdd_i[hardest, :2]).max() > 20.0
    forces = np.array([decide_on(ctl, eight, dt, k).force for k in range(hardest + 1)])
    own = np.abs(np.diff(forces[motion[0]:], axis=0)).max()
    ctl.deactivate(ctl.stop_time)
    first = decide_on(ctl, eight, dt, hardest + 1)
    assert first.mode == Mode.INACTIVE
    assert np.abs(np.array(first.force) - forces[-1]).max() <= own
    stop = ctl.stop
    q_end, qd_end, qdd_end = stop.at(stop.t0 + stop.duration)
    assert stop.duration == ctl.stop_time and np.abs(qd_end).max() < 1e-12
    assert np.abs(qdd_end).max() < 1e-9
    rest = stop.reference_at(stop.t0 + stop.duration, reduced.n_independent)
    assert np.abs(rest.q[2:]).max() < 1e-12 and np.abs(rest.force_ff).max() < 1e-12


def test_a_stop_s_reference_is_continuous_and_consistent():
    """The stop from a state with speed, acceleration, an elastic reference and a feedforward:
    at t0 it is that state, its velocities and accelerations are the derivatives of its
    positions and velocities (finite differences), and at the end everything is at rest."""
    from lambda_control.controller import SledStop
    stop = SledStop.within((-0.5, 0.7), 1.0, [0.1, 0.4], [0.2, -0.1], 0.5, a0=[-8.0, 3.0],
                           elastic=([0.004], [0.05], [-2.0]), force_ff=[12.0, -4.0])
    ref0 = stop.reference_at(1.0, 3)
    np.testing.assert_allclose(ref0.q, [0.1, 0.4, 0.004], atol=1e-15)
    np.testing.assert_allclose(ref0.qd, [0.2, -0.1, 0.05], atol=1e-15)
    np.testing.assert_allclose(ref0.qdd, [-8.0, 3.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(ref0.force_ff, [12.0, -4.0], atol=1e-15)
    h = 1e-6
    for t in np.linspace(1.0 + h, 1.5 - h, 37):
        a, b = stop.reference_at(t - h, 3), stop.reference_at(t + h, 3)
        ref = stop.reference_at(t, 3)
        np.testing.assert_allclose((b.q - a.q) / (2 * h), ref.qd, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose((b.qd - a.qd) / (2 * h), ref.qdd, rtol=1e-5, atol=1e-5)
    end = stop.reference_at(1.5, 3)
    assert np.abs(end.qd).max() < 1e-12 and np.abs(end.qdd).max() < 1e-9
    assert end.q[2] == 0.0 and np.abs(end.force_ff).max() == 0.0
    # the way: v0 T / 2 of the speed's blend and a0 Tf^2 / 10 of the acceleration's fade
    np.testing.assert_allclose(end.q[:2] - [0.1, 0.4], np.array([0.2, -0.1]) * 0.25
                               + np.array([-8.0, 3.0]) * FADE_TIME ** 2 / 10, atol=1e-12)
