"""/tf and /tf_static as a tf-aware tool reads them: the simulator's frames, recorded by the
project's recorder and decoded by an independent reader (mcap-ros2-support, from the schema in
the file: no generated message class), compose from the rail to the tip the ground truth
reports at the same instant; the static joint frames close the loop. (The loop publisher's
planned tip: lambda_control_loop/test/test_compact.py.)"""
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

from lambda_common.messages.frames import ROBOT_TRANSFORMS
from lambda_common.topics import GROUND_TRUTH_MONITOR_TOPIC, TF_STATIC_TOPIC, TF_TOPIC
from lambda_control_loop.control_loop_node import ControlLoopNode
from lambda_dynamics.parameters import default_parameters
from lambda_recording.record import RecorderNode
from lambda_robot_sim.simulator_node import SimulatorNode
from ros_helpers import make_node, ros_context, spinning, wait_for

PARAMS = default_parameters()
N_TF = 40


def chain(*transforms) -> np.ndarray:
    """(3,) m: the origin of the last child of a chain of decoded geometry_msgs/Transform, in
    the first parent (rotations by scipy, not the stack's own planar formulas)."""
    position, rotation = np.zeros(3), Rotation.identity()
    for t in transforms:
        position = position + rotation.apply([t.translation.x, t.translation.y,
                                              t.translation.z])
        rotation = rotation * Rotation.from_quat([t.rotation.x, t.rotation.y, t.rotation.z,
                                                  t.rotation.w])
    return position


def rotation_vector(transform) -> np.ndarray:
    """(3,) rad: the rotation of a decoded geometry_msgs/Transform as axis times angle."""
    r = transform.rotation
    return Rotation.from_quat([r.x, r.y, r.z, r.w]).as_rotvec()


def decoded(path) -> dict:
    """topic -> [decoded message] of an MCAP file, in log order."""
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out = {}
        for _schema, channel, _message, message in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append(message)
    return out


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@pytest.mark.parametrize('node_class', [SimulatorNode, ControlLoopNode])
def test_recorded_tf_decodes_to_the_frames_of_the_true_state(tmp_path, node_class):
    """Both robot sides: the simulator, and the in-process loop (its publisher process)."""
    path = tmp_path / 'tf.mcap'
    with ros_context() as ctx:
        robot = make_node(node_class, ctx, plant_model='ffrf', gc_mode='default')
        rec = make_node(RecorderNode, ctx, output=str(path), gc_mode='default',
                        topics=[TF_TOPIC, TF_STATIC_TOPIC, GROUND_TRUTH_MONITOR_TOPIC])
        with spinning(ctx, robot, rec):
            assert wait_for(lambda: min(rec.out.counts.get(TF_TOPIC, 0),
                                        rec.out.counts.get(GROUND_TRUTH_MONITOR_TOPIC, 0)) >= N_TF
                            and rec.out.counts.get(TF_STATIC_TOPIC, 0) >= 1, 60), rec.out.counts
            rec.shutdown_hook()
    data = decoded(path)
    # the static frames, latched: the recorder matched after they were published
    [static] = data[TF_STATIC_TOPIC]
    joints = {t.child_frame_id: t for t in static.transforms}
    assert {c: t.header.frame_id for c, t in joints.items()} == {'arm1_joint': 'arm1_chord',
                                                                 'arm2_joint': 'arm2_chord'}
    assert chain(joints['arm1_joint'].transform).tolist() == [PARAMS.joint_position, 0.0, 0.0]
    assert chain(joints['arm2_joint'].transform).tolist() == [PARAMS.arm2_length, 0.0, 0.0]
    states = {stamp_ns(m.header.stamp): m for m in data[GROUND_TRUTH_MONITOR_TOPIC]}
    unmatched = []
    for i, message in enumerate(data[TF_TOPIC]):
        assert [(t.header.frame_id, t.child_frame_id) for t in message.transforms] == \
            list(ROBOT_TRANSFORMS)
        stamps = {stamp_ns(t.header.stamp) for t in message.transforms}
        assert len(stamps) == 1
        state = states.get(stamps.pop())
        if state is None:
            unmatched.append(i)
            continue
        f = {t.child_frame_id: t.transform for t in message.transforms}
        assert chain(f['sled1']).tolist() == [state.sled_position[0], 0.0, 0.0]
        assert chain(f['sled2']).tolist() == [state.sled_position[1], 0.0, 0.0]
        assert rotation_vector(f['arm1_chord']) == pytest.approx([0, 0, state.joint_angle[0]],
                                                                 abs=1e-14)
        assert rotation_vector(f['arm2_chord']) == pytest.approx([0, 0, state.joint_angle[1]],
                                                                 abs=1e-14)
        tip = chain(f['sled1'], f['arm1_chord'], f['tip'])
        assert tip == pytest.approx([state.tip_position.x, state.tip_position.y, 0.0],
                                    abs=1e-12)
        joint1 = chain(f['sled1'], f['arm1_chord'], joints['arm1_joint'].transform)
        joint2 = chain(f['sled2'], f['arm2_chord'], joints['arm2_joint'].transform)
        assert joint1 == pytest.approx(joint2, abs=1e-9)
    # both reliable: frames without their state only before the state's subscription matched
    assert unmatched == list(range(len(unmatched)))
    assert len(data[TF_TOPIC]) - len(unmatched) >= N_TF - 1
