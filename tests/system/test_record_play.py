"""Recording to MCAP and replaying it: rosbag2's layout, readable by the mcap reader and decodable
with mcap-ros2-support; play then record again gives the same counts and identical payloads."""
import re
import shutil
import time

import numpy as np
import pytest
import rclpy
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from lambda_common.topics import (
    COMMAND_TOPIC,
    GROUND_TRUTH_TOPIC,
    REFERENCE_TOPIC,
    loop_qos,
    reference_qos,
)
from lambda_msgs.msg import ActuatorCommand, ReferenceChunk, RobotState
from lambda_recording.record import RecorderNode
from ros_helpers import make_node, ros2_run, ros_context, spinning, wait_for

ROS2 = shutil.which('ros2')
N = 300


def publish_run(ctx, n=N):
    node = rclpy.create_node('source', context=ctx)
    pubs = {GROUND_TRUTH_TOPIC: node.create_publisher(RobotState, GROUND_TRUTH_TOPIC, loop_qos()),
            COMMAND_TOPIC: node.create_publisher(ActuatorCommand, COMMAND_TOPIC, loop_qos()),
            REFERENCE_TOPIC: node.create_publisher(ReferenceChunk, REFERENCE_TOPIC,
                                                   reference_qos(writer=True))}
    return node, pubs


def send(pubs, n=N):
    for k in range(n):
        s = RobotState(counter=k)
        s.header.stamp.sec, s.header.stamp.nanosec = divmod(k * 1000000, 1000000000)
        s.sled_position = [0.001 * k, 0.35]
        s.elastic_position = [1e-4 * k, 0.0]
        s.elastic_velocity = [0.0, 0.0]
        s.elastic_arm = [1, 2]
        pubs[GROUND_TRUTH_TOPIC].publish(s)
        pubs[COMMAND_TOPIC].publish(ActuatorCommand(state_counter=k, force=[0.1 * k, -1.0]))
        r = ReferenceChunk(goal_id=1, time_offset=[0.0], phase=[1], n_coordinates=3,
                           q=[0.0, 0.35, 1e-3 * k], qd=[0.0] * 3, qdd=[0.0] * 3,
                           joint_angle=[1.0, 2.0], force_ff=[0.0, 0.0], tip_position=[0.3, 0.3],
                           tip_velocity=[0.0, 0.0])
        pubs[REFERENCE_TOPIC].publish(r)
        time.sleep(0.002)


def test_references_sent_before_the_recorder_matched_are_recorded(tmp_path):
    """The references' writer keeps its history for a late recorder (a match over a lossy
    link can come seconds after the goal started); the 1 kHz topics are not kept."""
    path = tmp_path / 'late.mcap'
    with ros_context() as ctx:
        src, pubs = publish_run(ctx)
        send(pubs, n=50)
        rec = make_node(RecorderNode, ctx, output=str(path), topics=[REFERENCE_TOPIC],
                        gc_mode='default')
        with spinning(ctx, rec, src):
            assert wait_for(lambda: rec.out.counts.get(REFERENCE_TOPIC, 0) >= 50, 20), \
                rec.out.counts
            rec.shutdown_hook()
    _, _, _, decoded = read(path)
    assert [m.q[2] for _, m in decoded[REFERENCE_TOPIC]] == pytest.approx(
        [1e-3 * k for k in range(50)])


def read(path):
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header, summary = reader.get_header(), reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        decoded = {}
        for _schema, channel, message, ros_msg in reader.iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append((message.data, ros_msg))
    return header, summary, meta, decoded


