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
