"""The smooth stop: starts where the robot was, ends at rest, keeps its force budget."""
import numpy as np
import pytest

from lambda_control.paths import PHASE_STOP
from lambda_control.stop import plan_stop, stop_profile


def moving_state(reduced):
    q0 = reduced.home()[0][reduced.independent]
    v0 = np.array([0.5, 0.3, 0.0])          # sleds at 0.5 and 0.3 m/s, arm undeformed
    return q0, v0


def test_stop_starts_from_the_state_and_ends_at_rest(reduced):
    q0, v0 = moving_state(reduced)
    dt, T = 0.001, 0.5
    stop = stop_profile(reduced, q0, v0, T, dt, settle=0.5)
    assert len(stop) == 1000 and np.all(stop.phase == PHASE_STOP)
    assert stop.t[0] == pytest.approx(dt) and stop.t[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(stop.qd_i[0, :2], v0[:2], rtol=1e-3)     # no jump in speed
    after = stop.t >= T
    assert np.abs(stop.qd_i[after, :2]).max() < 1e-12                    # sleds at rest
    # they travelled v0 T (1 - int_0^1 sigma) = v0 T / 2 for this symmetric blend
    np.testing.assert_allclose(stop.q_i[-1, :2] - q0[:2], v0[:2] * T / 2, rtol=1e-2)
    assert np.all(np.isfinite(stop.force)) and stop.meta['duration_s'] == T


@pytest.mark.slow
def test_plan_stop_lengthens_the_stop_until_the_force_fits(reduced):
    q0, v0 = moving_state(reduced)
    short = stop_profile(reduced, q0, v0, 0.1, 0.001)
    budget = 0.5 * np.abs(short.force).max()
    planned = plan_stop(reduced, q0, v0, 0.1, 0.001, budget)
    assert planned.meta['duration_s'] > 0.1
    assert np.abs(planned.force).max() <= budget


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


def test_references_that_end_in_motion_end_in_a_stop_not_a_jump_to_hold(reduced, line):
    """A trajectory that stops streaming mid-path (its node killed, interrupted): the sleds'
    reference goes on from the last desired state and decelerates to rest within stop_time
    (SledStop), instead of the hold snapping to where the sleds were; a path's own end, at
    rest, is held at once."""
    from lambda_control import assembly
    from lambda_control.control_loop import trajectory_chunks
    from lambda_control.controller import Mode
    from lambda_control.estimation.estimate import Estimate
    from lambda_control.settings import load_controller_config
    from lambda_dynamics.parameters import default_parameters
    built = assembly.build(default_parameters(), 'pd', 'oracle', load_controller_config(),
                           reduced=reduced)
    ctl, dt = built.controller, reduced.params.control_period

    def decide(k):
        """The decision at sample k, with the robot exactly on the line's reference."""
        i = min(max(k, 0), len(line) - 1)
        est = Estimate(k * dt, line.q_i[i], line.qd_i[i], np.zeros(6), 0.0, 0.0, 0, 0, (),
                       True, True, '', line.q_i[i, :2])
        return ctl.decide(k * dt, est)
    cut = len(line) // 2                          # mid-path: the sleds move
    for chunk in trajectory_chunks('g', 0.0, line)[:cut // 20]:
        ctl.offer_reference(chunk.goal_id, chunk.t0, chunk.time_offset, chunk.q, chunk.qd,
                            chunk.qdd, chunk.force_ff, chunk.tip)
    end = cut // 20 * 20 - 1                      # the last sample streamed
    decisions = [decide(k) for k in range(end + 1 + round(ctl.stop_time / dt) + 50)]
    assert decisions[end].mode == Mode.TRACK and decisions[end + 2].mode == Mode.HOLD
    v_last = decisions[end].ref.qd[:2]
    assert np.abs(v_last).max() > 0.01              # m/s: it was moving
    after = decisions[end + 2].ref
    np.testing.assert_allclose(after.qd[:2], v_last, rtol=0.05)   # no jump in speed
    rest = [d.ref for d in decisions[end + 1 + round(ctl.stop_time / dt) + 1:]]
    assert all(np.abs(r.qd[:2]).max() < 1e-12 for r in rest)       # at rest, held
    assert all(np.allclose(r.q[:2], rest[0].q[:2]) for r in rest)
    # it went on along the path's direction: v T / 2 beyond the last desired position
    np.testing.assert_allclose(rest[0].q[:2] - decisions[end].ref.q[:2],
                               v_last * ctl.stop_time / 2, rtol=0.05, atol=1e-4)
