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