@pytest.mark.slow
def test_record_then_play_then_record_again(tmp_path):
    first, second = tmp_path / 'first.mcap', tmp_path / 'second.mcap'
    topics = [GROUND_TRUTH_TOPIC, COMMAND_TOPIC, REFERENCE_TOPIC]
    with ros_context() as ctx:
        rec = make_node(RecorderNode, ctx, output=str(first), topics=topics, gc_mode='default')
        src, pubs = publish_run(ctx)
        with spinning(ctx, rec, src):
            assert wait_for(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()),
                            20)
            send(pubs)
            assert wait_for(lambda: all(rec.out.counts.get(t, 0) >= N for t in topics), 20)
            rec.shutdown_hook()
    header, summary, meta, decoded = read(first)
    assert header.profile == 'ros2'
    assert summary.statistics.message_count == 3 * N
    assert summary.chunk_indexes and all(ci.message_index_offsets for ci in summary.chunk_indexes)
    for channel in summary.channels.values():
        assert channel.message_encoding == 'cdr'
        qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        assert qos[0]['reliability'] == 'reliable'
        assert qos[0]['durability'] == ('transient_local' if channel.topic == REFERENCE_TOPIC
                                        else 'volatile')
        assert qos[0]['history'] in ('keep_last', 'unknown')   # discovery carries no history
    state_schema = next(s for s in summary.schemas.values()
                        if s.name == 'lambda_msgs/msg/RobotState')
    text = state_schema.data.decode()
    assert state_schema.encoding == 'ros2msg'
    assert '\n' + '=' * 80 + '\nMSG: std_msgs/Header\n' in text
    assert 'MSG: builtin_interfaces/Time' in text and 'MSG: geometry_msgs/Point' in text
    assert 'rosbag2' in meta and 'serialized_metadata' in meta['rosbag2']
    assert [m.counter for _, m in decoded[GROUND_TRUTH_TOPIC]] == list(range(N))
    assert abs(decoded[COMMAND_TOPIC][7][1].force[0] - 0.7) < 1e-12

    if ROS2 is None:
        pytest.skip('no ros2 command to run the player')
    second_decoded = replay_and_record(first, second, topics)
    third = tmp_path / 'third.mcap'
    third_decoded = replay_and_record(second, third, topics)
    for topic in topics:
        # Fast DDS pads a payload published as raw bytes to a multiple of 4 bytes, so the first
        # replay may add up to 3 zero bytes to the original; from then on every replay is
        # byte-identical, and the content is the same throughout.
        for (orig, _), (again, _) in zip(decoded[topic], second_decoded[topic]):
            assert again[:len(orig)] == orig and set(again[len(orig):]) <= {0}
            assert len(again) - len(orig) < 4
        assert [d for d, _ in third_decoded[topic]] == [d for d, _ in second_decoded[topic]]


def replay_and_record(source, target, topics):
    with ros_context() as ctx:
        rec = make_node(RecorderNode, ctx, output=str(target), topics=topics, gc_mode='default')
        with spinning(ctx, rec):
            player = ros2_run('lambda_recording', 'play', str(source), '--rate', '2',
                              '--wait-for-subscribers', '30', timeout=120)
            assert player.returncode == 0, player.stderr
            assert wait_for(lambda: all(rec.out.counts.get(t, 0) >= N for t in topics), 20)
            rec.shutdown_hook()
    _, summary, _, decoded = read(target)
    assert summary.statistics.message_count == 3 * N
    return decoded


def small_recording(path):
    """200 states recorded in small chunks (many flushes), closed properly."""
    with ros_context() as ctx:
        rec = make_node(RecorderNode, ctx, output=str(path), topics=[GROUND_TRUTH_TOPIC],
                        gc_mode='default', flush_period=0.05, chunk_size=4096)
        src, pubs = publish_run(ctx)
        with spinning(ctx, rec, src):
            assert wait_for(lambda: pubs[GROUND_TRUTH_TOPIC].get_subscription_count() >= 1, 20)
            send(pubs, 200)
            assert wait_for(lambda: rec.out.counts.get(GROUND_TRUTH_TOPIC, 0) >= 200, 20)
            rec.shutdown_hook()
    return path


def test_truncated_recording_is_reported_and_partly_played(tmp_path):
    from lambda_recording.play import read_messages
    path = small_recording(tmp_path / 'cut.mcap')
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    messages, error = read_messages(path)
    assert error
    assert 0 < len(messages) < 200
    counters = [int.from_bytes(m[4][12 + 8:12 + 16], 'little') for m in messages[:3]]
    assert counters == sorted(counters)


