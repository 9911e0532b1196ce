"""The live view speaks the Foxglove WebSocket protocol: a client (no browser) connects with the
protocol's subprotocol, gets the advertisements with the complete ros2msg schema, subscribes to
the ground truth and decodes the CDR payloads it receives, at the decimated rate."""
import asyncio
import json
import math
import socket
import struct

import pytest
from rclpy.parameter import Parameter as RclParameter
from rclpy.serialization import deserialize_message
from tf2_msgs.msg import TFMessage

from lambda_bringup.live_view import LiveViewNode, TrueTipError
from lambda_common.node import LambdaNode, Param
from lambda_common.topics import (
    GROUND_TRUTH_MONITOR_TOPIC,
    GROUND_TRUTH_TOPIC,
    SENSOR_MONITOR_TOPIC,
    SENSOR_TOPIC,
    TF_STATIC_TOPIC,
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

    from lambda_bringup.foxglove_layout import MODE_PATH, PLOTS, SERVICE_BUTTONS, layout_json
    from lambda_bringup.live_view import (
        SERVICE_TYPES,
        TRUE_TIP_ERROR_CHANNEL,
        TRUE_TIP_ERROR_SCHEMA,
    )
    from lambda_common.cli.messages import fill, interface
    from lambda_msgs.msg import ActuatorCommand, ControllerStatus, LoopStatistics, StateEstimate
    committed = pathlib.Path(__file__).resolve().parents[2] / 'docs' / 'foxglove' / \
        'lambda_layout.json'
    assert committed.read_text() == layout_json(), \
        'regenerate: python -m lambda_bringup.foxglove_layout docs/foxglove/lambda_layout.json'
    types = {'/lambda/ground_truth': RobotState, '/lambda/command': ActuatorCommand,
             '/lambda/estimate': StateEstimate, '/lambda/controller_status': ControllerStatus,
             '/lambda/loop_statistics': LoopStatistics}
    fields = {topic: cls.get_fields_and_field_types() for topic, cls in types.items()}
    fields[TRUE_TIP_ERROR_CHANNEL] = TRUE_TIP_ERROR_SCHEMA['properties']   # the live view's
    paths = [p for _, series in PLOTS for p, _ in series] + [MODE_PATH]
    for path in paths:
        topic, field = path.split('.', 1)
        assert field.split('[')[0] in fields[topic], path
    # each button calls a service the live view offers, with a request its type takes
    for _, _, service_type, request in SERVICE_BUTTONS:
        assert service_type in SERVICE_TYPES
        fill(interface(service_type, 'srv').Request(), json.dumps(request))


class Session:
    """One Foxglove WebSocket client: every message it receives kept in order (JSON ops as
    dicts, binary ones as bytes), and requests sent as the app sends them."""

    def __init__(self, ws):
        self.ws, self.seen, self.next_id = ws, [], 0

    async def expect(self, predicate, seconds: float = 30.0):
        """The first message (kept or new) that satisfies ``predicate``; fails after
        ``seconds``."""
        loop = asyncio.get_running_loop()
        end = loop.time() + seconds
        checked = 0
        while True:
            for message in self.seen[checked:]:
                if predicate(message):
                    self.seen.remove(message)
                    return message
            checked = len(self.seen)
            data = await asyncio.wait_for(self.ws.recv(), end - loop.time())
            self.seen.append(json.loads(data) if isinstance(data, str) else data)

    def op(self, name: str, **fields):
        return lambda m: isinstance(m, dict) and m.get('op') == name and all(
            m.get(k) == v for k, v in fields.items())

    async def service(self, name: str) -> int:
        """The id of the advertised service ``name`` (waits for its advertisement)."""
        message = await self.expect(lambda m: isinstance(m, dict) and m.get('op') ==
                                    'advertiseServices' and any(s['name'] == name
                                                                for s in m['services']))
        self.seen.insert(0, message)        # other services of the same advertisement
        return next(s['id'] for s in message['services'] if s['name'] == name)

    async def call(self, service_id: int, request: dict):
        """The response's JSON (dict), or the failure's message (str)."""
        self.next_id += 1
        call = self.next_id
        payload = json.dumps(request).encode()
        await self.ws.send(bytes([0x02]) + struct.pack('<III', service_id, call, 4) + b'json'
                           + payload)
        answer = await self.expect(lambda m: (
            isinstance(m, bytes) and m[0] == 0x03
            and struct.unpack_from('<II', m, 1) == (service_id, call)) or (
            isinstance(m, dict) and m.get('op') == 'serviceCallFailure'
            and m.get('callId') == call))
        if isinstance(answer, dict):
            return answer['message']
        (length,) = struct.unpack_from('<I', answer, 9)
        assert answer[13:13 + length] == b'json'
        return json.loads(answer[13 + length:])

    async def parameters(self, op: str, **fields) -> dict:
        """{name: value} of the parameterValues answering getParameters or setParameters."""
        self.next_id += 1
        request_id = f'r{self.next_id}'
        await self.ws.send(json.dumps({'op': op, 'id': request_id, **fields}))
        answer = await self.expect(self.op('parameterValues', id=request_id))
        return {p['name']: p['value'] for p in answer['parameters']}


class Knob(LambdaNode):
    """A node with one parameter that applies at runtime and one that is read-only."""

    def __init__(self, **kwargs):
        super().__init__('knob', (Param('gain', 2.0, 'runtime', 0.0, 10.0, runtime=True),
                                  Param('model', 'x', 'read once')), **kwargs)


def test_the_app_drives_the_lifecycle_the_reset_and_the_parameters():
    port = free_port()

    async def drive(sim, knob):
        uri = f'ws://127.0.0.1:{port}'
        async with websockets.connect(uri, subprotocols=['foxglove.sdk.v1']) as ws:
            app = Session(ws)
            info = await app.expect(app.op('serverInfo'))
            assert {'parameters', 'services'} <= set(info['capabilities'])
            # lifecycle: the unconfigured simulator configured from the app
            change_state = await app.service('/simulator/change_state')
            assert await app.call(change_state, {'transition': {'id': 1}}) == {'success': True}
            assert sim.configured
            # the reset the configured simulator offers, with a request that does not fit first
            reset = await app.service('/lambda/reset')
            refused = await app.call(reset, {'sled_positions': [0.0, 0.4]})
            assert isinstance(refused, str) and 'sled_positions' in refused, refused
            assert await app.call(reset, {'use_home': False, 'sled_position': [0.02, 0.38]}) \
                == {'success': True, 'message': ''}
            # parameters: every node's, by <node>.<name>
            values = await app.parameters('getParameters', parameterNames=[])
            assert values['/knob.gain'] == 2.0 and values['/simulator.clock_mode'] == 'realtime'
            assert await app.parameters('setParameters', parameters=[
                {'name': '/knob.gain', 'value': 3}]) == {'/knob.gain': 3.0}
            # a set from elsewhere (ros2 param set) reaches a client that subscribed
            await ws.send(json.dumps({'op': 'subscribeParameterUpdates',
                                      'parameterNames': ['/knob.gain']}))
            # the server answers in order: once this is answered, the subscription is in
            await app.parameters('getParameters', parameterNames=['/knob.gain'])
            knob.set_parameters([RclParameter('gain', value=4.5)])
            update = await app.expect(lambda m: app.op('parameterValues')(m) and 'id' not in m
                                      and m['parameters'][0]['value'] == 4.5)
            assert update['parameters'] == [{'name': '/knob.gain', 'type': 'float64',
                                             'value': 4.5}]
            knob.set_parameters([RclParameter('gain', value=3.0)])
            assert await app.parameters('setParameters', parameters=[
                {'name': '/knob.model', 'value': 'y'}]) == {'/knob.model': 'x'}
            status = await app.expect(app.op('status'))
            assert 'read-only' in status['message'] and '/knob' in status['message'], status
            assert await app.parameters('setParameters', parameters=[
                {'name': '/knob.gain', 'value': 'loud'}]) == {'/knob.gain': 3.0}
            status = await app.expect(app.op('status'))
            assert "the parameter is a double, 'loud' a string" in status['message'], status

    with ros_context() as ctx:
        sim = make_node(SimulatorNode, ctx, plant_model='ffrf', gc_mode='default',
                        autostart=False)
        knob = make_node(Knob, ctx, gc_mode='default')
        view = make_node(LiveViewNode, ctx, port=port, gc_mode='default')
        with spinning(ctx, sim, knob, view):
            asyncio.run(asyncio.wait_for(drive(sim, knob), 120))
            assert sim.sample.q[:2].tolist() == pytest.approx([0.02, 0.38], abs=1e-12)
            assert knob.get_parameter('gain').value == 3.0
            assert knob.get_parameter('model').value == 'x'


def test_a_client_that_connects_later_gets_the_static_frames():
    port = free_port()

    async def static_frames():
        uri = f'ws://127.0.0.1:{port}'
        async with websockets.connect(uri, subprotocols=['foxglove.sdk.v1']) as ws:
            app = Session(ws)
            advertised = await app.expect(lambda m: isinstance(m, dict) and m.get('op') ==
                                          'advertise' and any(c['topic'] == TF_STATIC_TOPIC
                                                              for c in m['channels']))
            channel = next(c for c in advertised['channels'] if c['topic'] == TF_STATIC_TOPIC)
            await ws.send(json.dumps({'op': 'subscribe',
                                      'subscriptions': [{'id': 3, 'channelId': channel['id']}]}))
            data = await app.expect(lambda m: isinstance(m, bytes) and m[0] == 0x01
                                    and struct.unpack_from('<I', m, 1)[0] == 3)
            return channel, data[13:]

    with ros_context() as ctx:
        sim = make_node(SimulatorNode, ctx, plant_model='ffrf', gc_mode='default')
        view = make_node(LiveViewNode, ctx, port=port, gc_mode='default')
        with spinning(ctx, sim, view):
            # the static frames were published once, before this client existed
            assert wait_for(lambda: view.forwarded.get(TF_STATIC_TOPIC, 0) >= 1, 30)
            channel, payload = asyncio.run(asyncio.wait_for(static_frames(), 60))
    assert channel['schemaName'] == 'tf2_msgs/msg/TFMessage'
    frames = deserialize_message(payload, TFMessage)
    assert [(t.header.frame_id, t.child_frame_id) for t in frames.transforms] == [
        ('arm1_chord', 'arm1_joint'), ('arm2_chord', 'arm2_joint')]


def test_the_true_tip_error_is_the_tip_against_the_planned_tip_at_the_states_stamp():
    from lambda_common.cdr import RobotStateEncoder
    from lambda_msgs.msg import ReferenceChunk

    def chunk(goal, t0, offsets, tips):
        m = ReferenceChunk(goal_id=goal, time_offset=offsets, phase=[1] * len(offsets),
                           n_coordinates=1, q=[0.0] * len(offsets), qd=[0.0] * len(offsets),
                           qdd=[0.0] * len(offsets), force_ff=[0.0] * 2 * len(offsets),
                           tip_position=[v for tip in tips for v in tip])
        m.header.stamp.sec, m.header.stamp.nanosec = int(t0), round((t0 % 1) * 1e9)
        return m

    encoder = RobotStateEncoder([1])

    def state(t, tip):
        sec, nanosec = int(t), round((t % 1) * 1e9)
        return encoder.encode(sec, nanosec, 0, [0.0] * 5, [0.0] * 5, tip, (0.0, 0.0),
                              (0.0, 0.0), 0)

    error = TrueTipError()
    assert error.of_state(state(10.0, (0.2, 0.5))) is None          # no goal yet
    error.reference(chunk(7, 10.0, [0.0, 0.01], [(0.2, 0.5), (0.22, 0.46)]))
    error.reference(chunk(7, 10.02, [0.0], [(0.24, 0.46)]))
    at = error.of_state(state(10.005, (0.215, 0.49)))               # planned (0.21, 0.48)
    assert at['stamp_s'] == pytest.approx(10.005, abs=1e-9)
    assert (at['error_x_m'], at['error_y_m']) == pytest.approx((0.005, 0.01), abs=1e-9)
    assert at['error_m'] == pytest.approx(math.hypot(0.005, 0.01), abs=1e-9)
    assert error.of_state(state(10.03, (0.2, 0.5))) is None         # after the references
    assert error.of_state(b'\x00\x01\x00\x00 no state') is None
    # a new goal replaces the old one's references
    error.reference(chunk(8, 20.0, [0.0, 0.01], [(0.3, 0.3), (0.3, 0.3)]))
    assert error.of_state(state(10.005, (0.215, 0.49))) is None
    assert error.of_state(state(20.0, (0.3, 0.31)))['error_m'] == pytest.approx(0.01, abs=1e-9)
