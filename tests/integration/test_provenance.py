"""A recording says how the run was made: the controller's law, estimator and gains as it runs
them (again once a gain is set at runtime) and the trajectory node's resolved paths file, as
latched JSON that the recorder takes with its default topics."""
import json

import pytest
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from lambda_common.topics import CONTROLLER_PARAMETERS_TOPIC, PATH_PARAMETERS_TOPIC
from lambda_control.paths import load_path_config
from lambda_control_loop.control_loop_node import ControlLoopNode
from lambda_controller.trajectory_node import TrajectoryNode
from lambda_recording.play import read_messages
from lambda_recording.record import DEFAULT_TOPICS, RecorderNode
from ros_helpers import make_node, ros_context, spinning, wait_for


def test_a_recording_holds_the_controller_and_the_paths_it_ran_with(tmp_path):
    assert {CONTROLLER_PARAMETERS_TOPIC, PATH_PARAMETERS_TOPIC} <= set(DEFAULT_TOPICS)
    path = tmp_path / 'run.mcap'
    with ros_context() as ctx:
        loop = make_node(ControlLoopNode, ctx, plant_model='ffrf', gc_mode='default',
                         control_law='pd')
        trajectory = make_node(TrajectoryNode, ctx, gc_mode='default', cache_dir=str(tmp_path))
        rec = make_node(RecorderNode, ctx, output=str(path), gc_mode='default',
                        topics=[CONTROLLER_PARAMETERS_TOPIC, PATH_PARAMETERS_TOPIC])
        with spinning(ctx, loop, trajectory, rec):
            assert wait_for(lambda: rec.out.counts.get(CONTROLLER_PARAMETERS_TOPIC, 0) >= 1
                            and rec.out.counts.get(PATH_PARAMETERS_TOPIC, 0) >= 1, 60), \
                rec.out.counts
            designed = list(loop.get_parameter('kp').value)
            assert loop.set_parameters([Parameter('kp', value=[1000.0, 2000.0])])[0].successful
            assert wait_for(lambda: rec.out.counts.get(CONTROLLER_PARAMETERS_TOPIC, 0) >= 2, 30)
            rec.shutdown_hook()
    def recorded(topic):
        messages, error = read_messages(path, topics=[topic])
        assert not error
        return [json.loads(deserialize_message(m[4], String).data) for m in messages]
    first, second = recorded(CONTROLLER_PARAMETERS_TOPIC)
    assert (first['control_law'], first['estimator']) == ('pd', 'ekf')
    assert first['feedback_gains']['kp'] == pytest.approx(designed)
    assert first['designed_gains']['pd_kp'] == pytest.approx(designed)
    assert first['settings']['observer']['disturbance_compensation'] is True
    assert second['feedback_gains']['kp'] == [1000.0, 2000.0]
    assert second['feedback_gains']['kd'] == first['feedback_gains']['kd']
    [paths] = recorded(PATH_PARAMETERS_TOPIC)
    assert paths == {'paths': json.loads(json.dumps(load_path_config())), 'goal': None}
