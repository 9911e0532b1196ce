"""What a goal is refused for before anything moves (the trajectory node's ``_plan``, ROS-free:
the node's state stood in by a namespace)."""
import types

import pytest

from lambda_control.paths import GoalTolerances, load_path_config
from lambda_controller.trajectory_node import TrajectoryNode
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters
from lambda_msgs.action import FollowPath

PARAMS = default_parameters()


@pytest.fixture(scope='module')
def view():
    reduced = LambdaModel(PARAMS, 'reduced')
    home = reduced.tip_position(reduced.home()[0])
    return types.SimpleNamespace(
        params=PARAMS, reduced=reduced, home_tip=home, path_config=load_path_config(),
        v={'feedforward': 'rigid', 'cache_dir': '', 'start_tolerance': 0.005},
        current=lambda: (0.0, float(home[0]), float(home[1])))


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
