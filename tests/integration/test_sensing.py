"""The controller works from the robot's sensors: it subscribes to /lambda/sensors and never to
the ground truth (rclpy graph API), the oracle is an explicit option, and the closed loop
follows a path with the ground truth not published at all (lockstep, one process)."""
import numpy as np
import pytest
import rclpy
from rclpy.action import ActionClient

from lambda_common.topics import (
    FOLLOW_PATH_ACTION,
    GROUND_TRUTH_MONITOR_TOPIC,
    GROUND_TRUTH_TOPIC,
    SENSOR_TOPIC,
)
from lambda_control.inversion import stable_inversion
from lambda_control.paths import make_path
from lambda_controller.controller_node import ControllerNode
from lambda_controller.trajectory_node import TrajectoryNode
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters
from lambda_msgs.action import FollowPath
from lambda_msgs.msg import ControllerStatus
from lambda_robot_sim.simulator_node import SimulatorNode
from ros_helpers import make_node, ros_context, spinning, wait_for
from stack import FORCE_LIMIT

GROUND_TRUTH = {GROUND_TRUTH_TOPIC, GROUND_TRUTH_MONITOR_TOPIC}


def subscribed_topics(graph, node_name: str) -> set:
    return {name for name, _ in graph.get_subscriber_names_and_types_by_node(node_name, '/')}


@pytest.mark.parametrize('estimator', ['ekf', 'oracle'])
def test_the_controller_subscribes_to_sensors_not_to_ground_truth(estimator):
    with ros_context() as ctx:
        ctl = make_node(ControllerNode, ctx, estimator=estimator, gc_mode='default')
        graph = rclpy.create_node('graph_probe', context=ctx)
        try:
            assert wait_for(lambda: 'controller' in graph.get_node_names(), 20)
            assert wait_for(lambda: subscribed_topics(graph, 'controller'), 20)
            topics = subscribed_topics(graph, 'controller')
            if estimator == 'ekf':
                assert SENSOR_TOPIC in topics and not topics & GROUND_TRUTH
            else:                       # the labelled research option: the true state
                assert GROUND_TRUTH_TOPIC in topics and SENSOR_TOPIC not in topics
        finally:
            graph.destroy_node()
            ctl.destroy_node()


@pytest.mark.slow
def test_closed_loop_without_ground_truth(tmp_path):
    """The simulator publishes only sensors (as a real robot): the controller tares, holds,
    follows the line and the goal succeeds, without tracking metrics (no ground truth). The
    true motion, read from the simulator object in this process, followed the path."""
    with ros_context() as ctx:
        sim = make_node(SimulatorNode, ctx, clock_mode='lockstep', gc_mode='default',
                        lockstep_timeout=1.0, plant_model='ffrf', publish_ground_truth=False)
        ctl = make_node(ControllerNode, ctx, use_sim_time=True, gc_mode='default',
                        state_timeout=2.0)
        trj = make_node(TrajectoryNode, ctx, use_sim_time=True, cache_dir=str(tmp_path),
                        gc_mode='default', state_timeout=5.0)
        client_node = rclpy.create_node('test_client', context=ctx)
        client = ActionClient(client_node, FollowPath, FOLLOW_PATH_ACTION)
        modes, truth = [], []
        client_node.create_subscription(
            ControllerStatus, '/lambda/controller_status', lambda m: modes.append(m.mode), 100)
        step = sim.robot.step

        def recorded_step(force, period):         # the true state, seen only by this test
            sample = step(force, period)
            truth.append((sample.time, *sample.tip, *sample.applied_force))
            return sample
        sim.robot.step = recorded_step
        with spinning(ctx, sim, ctl, trj, client_node):
            assert client.wait_for_server(timeout_sec=20)
            assert client_node.count_publishers(GROUND_TRUTH_TOPIC) == 0
            assert client_node.count_publishers(GROUND_TRUTH_MONITOR_TOPIC) == 0
            goal = client.send_goal_async(FollowPath.Goal(path_name='line'))
            assert wait_for(goal.done, 60) and goal.result().accepted
            result = goal.result().get_result_async()
            assert wait_for(result.done, 600), 'the goal did not finish'
            res = result.result().result
    assert res.success and 'no ground truth' in res.message, res.message
    assert np.isnan(res.rms_error_mm)
    # the controller calibrated first, then held, then tracked
    first = {mode: modes.index(mode) for mode in set(modes)}
    assert first[ControllerStatus.MODE_CALIBRATE] < first[ControllerStatus.MODE_HOLD] \
        < first[ControllerStatus.MODE_TRACK]
    assert ControllerStatus.MODE_STOPPED not in modes
    # the true tip went from the path's start to its end, forces within the limit
    p = default_parameters()
    reduced = LambdaModel(p, 'reduced')
    traj = stable_inversion(reduced, make_path('line', reduced.tip_position(reduced.home()[0]),
                                               sample_rate=p.control_rate))
    data = np.array(truth)
    assert np.all(np.isfinite(data))
    assert np.abs(data[:, 3:5]).max() <= FORCE_LIMIT
    assert np.hypot(*(data[-1, 1:3] - traj.tip[-1])) < 5e-4          # m
    moved = np.hypot(*(traj.tip[-1] - traj.tip[0]))
    assert np.hypot(*(data[:, 1:3] - traj.tip[0]).T).max() > 0.9 * moved
