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
of them cost the loop's machine a fifth of a core). Listens on 127.0.0.1 unless ``address`` says
otherwise.
"""
from __future__ import annotations

import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from lambda_common.node import LambdaNode, Param, ParameterError
from lambda_common.process import run_node
from lambda_common.topics import MONITOR_TWINS
from lambda_recording.mcap_writer import message_definition
from lambda_recording.record import DEFAULT_TOPICS, message_class

PARAMS = (
    Param('address', '127.0.0.1', 'interface to listen on (0.0.0.0: every interface, only when '
          'the viewer is on another machine)'),
    Param('port', 8765, 'WebSocket port', 1, 65535),
    Param('topics', DEFAULT_TOPICS, 'topics to serve (each as soon as it appears; default: what '
          'the recorder records)'),
    Param('max_rate_hz', 50.0, 'at most this many messages per second and topic (0: no limit)',
          0.0, 10000.0),
    Param('full_rate_topics', [''], 'topics forwarded without decimation (e.g. '
          '/lambda/controller_status for every status)'),
)


class LiveViewNode(LambdaNode):
    def __init__(self, **kwargs):
        super().__init__('live_view', PARAMS, **kwargs)
        import foxglove
        self._foxglove = foxglove
        v = self.parameters
        self.fox_context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name='lambda robot', host=v['address'],
                                                port=v["port"], context=self.fox_context)
        except Exception as error:     # noqa: BLE001 - the SDK raises its own types
            raise ParameterError(f"live_view: cannot listen on {v['address']}:{v['port']}: "
                                 f'{error}') from None
        self.wanted = list(v['topics'])
        self.full_rate = {t for t in v['full_rate_topics'] if t}
        self.min_interval = 1.0 / v['max_rate_hz'] if v['max_rate_hz'] > 0 else 0.0
        self.channels, self.subs, self.forwarded = {}, {}, {}
        self.sources = {}           # topic -> the topic its messages are taken from
        self.classes = {}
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
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
        return self.create_subscription(self.classes[topic], source, self._forwarder(topic), qos,
                                        raw=True)

    def _forwarder(self, topic):
        channel = self.channels[topic]
        interval = 0.0 if topic in self.full_rate else self.min_interval
        last = [-1.0]

        def callback(data: bytes) -> None:
            now = time.monotonic()
            if now - last[0] < interval:
                return
            last[0] = now
            channel.log(data, log_time=time.time_ns())
            self.forwarded[topic] += 1
        return callback

    def shutdown_hook(self) -> None:
        self.server.stop()


def main(argv=None) -> int:
    return run_node(LiveViewNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
