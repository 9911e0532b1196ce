"""What a goal is refused for before anything moves (the trajectory node's ``_plan``, ROS-free:
the node's state stood in by a namespace)."""
import math
import threading
import time
import types

import pytest
from builtin_interfaces.msg import Time

from lambda_common.messages.controller import stale_status
from lambda_control.paths import GoalTolerances, load_path_config
from lambda_controller.trajectory_node import TrajectoryNode
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters
from lambda_msgs.action import FollowPath
from lambda_msgs.msg import ControllerStatus, RobotState

PARAMS = default_parameters()


@pytest.fixture(scope='module')
def view():
    reduced = LambdaModel(PARAMS, 'reduced')
    home = reduced.tip_position(reduced.home()[0])
    return types.SimpleNamespace(
        params=PARAMS, reduced=reduced, home_tip=home, path_config=load_path_config(),
        v={'feedforward': 'rigid', 'cache_dir': '', 'start_tolerance': 0.005},
        current_after=lambda wall: (0.0, float(home[0]), float(home[1])))


def goal(name, **fields):
    overrides = fields.pop('overrides', {})
    return FollowPath.Goal(path_name=name, parameter_names=list(overrides),
                           parameter_values=[float(v) for v in overrides.values()], **fields)


def test_a_path_inside_the_rail_is_planned_with_its_tolerances(view):
    path, traj, tolerances = TrajectoryNode._plan(view, goal('line', path_tolerance_mm=20.0))
    assert path.name == 'line' and len(traj) > 1
    assert tolerances == GoalTolerances(0.02, view.path_config['tolerances']['goal'])


def test_a_path_that_leaves_the_rail_is_refused(view):
    # 0.5 m along +x from home (sleds at 0 and 0.35 m): sled 2 would pass the rail's 0.7 m end
    refused = TrajectoryNode._plan(view, goal('line', overrides={'length': 0.5,
                                                                 'direction_deg': 0.0}))
    assert isinstance(refused, str)
    assert refused.startswith("refused: path 'line' infeasible at sample")
    assert f'sled 2 leaves the rail travel [{PARAMS.travel[0]}, {PARAMS.travel[1]}] m' in refused


def test_a_goal_with_a_non_finite_tolerance_is_refused(view):
    refused = TrajectoryNode._plan(view, goal('eight', goal_tolerance_mm=float('nan')))
    assert refused == ('refused: goal_tolerance_mm must be finite (0: the path\'s default, '
                       'negative: not checked), got nan')


def live_view(state=None, state_age=0.0, status=None):
    """The node's view of the robot for ``current``: the newest ground truth ``state`` received
    ``state_age`` s ago, the newest controller ``status`` just now (None: none)."""
    now = time.monotonic()
    view = types.SimpleNamespace(
        v={'state_timeout': 2.0}, last_state=state, last_state_wall=now - state_age,
        last_status_wall=now if status is not None else 0.0, status=lambda: status,
        state=lambda m: m)
    view.fresh = lambda wall: TrajectoryNode.fresh(view, wall)
    view.current = lambda: TrajectoryNode.current(view)
    return view


def test_a_stale_controller_status_gives_no_tip(view):
    """A controller whose measurement stream went stale has no estimate: its status is alive
    but no position of the tip (its message's default zeros were once taken for one, and a
    goal was refused for a tip 700 mm from the path's start): a goal is refused for a tip
    nobody knows, naming why."""
    status = stale_status('r-nlc', 'ekf', ControllerStatus.MODE_STOPPED, Time())
    assert not any(map(math.isfinite, status.tip_estimate))
    now = TrajectoryNode.current(live_view(status=status))
    assert now is not None and not any(map(math.isfinite, now[1:]))
    unknown = types.SimpleNamespace(**{**vars(view), 'current_after': lambda wall: now})
    refused = TrajectoryNode._plan(unknown, goal('line'))
    assert refused.startswith('refused: where the tip is, is not known')


def test_a_plan_judges_the_robot_by_a_sample_newer_than_itself():
    """A plan that took longer than state_timeout (a loaded machine) leaves the newest sample
    older than the timeout; the robot is judged by the next one to arrive, not refused."""
    old, new = RobotState(), RobotState()
    old.tip_position.x, new.tip_position.x = 0.1, 0.2
    view = live_view(state=old, state_age=3.0)
    assert TrajectoryNode.current(view) is None            # what the check saw before

    def arrive():
        time.sleep(0.2)
        view.last_state, view.last_state_wall = new, time.monotonic()
    threading.Thread(target=arrive).start()
    now = TrajectoryNode.current_after(view, time.monotonic())
    assert now is not None and now[1] == 0.2


def test_a_robot_that_publishes_nothing_is_refused_after_the_timeout():
    view = live_view(state=RobotState(), state_age=3.0)
    view.v['state_timeout'] = 0.1
    started = time.monotonic()
    assert TrajectoryNode.current_after(view, started) is None
    assert time.monotonic() - started >= 0.1
