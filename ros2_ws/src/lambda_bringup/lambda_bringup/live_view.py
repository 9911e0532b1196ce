"""`ros2 run lambda_bringup live_view`: the stack's topics, live, over the Foxglove WebSocket
protocol (foxglove-sdk): open Foxglove (desktop or web app), connect to ws://localhost:8765,
load docs/foxglove/lambda_layout.json.

Every configured topic becomes a channel as soon as it appears, advertised with schema encoding
``ros2msg`` (the complete definition, as the recorder writes it into an MCAP) and message
encoding ``cdr``; the bytes are forwarded from raw subscriptions without re-serializing. The
subscriptions are best effort and each topic is decimated to ``max_rate_hz`` (a viewer must
never slow the 1 kHz loop; ``full_rate_topics`` are forwarded whole). A 1 kHz topic with a
decimated twin (lambda_common.topics.MONITOR_TWINS, 100 Hz) is taken from its twin whenever the
twin is there and served under the topic's own name, so that the same layout opens a recording:
the 1 kHz stream never reaches this process (taking every sample into Python just to drop most
of them cost the loop's machine a fifth of a core). /tf_static is taken as tf2 publishes it
(reliable, transient local) and sent again to every client that subscribes to it (the SDK
keeps no latched messages). The true tip error, which no node publishes, is a JSON channel of
its own (``TrueTipError``: each served ground-truth state against the planned tip interpolated
from the references at its stamp). Listens on 127.0.0.1 unless ``address`` says otherwise.

The app drives the stack too (``AppBridge``): Foxglove's parameters capability lists, reads and
sets every node's ROS parameters (named ``/node.parameter``; a refused set, e.g. of a read-only
parameter, keeps its value and shows the node's reason as a status message; a value set
elsewhere reaches the clients that subscribed to it, from /parameter_events), and its services
capability offers the graph's ROS services of ``service_types`` (the managed nodes' lifecycle,
the robot's reset and acknowledge) to the app's Service Call panel, request and response as
JSON of the ROS message's fields.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
import yaml
from rcl_interfaces.msg import ParameterEvent
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_parameter_events,
)

from lambda_common.cdr import CdrError, decode_robot_state
from lambda_common.cli.messages import fill, interface, message_to_yaml
from lambda_common.cli.param import TYPE_NAMES
from lambda_common.node import LambdaNode, Param, ParameterError
from lambda_common.process import run_node
from lambda_common.stamps import to_seconds
from lambda_common.topics import (
    GROUND_TRUTH_TOPIC,
    MONITOR_TWINS,
    REFERENCE_TOPIC,
    TF_STATIC_TOPIC,
    latched_qos,
    reference_qos,
)
from lambda_control.reference import ReferenceBuffer
from lambda_msgs.msg import ReferenceChunk
from lambda_recording.mcap_writer import message_definition
from lambda_recording.record import DEFAULT_TOPICS, message_class

SERVICE_TYPES = ['lifecycle_msgs/srv/ChangeState', 'lifecycle_msgs/srv/GetState',
                 'lifecycle_msgs/srv/GetAvailableTransitions', 'lambda_msgs/srv/ResetSimulator',
                 'std_srvs/srv/Trigger']
ANSWER_TIMEOUT = 3.0        # s a parameter request waits for the nodes' answers
PARAMETER_EVENTS_TOPIC = '/parameter_events'     # rclpy's, every node's changes
# the true tip error, computed here (no node publishes it): a JSON channel of the live view only
TRUE_TIP_ERROR_CHANNEL = '/lambda/live/true_tip_error'
TRUE_TIP_ERROR_SCHEMA = {
    'type': 'object', 'title': 'true tip error',
    'properties': {
        'stamp_s': {'type': 'number', 'description': "the ground-truth state's stamp, s"},
        'error_m': {'type': 'number', 'description': '|tip - planned tip|, m'},
        'error_x_m': {'type': 'number', 'description': 'tip - planned tip along the rail, m'},
        'error_y_m': {'type': 'number', 'description': 'tip - planned tip normal to it, m'}}}

PARAMS = (
    Param('address', '127.0.0.1', 'interface to listen on (0.0.0.0: every interface, only when '
          'the viewer is on another machine)'),
    Param('port', 8765, 'WebSocket port', 1, 65535),
    Param('topics', DEFAULT_TOPICS, 'topics to serve (each as soon as it appears; default: '
          'what the recorder records)'),
    Param('max_rate_hz', 50.0, 'at most this many messages per second and topic (0: no limit)',
          0.0, 10000.0),
    Param('full_rate_topics', [''], 'topics forwarded without decimation (e.g. '
          '/lambda/controller_status for every status)'),
    Param('service_types', SERVICE_TYPES, 'types of the ROS services the app may call'),
    Param('service_timeout', 30.0, 's a service call from the app waits for its answer (a '
          'configure builds the plant and the model)', 0.1, 600.0),
)


class LiveViewNode(LambdaNode):
    def __init__(self, **kwargs):
        super().__init__('live_view', PARAMS, **kwargs)
        import foxglove
        self._foxglove = foxglove
        from foxglove.websocket import Capability
        v = self.parameters
        self.fox_context = foxglove.Context()
        self.bridge = AppBridge(self, v['service_timeout'])
        try:
            self.server = foxglove.start_server(
                name='lambda robot', host=v['address'], port=v["port"], context=self.fox_context,
                capabilities=[Capability.Parameters, Capability.Services],
                supported_encodings=['json'], server_listener=self.bridge)
        except Exception as error:     # noqa: BLE001 - the SDK raises its own types
            raise ParameterError(f"live_view: cannot listen on {v['address']}:{v['port']}: "
                                 f'{error}') from None
        self.wanted = list(v['topics'])
        self.full_rate = {t for t in v['full_rate_topics'] if t}
        self.min_interval = 1.0 / v['max_rate_hz'] if v['max_rate_hz'] > 0 else 0.0
        self.channels, self.subs, self.forwarded = {}, {}, {}
        self.sources = {}           # topic -> the topic its messages are taken from
        self.classes = {}
        self.service_types = set(v['service_types'])
        self.app_services = {}      # ROS service name -> its client, for the app's calls
        self.static_frames = {}     # /tf_static payloads received (one per static publisher)
        self.true_tip_error = TrueTipError()
        self.error_channel = foxglove.Channel(
            TRUE_TIP_ERROR_CHANNEL, message_encoding='json', context=self.fox_context,
            schema=foxglove.Schema(name='lambda_live/TrueTipError', encoding='jsonschema',
                                   data=json.dumps(TRUE_TIP_ERROR_SCHEMA).encode()))
        # parameters set elsewhere (ros2 param set, another client) reach the app's subscribers
        self.create_subscription(ParameterEvent, PARAMETER_EVENTS_TOPIC,
                                 self.bridge.parameter_event, qos_profile_parameter_events)
        # every chunk (reliable and deep: a burst ahead of time), apart from the served copy
        self.create_subscription(ReferenceChunk, REFERENCE_TOPIC, self.true_tip_error.reference,
                                 reference_qos())
        self.create_timer(0.5, self.discover)
        self.discover()
        self.get_logger().info(f"live view on ws://{v['address']}:{self.server.port} "
                               f"({', '.join(self.wanted)})")

    def source_of(self, topic: str, types: dict) -> str | None:
        """Where ``topic``'s messages come from: its decimated twin when it has one of the same
        type in the graph (and the topic is not wanted at full rate), else itself; None while
        neither is there."""
        twin = MONITOR_TWINS.get(topic)
        if twin is not None and topic not in self.full_rate and twin in types and \
                (topic not in types or types[twin] == types[topic]):
            return twin
        return topic if topic in types else None

    def discover(self) -> None:
        if self.bridge.static_subscribed:         # a client subscribed: send the static frames
            self.bridge.static_subscribed = False
            for data in list(self.static_frames):
                self.channels[TF_STATIC_TOPIC].log(data, log_time=time.time_ns())
        self._offer_services()
        types = dict(self.get_topic_names_and_types())
        for topic in list(self.wanted):
            source = self.source_of(topic, types)
            if source is None or self.sources.get(topic) == source:
                continue
            if topic in self.subs:                      # the twin appeared after the topic
                self.destroy_subscription(self.subs.pop(topic))
            elif not self._advertise(topic, types[source][0]):
                continue
            self.sources[topic] = source
            self.subs[topic] = self._subscribe(topic, source)

    def _advertise(self, topic: str, type_name: str) -> bool:
        """The topic's channel (complete ros2msg schema, cdr); False (and no longer wanted)
        when its type cannot be served."""
        try:
            cls = message_class(type_name)
            schema = self._foxglove.Schema(name=type_name, encoding='ros2msg',
                                           data=message_definition(type_name).encode())
        except (ImportError, AttributeError, OSError, ValueError, LookupError) as error:
            self.get_logger().warning(f'not serving {topic} ({type_name}): {error}')
            self.wanted.remove(topic)
            return False
        self.channels[topic] = self._foxglove.Channel(topic, schema=schema,
                                                      message_encoding='cdr',
                                                      context=self.fox_context)
        self.forwarded[topic] = 0
        self.classes[topic] = cls
        return True

    def _subscribe(self, topic: str, source: str):
        if topic == TF_STATIC_TOPIC:        # latched: kept for the clients that come later
            return self.create_subscription(self.classes[topic], source, self._keep_static,
                                            latched_qos(), raw=True)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
        return self.create_subscription(self.classes[topic], source, self._forwarder(topic), qos,
                                        raw=True)

    def _keep_static(self, data: bytes) -> None:
        if data not in self.static_frames and len(self.static_frames) < 64:
            self.static_frames[data] = None
        self.channels[TF_STATIC_TOPIC].log(data, log_time=time.time_ns())
        self.forwarded[TF_STATIC_TOPIC] += 1

    def _offer_services(self) -> None:
        """Offer the app every ROS service of ``service_types`` that has appeared."""
        new = [(name, types[0]) for name, types in self.get_service_names_and_types()
               if name not in self.app_services and types and types[0] in self.service_types]
        offered = []
        for name, type_name in new:
            client = self.create_client(interface(type_name, 'srv'), name)
            self.app_services[name] = client
            offered.append(self._foxglove.Service(
                name=name, schema=self._foxglove.ServiceSchema(name=type_name),
                handler=self.bridge.service_handler(name, client)))
        if offered:
            self.server.add_services(offered)

    def _forwarder(self, topic):
        channel = self.channels[topic]
        interval = 0.0 if topic in self.full_rate else self.min_interval
        last = [-1.0]

        def callback(data: bytes) -> None:
            now = time.monotonic()
            if now - last[0] < interval:
                return
            last[0] = now
            log_time = time.time_ns()
            channel.log(data, log_time=log_time)
            self.forwarded[topic] += 1
            if topic == GROUND_TRUTH_TOPIC:
                error = self.true_tip_error.of_state(data)
                if error is not None:
                    self.error_channel.log(error, log_time=log_time)
        return callback

    def shutdown_hook(self) -> None:
        self.server.stop()


class TrueTipError:
    """The true tip error of ground-truth states against the references the trajectory node
    streams: the planned tip interpolated at the state's stamp (ReferenceBuffer, as the
    controller and the analysis take it). The references of the newest goal are kept (a stop
    chunk, goal 0, replaces them: the tip it holds)."""

    def __init__(self, capacity: int = 20000):
        self.capacity = capacity
        self.goal = None
        self.buffer = None

    def reference(self, chunk) -> None:
        """A lambda_msgs/ReferenceChunk; a malformed one is ignored (the controller refuses it)."""
        if chunk.goal_id != self.goal or chunk.goal_id == 0 or self.buffer is None:
            self.goal = chunk.goal_id
            self.buffer = ReferenceBuffer(chunk.n_coordinates, self.capacity)
        times = to_seconds(chunk.header.stamp) + np.asarray(chunk.time_offset)
        self.buffer.extend(times, chunk.q, chunk.qd, chunk.qdd, chunk.force_ff,
                           chunk.tip_position)

    def of_state(self, data: bytes) -> dict | None:
        """{stamp_s, error_m, error_x_m, error_y_m} of a RobotState's CDR bytes; None outside
        the references (no goal, before or after them) or for bytes that are no state."""
        if self.buffer is None:
            return None
        try:
            state = decode_robot_state(data)
        except CdrError:
            return None
        t = state.sec + state.nanosec * 1e-9
        if not self.buffer.covers(t):
            return None
        _, planned = self.buffer.at(t)
        dx, dy = float(state.tip_position[0] - planned[0]), float(state.tip_position[1] -
                                                                    planned[1])
        return {'stamp_s': t, 'error_m': math.hypot(dx, dy), 'error_x_m': dx, 'error_y_m': dy}


def _wait(futures, timeout: float) -> None:
    """Until every future is done (the node's executor completes them) or ``timeout`` s."""
    end = time.monotonic() + timeout
    while not all(f.done() for f in futures) and time.monotonic() < end:
        time.sleep(0.005)


def _answered(futures: dict) -> dict:
    """{key: result} of the futures that are done with a result."""
    return {k: f.result() for k, f in futures.items() if f.done() and f.result() is not None}


class AppBridge:
    """The app's parameter requests and service calls, answered through the ROS graph
    (foxglove.websocket.ServerListener). The SDK calls it from threads of its own while the
    node's executor spins elsewhere and completes the requests' futures; every wait is
    bounded. Parameters are named ``<node>.<parameter>`` with the node's full name (a node name
    holds no '.'; a parameter name may)."""

    def __init__(self, node, service_timeout: float):
        self.node = node
        self.service_timeout = service_timeout
        self.static_subscribed = False      # a client subscribed to /tf_static since the last look
        self._clients = {}                  # node name -> AsyncParameterClient
        self.watched = frozenset()          # the app's parameters some client subscribed to

    # --- channels ---------------------------------------------------------------------------

    def on_subscribe(self, client, channel) -> None:
        if channel.topic == TF_STATIC_TOPIC:
            self.static_subscribed = True

    # --- parameters -------------------------------------------------------------------------

    def _nodes(self) -> list[str]:
        """The full names of the graph's nodes that offer parameter services, but this one and
        hidden ones (the loop's publisher process offers none: no wait for it)."""
        own = self.node.get_fully_qualified_name()
        services = {name for name, _ in self.node.get_service_names_and_types()}
        names = {f"{namespace.rstrip('/')}/{name}" for name, namespace
                 in self.node.get_node_names_and_namespaces() if not name.startswith('_')}
        return sorted(n for n in names - {own} if f'{n}/list_parameters' in services)

    def _ready(self, nodes) -> dict:
        """{node: its parameter client} of the nodes whose parameter services answer."""
        from rclpy.parameter_client import AsyncParameterClient
        clients = {}
        for name in nodes:
            if name not in self._clients:
                self._clients[name] = AsyncParameterClient(self.node, name)
            clients[name] = self._clients[name]
        end = time.monotonic() + ANSWER_TIMEOUT
        while not all(c.services_are_ready() for c in clients.values()) and \
                time.monotonic() < end:
            time.sleep(0.01)
        return {n: c for n, c in clients.items() if c.services_are_ready()}

    def _values(self, wanted: dict) -> dict:
        """{node: {parameter: rcl_interfaces ParameterValue}} of ``wanted`` ({node: [names]},
        an empty list: all of the node's), of the nodes that answered."""
        clients = self._ready(wanted)
        listing = {n: clients[n].list_parameters() for n in clients if not wanted[n]}
        _wait(listing.values(), ANSWER_TIMEOUT)
        names = {n: list(wanted[n]) for n in clients if wanted[n]}
        names.update({n: sorted(r.result.names) for n, r in _answered(listing).items()})
        values = {n: clients[n].get_parameters(ps) for n, ps in names.items()}
        _wait(values.values(), ANSWER_TIMEOUT)
        return {n: dict(zip(names[n], r.values)) for n, r in _answered(values).items()}

    @staticmethod
    def _as_app(values: dict) -> list:
        """The app's parameters of ``values`` ({node: {name: ParameterValue}}): the set ones
        the app can carry (not a byte array)."""
        from foxglove import Parameter
        from rclpy.parameter import parameter_value_to_python
        out = []
        for node, by_name in values.items():
            for name, value in by_name.items():
                if not value.type:
                    continue
                try:
                    out.append(Parameter(f'{node}.{name}',
                                         value=_app_value(parameter_value_to_python(value))))
                except (TypeError, ValueError):
                    continue
        return out

    def on_parameters_subscribe(self, param_names: list) -> None:
        self.watched = self.watched | set(param_names)

    def on_parameters_unsubscribe(self, param_names: list) -> None:
        self.watched = self.watched - set(param_names)

    def parameter_event(self, event) -> None:
        """A node's rcl_interfaces/ParameterEvent: the new values of the watched parameters
        to the clients that subscribed to them."""
        changed = {f'{event.node}.{p.name}': p.value
                   for p in list(event.new_parameters) + list(event.changed_parameters)}
        watched = {name: value for name, value in changed.items() if name in self.watched}
        if watched:
            node, _, _ = next(iter(watched)).partition('.')
            self.node.server.publish_parameter_values(self._as_app(
                {node: {name.partition('.')[2]: v for name, v in watched.items()}}))

    def on_get_parameters(self, client, param_names: list, request_id=None) -> list:
        if not param_names:
            return self._as_app(self._values({n: [] for n in self._nodes()}))
        wanted = {}
        for full in param_names:
            node, _, name = full.partition('.')
            if node and name:
                wanted.setdefault(node, []).append(name)
        return self._as_app(self._values(wanted))

    def on_set_parameters(self, client, parameters: list, request_id=None) -> list:
        """Set each parameter on its node (the value converted to the parameter's declared
        type: the app sends 2 for 2.0); the values after it are returned, so a refused set
        shows the unchanged value, and its reason is shown as a status message."""
        from foxglove import StatusLevel
        wanted, refused = {}, []
        for p in parameters:
            node, _, name = p.name.partition('.')
            if node and name:
                wanted.setdefault(node, {})[name] = p.get_value()
            else:
                refused.append(f"'{p.name}' is not <node>.<parameter>")
        current = self._values({n: list(ps) for n, ps in wanted.items()})
        futures = {}
        for node, values in wanted.items():
            if node not in current:
                refused.append(f'{node}: no answer from its parameter services')
                continue
            messages = []
            for name, value in values.items():
                if name not in current[node]:
                    refused.append(f'{node}: {name}: not answered')
                    continue
                try:
                    messages.append(_ros_parameter(name, value, current[node][name].type))
                except (TypeError, ValueError) as error:
                    refused.append(f'{node}: {name}: {error}')
            if messages:
                futures[node] = (self._clients[node].set_parameters(messages),
                                 [m.name for m in messages])
        _wait([f for f, _ in futures.values()], ANSWER_TIMEOUT)
        for node, (future, names) in futures.items():
            if not future.done() or future.result() is None:
                refused.append(f'{node}: the set was not answered within {ANSWER_TIMEOUT:g} s')
                continue
            refused += [f'{node}: {name}: {r.reason or "refused"}'
                        for name, r in zip(names, future.result().results) if not r.successful]
        for reason in refused:
            self.node.get_logger().warning(f'parameter set from the app refused: {reason}')
            self.node.server.publish_status(f'parameter not set: {reason}', StatusLevel.Warning)
        return self._as_app(self._values({n: list(ps) for n, ps in wanted.items()}))

    # --- services ---------------------------------------------------------------------------

    def service_handler(self, name: str, client):
        """The app's handler of ROS service ``name`` (``client``): the request's JSON fields
        into the ROS request, the ROS response's fields as JSON; a request that does not fit,
        no server or no answer within ``service_timeout`` raise, which the SDK sends to the
        app as the call's failure."""
        def handle(request) -> bytes:
            if request.encoding != 'json':
                raise ValueError(f"{name}: requests are JSON, not '{request.encoding}'")
            try:
                ros_request = fill(client.srv_type.Request(), request.payload.decode())
            except (ValueError, UnicodeDecodeError) as error:
                raise ValueError(f'{name}: {error}') from None
            if not client.wait_for_service(timeout_sec=1.0):
                raise RuntimeError(f'{name}: no server')
            future = client.call_async(ros_request)
            _wait([future], self.service_timeout)
            if not future.done():
                client.remove_pending_request(future)
                raise TimeoutError(f'{name}: no answer within {self.service_timeout:g} s')
            return json.dumps(yaml.safe_load(message_to_yaml(future.result()))).encode()
        return handle


def _app_value(value):
    """A ROS parameter's Python value as the app's parameters carry it (lists, not arrays)."""
    return list(value) if not isinstance(value, (str, bytes, bool, int, float)) else value


def _ros_parameter(name: str, value, declared: int):
    """rcl_interfaces Parameter ``name`` = ``value`` in the ``declared`` type (ParameterValue's
    type id; a whole number is taken for a double, a list of them for a double array);
    TypeError naming both types when it does not fit."""
    from rclpy.parameter import Parameter
    declared = Parameter.Type(declared)
    whole = lambda v: float(v) if isinstance(v, int) and not isinstance(v, bool) else v
    if declared == Parameter.Type.DOUBLE:
        value = whole(value)
    elif declared == Parameter.Type.DOUBLE_ARRAY and isinstance(value, list):
        value = [whole(v) for v in value]
    try:
        parameter = Parameter(name, value=value)
    except TypeError:
        raise TypeError(f'{value!r} is no ROS parameter value') from None
    if declared not in (Parameter.Type.NOT_SET, parameter.type_):
        raise TypeError(f'the parameter is a {TYPE_NAMES[declared.value]}, {value!r} a '
                        f'{TYPE_NAMES[parameter.type_.value]}')
    return parameter.to_parameter_msg()


def main(argv=None) -> int:
    return run_node(LiveViewNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
