"""When a running goal aborts because nobody controls the robot (the trajectory node's
``nobody_controls``, ROS-free: the node's state stood in by a namespace)."""
import time
import types

import pytest

from lambda_controller import trajectory_node
from lambda_controller.trajectory_node import STOPPED_GRACE, TrajectoryNode
from lambda_msgs.msg import ControllerStatus

TIMEOUT = 2.0


def node(mode=None, age=0.0):
    """The node's view: the newest status in ``mode`` (None: none arrived), ``age`` s old."""
    status = None if mode is None else ControllerStatus(mode=mode, stop_reason='why')
    view = types.SimpleNamespace(v={'state_timeout': TIMEOUT}, stopped_since=None,
                                 last_status_wall=time.monotonic() - age,
                                 status=lambda: status)
    view.fresh = lambda wall: time.monotonic() - wall <= TIMEOUT
    return view


def test_a_goal_goes_on_while_the_controller_holds_or_tracks():
    for mode in (ControllerStatus.MODE_HOLD, ControllerStatus.MODE_TRACK):
        assert TrajectoryNode.nobody_controls(node(mode)) == ''


@pytest.mark.parametrize('mode, age, words', [
    (None, 0.0, 'no controller status for 2.0 s'),
    (ControllerStatus.MODE_TRACK, TIMEOUT + 0.5, 'no controller status'),      # a dead one
    (ControllerStatus.MODE_INACTIVE, 0.0, 'deactivated (it stops the sleds smoothly and '
                                          'holds them): why'),
    (ControllerStatus.MODE_CALIBRATE, 0.0, 'the controller restarted'),
])
def test_a_goal_aborts_when_nobody_controls_the_robot(mode, age, words):
    assert words in TrajectoryNode.nobody_controls(node(mode, age))


def test_a_stop_aborts_the_goal_once_it_lasts_longer_than_a_stall(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(trajectory_node.time, 'monotonic', lambda: now[0])
    view = node(ControllerStatus.MODE_STOPPED)
    view.last_status_wall = now[0]
    assert TrajectoryNode.nobody_controls(view) == ''           # a stall, so far
    now[0] += STOPPED_GRACE / 2
    view.last_status_wall = now[0]
    assert TrajectoryNode.nobody_controls(view) == ''
    now[0] += STOPPED_GRACE
    view.last_status_wall = now[0]
    assert 'stopped commanding' in TrajectoryNode.nobody_controls(view)
    assert TrajectoryNode.nobody_controls(view).endswith(': why')
    # a controller that recovered within the grace starts the count again
    held = node(ControllerStatus.MODE_HOLD)
    held.stopped_since = now[0] - 10.0
    assert TrajectoryNode.nobody_controls(held) == '' and held.stopped_since is None


def test_a_stopped_controller_still_tells_the_robot_time():
    """Without ground truth the goal follows the robot by the controller's status; a status that
    says STOPPED is still a live stream (a stale measurement it recovers from), so the goal is
    not lost at once: ``nobody_controls`` ends it after STOPPED_GRACE if the stop lasts."""
    status = ControllerStatus(mode=ControllerStatus.MODE_STOPPED, tip_estimate=[0.1, -0.2])
    status.header.stamp.sec = 12
    view = node(ControllerStatus.MODE_STOPPED)
    view.last_state, view.last_state_wall, view.status = None, 0.0, lambda: status
    assert TrajectoryNode.current(view) == (12.0, 0.1, -0.2)
    view.last_status_wall = time.monotonic() - TIMEOUT - 0.5         # a dead controller
    assert TrajectoryNode.current(view) is None


def ground_truth_view(publishers: int, matched: int, age: float | None):
    """The node with ``publishers`` ground-truth publishers in the graph, ``matched`` of them
    matched by its reader, the newest sample ``age`` s old (None: none arrived)."""
    view = node()
    view.count_publishers = lambda topic: publishers
    view.state_sub = types.SimpleNamespace(get_publisher_count=lambda: matched)
    view.last_state = None if age is None else b'sample'
    view.last_state_wall = time.monotonic() - (age or 0.0)
    return view


@pytest.mark.parametrize('publishers, matched, age, heard', [
    (0, 0, None, True),                 # a robot without ground truth (the hardware)
    (1, 1, 0.01, True),
    (1, 0, None, False),                # in the graph, the reader not matched yet
    (1, 1, None, False),                # matched, nothing arrived yet
    (1, 1, TIMEOUT + 0.5, False),       # the stream stopped
    (2, 1, 0.01, False),                # a second publisher not matched yet
])
def test_a_goal_starts_once_the_ground_truth_is_heard(publishers, matched, age, heard):
    view = ground_truth_view(publishers, matched, age)
    assert TrajectoryNode.ground_truth_heard(view) is heard


def test_when_both_streams_are_lost_the_goal_names_the_controller_too():
    """A killed controller whose robot's stream stalled meanwhile (a writer's send held up by
    the dead reader): the reason says both, not only the state stream."""
    view = node(ControllerStatus.MODE_TRACK, age=TIMEOUT + 0.5)
    view.nobody_controls = lambda: TrajectoryNode.nobody_controls(view)
    reason = TrajectoryNode.streams_lost(view)
    assert reason.startswith('state stream lost: no robot state for 2.0 s; ')
    assert 'no controller status for 2.0 s: the controller died' in reason
