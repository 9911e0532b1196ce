"""How a goal stops the robot: a cancel ends its references, a path tolerance violation
streams a stop from the sleds' measured state, a cancelled goal returns once the sleds rest
(the trajectory node's methods, ROS-free: its publisher and robot state stood in by a
namespace)."""
import types

import numpy as np
import pytest

from lambda_control.controller import NO_GOAL
from lambda_control.paths import PHASE_STOP
from lambda_controller import trajectory_node
from lambda_controller.trajectory_node import (
    REST_MARGIN,
    REST_SPEED,
    REST_WINDOW,
    STOP_LEAD,
    TrajectoryNode,
)
from lambda_dynamics.parameters import default_parameters
from lambda_msgs.msg import RobotState

PARAMS = default_parameters()
STOP_TIME = 0.5


def node(reduced, truth=None):
    """The node's view: chunks published into ``view.chunks`` as (goal id, times, phase, q,
    qd); ``truth``: the newest ground truth (None: none)."""
    chunks = []
    view = types.SimpleNamespace(
        params=PARAMS, reduced=reduced, v={'stop_time': STOP_TIME}, goal_counter=4,
        chunks=chunks, last_state=truth, last_state_wall=0.0, state=lambda m: m,
        fresh=lambda _wall: True, get_logger=lambda: types.SimpleNamespace(info=print))
    view.publish_chunk = lambda goal_id, times, phase, q, qd, *_: chunks.append(
        (goal_id, np.asarray(times, dtype=float), list(phase), np.asarray(q), np.asarray(qd)))
    view._end_references = lambda *a: TrajectoryNode._end_references(view, *a)
    return view


@pytest.mark.parametrize('into', [1.7003, -0.2])
def test_a_cancel_ends_the_references_with_one_chunk_of_no_goal(reduced, line, into):
    """One sample of NO_GOAL: the path's at or before the cancel (``into`` s into the
    horizon), stamped with its time; before the horizon, its first sample at the cancel."""
    view, t_start = node(reduced), 100.0
    t_end = TrajectoryNode._end_references(view, 4, line, t_start, t_start + into)
    [(goal, times, phase, q, qd)] = view.chunks
    assert goal == NO_GOAL and phase == [PHASE_STOP] and list(times) == [t_end]
    k = max(0, int(np.floor(into * 1000 + 1e-6)))
    assert t_end == (t_start + line.t[k] if into > 0 else t_start + into)
    np.testing.assert_array_equal(q[0], line.q_i[k])
    np.testing.assert_array_equal(qd[0], line.qd_i[k])


def test_a_path_tolerance_stop_starts_from_the_measured_sleds(reduced, line):
    """The stop after a path tolerance violation: under a new goal id, on the path's sample
    grid from STOP_LEAD s after now, from the measured sled position and velocity (the arms at
    rest) to rest in stop_time, whole, first a chunk of 20 samples."""
    truth = RobotState(sled_position=[0.01, 0.36], sled_velocity=[0.2, -0.1])
    truth.header.stamp.sec = 101
    view, t_start, now = node(reduced, truth), 100.0, 101.0004
    TrajectoryNode._stop_from_robot(view, 4, line, t_start, now)
    goals = {c[0] for c in view.chunks}
    assert goals == {5} and view.goal_counter == 5                # a new goal, not NO_GOAL
    times = np.concatenate([c[1] for c in view.chunks])
    q = np.concatenate([c[3] for c in view.chunks])
    qd = np.concatenate([c[4] for c in view.chunks])
    assert len(view.chunks[0][1]) == 20 and all(len(c[1]) <= 100 for c in view.chunks)
    assert all(p == PHASE_STOP for c in view.chunks for p in c[2])
    assert now + STOP_LEAD <= times[0] < now + STOP_LEAD + 0.001
    np.testing.assert_allclose(np.diff(times), 0.001)
    assert (times[0] - t_start) / 0.001 == pytest.approx(round((times[0] - t_start) / 0.001))
    np.testing.assert_allclose(q[0, :2], truth.sled_position)
    np.testing.assert_allclose(qd[0, :2], truth.sled_velocity)
    assert times[-1] - times[0] == pytest.approx(STOP_TIME)
    assert np.abs(qd[-1]).max() < 1e-12 and np.abs(q[:, 2:]).max() == 0.0


def waiting(reduced, speeds, monkeypatch):
    """The view of a cancelled goal waiting for rest: the ground truth's (stamp s, sled speed
    m/s) in turn from ``speeds``, one per poll (the last repeated); ``view.polled``: those
    read."""
    view = node(reduced)
    feed = iter(speeds)
    view.polled = [speeds[0]]
    view.sled_speed = lambda: view.polled.append(next(feed, view.polled[-1])) or view.polled[-1]
    view.current = lambda: (view.polled[-1][0], 0.0, 0.0)
    monkeypatch.setattr(trajectory_node.time, 'sleep', lambda _s: None)
    return view


def test_a_cancelled_goal_returns_once_the_sleds_rest(reduced, monkeypatch):
    # the 100 Hz monitor: in motion, then slower than REST_SPEED from 0.3 s on
    speeds = [(0.01 * i, 0.2 if i < 30 else 0.5 * REST_SPEED) for i in range(200)]
    view = waiting(reduced, speeds, monkeypatch)
    assert TrajectoryNode._wait_for_rest(view, 0.0) == 'cancelled: brought to rest'
    assert view.polled[-1][0] == pytest.approx(0.3 + REST_WINDOW)


def test_a_cancelled_goal_returns_at_the_latest_after_stop_time_and_the_margin(reduced,
                                                                               monkeypatch):
    speeds = [(0.01 * i, 0.02) for i in range(300)]          # the arm's vibration goes on
    view = waiting(reduced, speeds, monkeypatch)
    message = TrajectoryNode._wait_for_rest(view, 0.0)
    assert message.startswith('cancelled: brought to rest (the sleds still move at 20.0 mm/s')
    assert f'{STOP_TIME + REST_MARGIN:.1f} s after' in message
