"""`ros2 topic`: list, info, echo, hz, with ros2cli's arguments and output."""
from __future__ import annotations

import copy
import math
import time

from .base import CliError, Session, add_spin_time, is_hidden

DESCRIPTION = 'Various topic related sub-commands'
TRUNCATE_LENGTH = 128          # ros2cli's default --truncate-length
HZ_WINDOW = 10000              # ros2cli's default --window
HZ_DEPTH = 1000                # messages the hz subscription holds until it takes them


def add_verbs(verbs) -> None:
    p = verbs.add_parser('list', help='Output a list of available topics',
                         description='Output a list of available topics.')
    p.add_argument('-t', '--show-types', action='store_true',
                   help='Additionally show the topic type')
    p.add_argument('-c', '--count-topics', action='store_true',
                   help='Only display the number of topics discovered')
    p.add_argument('--include-hidden-topics', action='store_true',
                   help='Consider hidden topics as well')
    p.add_argument('-v', '--verbose', action='store_true',
                   help='List full details about each topic')
    add_spin_time(p)
    p.set_defaults(main=list_topics)

    p = verbs.add_parser('info', help='Print information about a topic',
                         description='Print information about a topic.')
    p.add_argument('topic_name', help="Name of the ROS topic to get info (e.g. '/chatter')")
    p.add_argument('-v', '--verbose', action='store_true',
                   help='Prints detailed information like the node name, node namespace, '
                   'topic type, GUID and QoS profile of the publishers and subscribers')
    add_spin_time(p)
    p.set_defaults(main=info)

    p = verbs.add_parser('echo', help='Output messages from a topic',
                         description='Output messages from a topic.')
    p.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument('message_type', nargs='?',
                   help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    _add_qos_arguments(p)
    p.add_argument('--csv', action='store_true',
                   help='Output all recursive fields separated by commas (e.g. for plotting)')
    p.add_argument('--field', help="Echo a selected field of a message. Use '.' to select "
                   "sub-fields (e.g. 'header.stamp')")
    p.add_argument('-f', '--full-length', action='store_true',
                   help='Output all elements for arrays, bytes and strings longer than '
                   '--truncate-length')
    p.add_argument('-l', '--truncate-length', type=_unsigned, default=TRUNCATE_LENGTH,
                   help='The length to truncate arrays, bytes and strings to '
                   '(default: %(default)s)')
    p.add_argument('--no-arr', action='store_true', help="Don't print array fields of messages")
    p.add_argument('--no-str', action='store_true',
                   help="Don't print string fields of messages")
    p.add_argument('--flow-style', action='store_true',
                   help='Print collections in the flow style (not with --csv)')
    p.add_argument('--once', action='store_true',
                   help='Print the first message received and then exit.')
    p.add_argument('--timeout', metavar='N', type=_positive,
                   help='Stop after N seconds (with --once and no message: exit code 1)')
    add_spin_time(p)
    p.set_defaults(main=echo)

    p = verbs.add_parser('hz', help='Print the average publishing rate to screen',
                         description='Print the average publishing rate to screen (until '
                         'Ctrl-C).')
    p.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument('-w', '--window', dest='window_size', type=_positive_int,
                   default=HZ_WINDOW, metavar='WINDOW',
                   help='window size, in # of messages, for calculating rate '
                   '(default: %(default)s)')
    p.add_argument('--wall-time', action='store_true',
                   help='calculate the rate on wall time (the only clock here: accepted '
                   'for compatibility)')
    add_spin_time(p)
    p.set_defaults(main=hz)


def _unsigned(text: str) -> int:
    import argparse
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError('value must be non-negative integer')
    return value


def _positive_int(text: str) -> int:
    import argparse
    value = _unsigned(text)
    if value <= 0:
        raise argparse.ArgumentTypeError('value must be a positive integer')
    return value


def _positive(text: str) -> float:
    import argparse
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError('Expects a floating point number') from None
    if value <= 0.0:
        raise argparse.ArgumentTypeError('Value must be positive')
    return value


_QOS_CHOICES = {   # the short keys of rclpy.qos (fixed here so that -h needs no rclpy)
    'profile': ('unknown', 'default', 'system_default', 'sensor_data', 'services_default',
                'parameters', 'parameter_events', 'action_status_default', 'best_available'),
    'history': ('system_default', 'keep_last', 'keep_all', 'unknown'),
    'reliability': ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available'),
    'durability': ('system_default', 'transient_local', 'volatile', 'unknown',
                   'best_available'),
}


def _add_qos_arguments(p) -> None:
    p.add_argument('--qos-profile', choices=_QOS_CHOICES['profile'], default='sensor_data',
                   help='Quality of service preset profile to subscribe with '
                   '(default: %(default)s)')
    p.add_argument('--qos-depth', metavar='N', type=int,
                   help='Queue size setting to subscribe with (overrides depth value of '
                   '--qos-profile option)')
    for policy in ('history', 'reliability', 'durability'):
        p.add_argument(f'--qos-{policy}', choices=_QOS_CHOICES[policy],
                       help=f'Quality of service {policy} setting to subscribe with '
                       '(overrides the --qos-profile option; default: compatible with the '
                       'running publishers)')


def _names_and_types(session, include_hidden: bool) -> list:
    return [(n, t) for n, t in session.node.get_topic_names_and_types()
            if include_hidden or not is_hidden(n)]


UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'    # an endpoint's node before its node info arrived


def _types_of(session, topic: str, spin_time: float, named: bool = False) -> list[str]:
    """The types of ``topic`` once it is discovered ([] if it is not there); ``named``: and
    once every endpoint of it is known by its node's name."""
    def types():
        return next((t for n, t in _names_and_types(session, True) if n == topic), [])

    def found():
        node = session.node
        return bool(types()) and not (named and any(
            e.node_name == UNKNOWN_NODE for e in node.get_publishers_info_by_topic(topic)
            + node.get_subscriptions_info_by_topic(topic)))
    session.discover(spin_time, found)
    return types()


def _topic_name(session, name: str) -> str:
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name
    try:
        full = expand_topic_name(name, session.node.get_name(), session.node.get_namespace())
        validate_full_topic_name(full)
    except (ValueError, InvalidTopicNameException) as error:
        raise CliError(str(error)) from None
    return full


def list_topics(args):
    with Session('topic_list') as session:
        session.discover(args.spin_time)
        topics = _names_and_types(session, args.include_hidden_topics)
        counts = {n: (session.node.count_publishers(n), session.node.count_subscribers(n))
                  for n, _ in topics} if args.verbose else {}
    if args.count_topics:
        print(len(topics))
    elif args.verbose:
        for index, (heading, word) in enumerate((('Published', 'publisher'),
                                                 ('Subscribed', 'subscriber'))):
            print(f'{heading} topics:')
            for name, types in topics:
                n = counts[name][index]
                if n:
                    print(f" * {name} [{', '.join(types)}] {n} {word}{'s' if n > 1 else ''}")
            print()
    else:
        for name, types in topics:
            print(f"{name} [{', '.join(types)}]" if args.show_types else name)


def info(args):
    with Session('topic_info') as session:
        topic = _topic_name(session, args.topic_name)
        types = _types_of(session, topic, args.spin_time, named=args.verbose)
        if not types:
            return f"Unknown topic '{args.topic_name}'"
        session.settle()
        end = '\n\n' if args.verbose else '\n'
        print(f'Type: {types[0] if len(types) == 1 else types}', end=end)
        node = session.node
        print(f'Publisher count: {node.count_publishers(topic)}', end=end)
        if args.verbose:
            for endpoint in node.get_publishers_info_by_topic(topic):
                print(endpoint, end=end)
        print(f'Subscription count: {node.count_subscribers(topic)}', end=end)
        if args.verbose:
            for endpoint in node.get_subscriptions_info_by_topic(topic):
                print(endpoint, end=end)


def _message_class(session, args, topic: str):
    """The class of the message type given, or else of the one the graph names (after
    discovery either way: the QoS follows the publishers)."""
    types = _types_of(session, topic, args.spin_time)
    if args.message_type is not None:
        return _load_type(args.message_type, 'The passed message type is invalid')
    if not types:
        raise CliError(f"Could not determine the type for the passed topic '{args.topic_name}'"
                       ' (it has no publisher or subscriber); name the type to wait for one')
    if len(types) > 1:
        raise CliError(f"Cannot echo topic '{args.topic_name}', as it contains more than one "
                       f"type: [{', '.join(types)}]")
    return _load_type(types[0], f"The message type '{types[0]}' is invalid")


def _load_type(name: str, failure: str):
    from .messages import interface
    try:
        return interface(name, 'msg')
    except ValueError as error:
        raise CliError(f'{failure}: {error}') from None


def _echo_qos(session, args, topic: str):
    """ros2cli's choice: the preset (sensor_data) made reliable and transient local when
    every publisher offers that, unless a --qos option says otherwise."""
    from rclpy.qos import (
        QoSDurabilityPolicy,
        QoSHistoryPolicy,
        QoSPresetProfiles,
        QoSReliabilityPolicy,
    )
    qos = copy.copy(QoSPresetProfiles.get_from_short_key(args.qos_profile))   # not the preset
    overrides = (args.qos_reliability, args.qos_durability, args.qos_history, args.qos_depth)
    if any(v is not None for v in overrides):
        if args.qos_history:
            qos.history = QoSHistoryPolicy.get_from_short_key(args.qos_history)
        if args.qos_reliability:
            qos.reliability = QoSReliabilityPolicy.get_from_short_key(args.qos_reliability)
        if args.qos_durability:
            qos.durability = QoSDurabilityPolicy.get_from_short_key(args.qos_durability)
        if args.qos_depth is not None and args.qos_depth >= 0:
            qos.depth = args.qos_depth
        elif qos.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL and qos.depth == 0:
            qos.depth = 1
        return qos
    publishers = session.node.get_publishers_info_by_topic(topic)
    if not publishers:
        return qos
    for name, policy, wanted, fallback in (
            ('reliability', 'QoSReliabilityPolicy', QoSReliabilityPolicy.RELIABLE,
             QoSReliabilityPolicy.BEST_EFFORT),
            ('durability', 'QoSDurabilityPolicy', QoSDurabilityPolicy.TRANSIENT_LOCAL,
             QoSDurabilityPolicy.VOLATILE)):
        offering = sum(getattr(p.qos_profile, name) == wanted for p in publishers)
        if offering and offering < len(publishers):
            print(f'Some, but not all, publishers are offering {policy}.{wanted.name}. '
                  f'Falling back to {policy}.{fallback.name} as it will connect to all '
                  'publishers')
        setattr(qos, name, wanted if offering == len(publishers) else fallback)
    return qos


def echo(args):
    from .messages import message_to_csv, message_to_yaml
    fields = [f for f in (args.field or '').split('.') if f]
    if args.field is not None and not fields:
        return f"Invalid field value '{args.field}'"
    truncate = None if args.full_length else args.truncate_length
    received = []

    def show(msg):
        for name in fields:
            try:
                msg = getattr(msg, name)
            except AttributeError as error:
                raise CliError(f"Invalid field '{args.field}': {error}") from None
        received.append(True)
        if not hasattr(msg, '__slots__'):
            print(msg, end='\n---\n')
        elif args.csv:
            print(message_to_csv(msg, truncate_length=truncate, no_arr=args.no_arr,
                                 no_str=args.no_str))
        else:
            print(message_to_yaml(msg, truncate_length=truncate, no_arr=args.no_arr,
                                  no_str=args.no_str, flow_style=args.flow_style),
                  end='---\n')

    with Session('echo') as session:
        topic = _topic_name(session, args.topic_name)
        cls = _message_class(session, args, topic)
        session.node.create_subscription(cls, topic, show, _echo_qos(session, args, topic))
        end = None if args.timeout is None else time.monotonic() + args.timeout
        try:
            session.spin_until(lambda: (args.once and received)
                               or (end is not None and time.monotonic() >= end), None)
        except KeyboardInterrupt:
            return 0
    if args.once and not received:
        return f'no message on {topic} within {args.timeout:g} s'
    return 0


class _Rate:
    """ros2cli's rate statistics: the intervals between arrivals (ns) over the last
    ``window`` messages, printed at most once a second of arrivals."""

    def __init__(self, window: int):
        self.window = window
        self.intervals: list[int] = []
        self.last = None
        self.printed = None

    def arrived(self, now_ns: int) -> None:
        if self.last is not None:
            self.intervals.append(now_ns - self.last)
            if len(self.intervals) > self.window:
                del self.intervals[0]
        self.last = now_ns

    def line(self) -> str | None:
        if not self.intervals:
            return None
        if self.printed is None:
            self.printed = self.last
            return None
        if self.last < self.printed + 1e9:
            return None
        self.printed = self.last
        n = len(self.intervals)
        mean = sum(self.intervals) / n
        std = math.sqrt(sum((x - mean) ** 2 for x in self.intervals) / n)
        rate = 1e9 / mean if mean > 0 else 0.0
        return (f'average rate: {rate:.3f}\n\tmin: {min(self.intervals) * 1e-9:.3f}s '
                f'max: {max(self.intervals) * 1e-9:.3f}s std dev: {std * 1e-9:.5f}s '
                f'window: {n}')


def hz(args):
    """ros2cli's statistics, on the middleware's receive time of each message (the Python
    side may take a burst late, and that must not count as a burst on the wire) and with a
    deep best-effort queue (ros2cli's depth 5 dropped most of a 1 kHz topic's bursts on a
    loaded machine)."""
    from rclpy.qos import QoSPresetProfiles
    rate = _Rate(args.window_size)
    with Session('hz') as session:
        topic = _topic_name(session, args.topic_name)
        types = _types_of(session, topic, args.spin_time)
        if not types:
            return f"Could not determine the type for the passed topic '{args.topic_name}'"
        qos = copy.copy(QoSPresetProfiles.get_from_short_key('sensor_data'))
        qos.depth = HZ_DEPTH
        # the bytes only: the arrival time is all that counts (a 1 kHz topic stays cheap)
        session.node.create_subscription(
            _load_type(types[0], f"The message type '{types[0]}' is invalid"), topic,
            lambda _, info: rate.arrived(info['received_timestamp']), qos, raw=True)
        def show() -> bool:
            text = rate.line()
            if text:
                print(text)
            return False                  # on until Ctrl-C
        try:
            session.spin_until(show, None)
        except KeyboardInterrupt:
            return 0