def test_corrupt_recording_is_reported_and_its_readable_part_played(tmp_path):
    """Garbage in the middle of the file: the player says so and plays what precedes it."""
    if ROS2 is None:
        pytest.skip('no ros2 command to run the player')
    path = small_recording(tmp_path / 'corrupt.mcap')
    with open(path, 'rb') as f:
        chunks = sorted(c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes)
    data = bytearray(path.read_bytes())
    middle = chunks[len(chunks) // 2]
    data[middle + 1:middle + 9] = b'\xff' * 8          # the middle chunk's record length
    path.write_bytes(bytes(data))
    with ros_context() as ctx:
        got = []
        node = rclpy.create_node('listener', context=ctx)
        node.create_subscription(RobotState, GROUND_TRUTH_TOPIC, lambda m: got.append(m.counter),
                                 loop_qos())
        with spinning(ctx, node):
            player = ros2_run('lambda_recording', 'play', str(path), '--rate', '5',
                              '--wait-for-subscribers', '30', timeout=120)
            assert wait_for(lambda: len(got) > 0, 10), (player.stdout, player.stderr)
            time.sleep(0.5)
    assert player.returncode == 3, player.stderr              # damaged, partly played
    assert 'is damaged' in player.stderr and 'published /lambda/ground_truth' in player.stdout
    assert 0 < len(got) < 200 and got == sorted(got)


def test_missing_recording_is_refused_not_called_damaged(tmp_path):
    if ROS2 is None:
        pytest.skip('no ros2 command to run the player')
    player = ros2_run('lambda_recording', 'play', str(tmp_path / 'missing.mcap'))
    assert player.returncode == 2
    assert 'no such file' in player.stderr and 'damaged' not in player.stderr
    assert 'Traceback' not in player.stderr


def test_a_recording_says_how_the_run_was_made(tmp_path):
    """The recorder stores its run description (the runner's command line, parameter file,
    commit) as the MCAP metadata record lambda_run, which the analysis reads back; a
    description that is no object of strings is refused at the start, naming the file."""
    import json

    from lambda_bringup.experiment import default_params_file, parse_args, run_description
    from lambda_common.node import ParameterError
    from lambda_recording.run_analysis import recorded_run
    argv = ['--path', 'line', '--controller', 'pd']
    description = run_description(parse_args(argv), default_params_file(), argv)
    described = tmp_path / 'run.json'
    described.write_text(json.dumps(description))
    path, plain = tmp_path / 'described.mcap', tmp_path / 'plain.mcap'
    with ros_context() as ctx:
        for output, extra in ((path, {'run_description': str(described)}), (plain, {})):
            rec = make_node(RecorderNode, ctx, output=str(output), topics=[REFERENCE_TOPIC],
                            gc_mode='default', **extra)
            rec.shutdown_hook()
            rec.destroy_node()
        for text in ('[1, 2]', '{"a": 1}', 'not json'):
            described.write_text(text)
            with pytest.raises(ParameterError, match=f'run_description {described}'):
                make_node(RecorderNode, ctx, output=str(tmp_path / 'refused.mcap'),
                          run_description=str(described), gc_mode='default')
    run = recorded_run(path)
    assert run == description
    assert run['command_line'] == 'ros2 run lambda_bringup experiment --path line --controller pd'
    assert json.loads(run['arguments'])['controller'] == 'pd'
    assert run['parameter_file_text'] == default_params_file().read_text()
    assert re.fullmatch(r'[0-9a-f]{40}( \+ uncommitted changes)?|unknown', run['commit'])
    assert json.loads(run['versions'])['numpy'] == np.__version__
    assert recorded_run(plain) == {}                  # a recording without a description
    # but every recording says what recorded it: the recorder's command line, commit, versions
    from lambda_recording.record import RECORDER_METADATA
    from lambda_recording.run_analysis import metadata_records
    recorder = metadata_records(plain)[RECORDER_METADATA]
    assert re.fullmatch(r'[0-9a-f]{40}( \+ uncommitted changes)?|unknown', recorder['commit'])
    assert json.loads(recorder['versions'])['numpy'] == np.__version__
    assert recorder['command_line']
