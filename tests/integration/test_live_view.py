"""The live view speaks the Foxglove WebSocket protocol: a client (no browser) connects with the
protocol's subprotocol, gets the advertisements with the complete ros2msg schema, subscribes to
the ground truth and decodes the CDR payloads it receives, at the decimated rate."""
import asyncio
import json
import socket
import struct

import pytest
from rclpy.serialization import deserialize_message

from lambda_bringup.live_view import LiveViewNode
from lambda_common.topics import (
    GROUND_TRUTH_MONITOR_TOPIC,
    GROUND_TRUTH_TOPIC,
    SENSOR_MONITOR_TOPIC,
    SENSOR_TOPIC,
)
from lambda_msgs.msg import RobotState
from lambda_recording.mcap_writer import message_definition
from lambda_robot_sim.simulator_node import SimulatorNode
from ros_helpers import make_node, ros_context, spinning, wait_for

websockets = pytest.importorskip('websockets')


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


async def watch(port: int, topic: str, count: int, seconds: float):
    """(the advertised channel of ``topic``, [(log time ns, payload)]): the first ``count``
    messages, or those that arrived within ``seconds`` (a loaded machine delivers fewer)."""
    uri = f'ws://127.0.0.1:{port}'
    async with websockets.connect(uri, subprotocols=['foxglove.sdk.v1']) as ws:
        assert ws.subprotocol == 'foxglove.sdk.v1'
        channel, deadline = None, asyncio.get_running_loop().time() + 20
        while channel is None:
            text = await asyncio.wait_for(ws.recv(), deadline - asyncio.get_running_loop().time())
            if isinstance(text, str):
                message = json.loads(text)
                if message.get('op') == 'advertise':
                    channel = next((c for c in message['channels'] if c['topic'] == topic), None)
        await ws.send(json.dumps({'op': 'subscribe',
                                  'subscriptions': [{'id': 7, 'channelId': channel['id']}]}))
        received, end = [], asyncio.get_running_loop().time() + seconds
        while len(received) < count and (left := end - asyncio.get_running_loop().time()) > 0:
            try:
                data = await asyncio.wait_for(ws.recv(), left)
            except TimeoutError:
                break
            if isinstance(data, bytes) and data[0] == 0x01:          # message data
                subscription, log_time = struct.unpack_from('<IQ', data, 1)
                assert subscription == 7
                received.append((log_time, data[13:]))
        return channel, received


def test_a_client_subscribes_and_decodes_the_ground_truth():
    port = free_port()
    with ros_context() as ctx:
        sim = make_node(SimulatorNode, ctx, plant_model='ffrf', gc_mode='default')
        view = make_node(LiveViewNode, ctx, port=port, max_rate_hz=50.0, gc_mode='default')
        with spinning(ctx, sim, view):
            assert wait_for(lambda: {GROUND_TRUTH_TOPIC, SENSOR_TOPIC} <= set(view.channels), 20)
            channel, received = asyncio.run(watch(port, GROUND_TRUTH_TOPIC, 25, 60.0))
            subscribed = {name for name, _ in
                          view.get_subscriber_names_and_types_by_node('live_view', '/')}
        view.shutdown_hook()
    # the 1 kHz streams never reach the viewer: it takes their 100 Hz twins
    assert {GROUND_TRUTH_MONITOR_TOPIC, SENSOR_MONITOR_TOPIC} <= subscribed, subscribed
    assert not subscribed & {GROUND_TRUTH_TOPIC, SENSOR_TOPIC}, subscribed
    assert channel['encoding'] == 'cdr' and channel['schemaEncoding'] == 'ros2msg'
    assert channel['schemaName'] == 'lambda_msgs/msg/RobotState'
    assert channel['schema'] == message_definition('lambda_msgs/msg/RobotState')
    states = [deserialize_message(payload, RobotState) for _, payload in received]
    counters = [m.counter for m in states]
    assert len(states) == 25 and counters == sorted(counters)
    assert all(m.header.frame_id == 'rail' and len(m.elastic_position) == 6 for m in states)
    # decimated to 50 per second: forwarded messages at least 20 ms apart (the twin is 100 Hz);
    # a bound that load cannot break, unlike a count per window
    gaps_ms = [(b - a) / 1e6 for (a, _), (b, _) in zip(received, received[1:])]
    assert min(gaps_ms) >= 19.0, gaps_ms


def test_a_twin_is_taken_only_when_it_can_stand_for_its_topic():
    from types import SimpleNamespace
    source_of = LiveViewNode.source_of
    both = {SENSOR_TOPIC: ['lambda_msgs/msg/SensorSample'],
            SENSOR_MONITOR_TOPIC: ['lambda_msgs/msg/SensorSample']}
    view = SimpleNamespace(full_rate=set())
    assert source_of(view, SENSOR_TOPIC, both) == SENSOR_MONITOR_TOPIC
    assert source_of(view, SENSOR_TOPIC, {SENSOR_TOPIC: both[SENSOR_TOPIC]}) == SENSOR_TOPIC
    assert source_of(view, SENSOR_TOPIC, {}) is None
    assert source_of(view, SENSOR_TOPIC, dict(both, **{SENSOR_MONITOR_TOPIC: ['x/msg/Y']})) \
        == SENSOR_TOPIC                                 # a twin of another type is not one
    assert source_of(SimpleNamespace(full_rate={SENSOR_TOPIC}), SENSOR_TOPIC, both) \
        == SENSOR_TOPIC                                 # full rate on request


def test_the_committed_layout_is_the_generated_one_and_names_real_fields():
    import pathlib

    from lambda_bringup.foxglove_layout import MODE_PATH, PLOTS, layout_json
    from lambda_msgs.msg import ActuatorCommand, ControllerStatus, LoopStatistics, StateEstimate
    committed = pathlib.Path(__file__).resolve().parents[2] / 'docs' / 'foxglove' / \
        'lambda_layout.json'
    assert committed.read_text() == layout_json(), \
        'regenerate: python -m lambda_bringup.foxglove_layout docs/foxglove/lambda_layout.json'
    types = {'/lambda/ground_truth': RobotState, '/lambda/command': ActuatorCommand,
             '/lambda/estimate': StateEstimate, '/lambda/controller_status': ControllerStatus,
             '/lambda/loop_statistics': LoopStatistics}
    paths = [p for _, series in PLOTS for p, _ in series] + [MODE_PATH]
    for path in paths:
        topic, field = path.split('.', 1)
        fields = types[topic].get_fields_and_field_types()
        assert field.split('[')[0] in fields, path
