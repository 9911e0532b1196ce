"""`ros2 run lambda_recording play FILE.mcap`: replays a recording onto its topics.

Messages go out with the recorded timing (log_time, scaled by --rate), as the raw recorded CDR
bytes, with the reliability and durability the recording names (offered_qos_profiles; reliable
by default) and a history of at least REPLAY_DEPTH samples. Options:
topic filter, /clock from the recorded times. A corrupt or truncated file is reported and the
readable part before the damage is still played (exit code 3); a missing file is refused (exit
code 2).
"""
from __future__ import annotations

import argparse
import pathlib
import struct
import sys
import time

import rclpy
import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from lambda_common.process import end_ros
from lambda_common.topics import CLOCK_TOPIC, clock_qos

from .record import message_class


def read_messages(path, topics=None):
    """(messages, error): [(topic, type, qos yaml, log_time, data)] in file order, and the
    reason reading stopped early ('' if the file was read to its end)."""
    schemas, channels, out = {}, {}, []
    error = ''
    try:
        with open(path, 'rb') as f:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    ch = channels.get(record.channel_id)
                    if ch is None or (topics and ch.topic not in topics):
                        continue
                    out.append((ch.topic, schemas[ch.schema_id].name,
                                ch.metadata.get('offered_qos_profiles', ''), record.log_time,
                                record.data))
    except (McapError, EOFError, ValueError, KeyError, OSError, struct.error) as exc:
        error = f'{type(exc).__name__}: {exc}'
    return out, error


# A reliable writer can repair only what its history still holds: a subscriber that matches the
# player some ms after the player matched it (a recorder subscribes when it discovers the
# player), or that loses packets while loaded, gets back only the last `depth` samples. With
# the recording's depth (10 for the 1 kHz topics) a loaded replay lost about 20 samples per
# topic; a replay keeps as many as a recorder subscribes with.
REPLAY_DEPTH = 1000


def _qos(text: str) -> QoSProfile:
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=REPLAY_DEPTH,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    try:
        profiles = yaml.safe_load(text) if text else None
    except yaml.YAMLError:
        profiles = None
    if profiles:
        p = profiles[0]
        qos.depth = max(int(p.get('depth', 0)), REPLAY_DEPTH)
        if p.get('reliability') == 'best_effort':
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
        if p.get('durability') == 'transient_local':
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog='play', description=__doc__.splitlines()[0])
    parser.add_argument('file')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor')
    parser.add_argument('--topics', nargs='*', help='play only these topics')
    parser.add_argument('--clock', action='store_true',
                        help='publish /clock from the recorded times (and skip recorded /clock)')
    parser.add_argument('--wait-for-subscribers', type=float, default=0.5,
                        help='s to wait at most, before playing, until every topic has a '
                        'subscriber (a message published before that is lost to it)')
    return parser.parse_known_args(argv)


def make_publishers(node, messages) -> dict:
    """{topic: publisher} with each topic's recorded QoS; None for a type that is not available."""
    pubs = {}
    for topic, type_name, qos_text, _, _ in messages:
        if topic in pubs:
            continue
        try:
            pubs[topic] = node.create_publisher(message_class(type_name), topic, _qos(qos_text))
        except (ImportError, AttributeError, ValueError) as exc:
            print(f'play: skipping {topic}: type {type_name} unavailable ({exc})',
                  file=sys.stderr)
            pubs[topic] = None
    return pubs


def wait_for_subscribers(pubs: dict, timeout: float) -> None:
    # a fixed sleep is not enough on a loaded machine: a recorder subscribes only after it has
    # discovered the publisher, and whatever is published before that is lost to it
    end = time.monotonic() + timeout
    while time.monotonic() < end and not all(
            p.get_subscription_count() >= 1 for p in pubs.values() if p is not None):
        time.sleep(0.01)


def replay(messages, pubs: dict, clock_pub, rate: float) -> dict:
    """Publish the raw messages at their recorded times scaled by 1 / rate; {topic: count}."""
    t0 = messages[0][3]
    w0 = time.monotonic()
    counts = {}
    for topic, _, _, log_time, data in messages:
        delay = w0 + (log_time - t0) * 1e-9 / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if clock_pub is not None:
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(log_time, 1000000000)
            clock_pub.publish(msg)
        if pubs.get(topic) is not None:
            pubs[topic].publish(data)
            counts[topic] = counts.get(topic, 0) + 1
    return counts


def main(argv=None) -> int:
    args, ros_args = parse_args(argv)
    if not args.rate > 0:
        print('play: --rate must be positive', file=sys.stderr)
        return 2
    if not pathlib.Path(args.file).is_file():
        print(f'play: {args.file}: no such file', file=sys.stderr)
        return 2
    messages, error = read_messages(args.file, set(args.topics) if args.topics else None)
    if error:
        print(f'play: {args.file} is damaged ({error}); playing the {len(messages)} messages '
              'read before it', file=sys.stderr)
    if args.clock:
        messages = [m for m in messages if m[0] != CLOCK_TOPIC]
    if not messages:
        print(f'play: nothing to play in {args.file}', file=sys.stderr)
        return 1
    rclpy.init(args=ros_args)
    node = rclpy.create_node('player')
    try:
        pubs = make_publishers(node, messages)
        clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, clock_qos()) if args.clock \
            else None
        wait_for_subscribers(pubs, args.wait_for_subscribers)
        counts = replay(messages, pubs, clock_pub, args.rate)
        # exiting right after the last publish can lose what is not yet delivered (reliable
        # topics: the last samples); wait until the subscribers have acknowledged everything
        for pub in pubs.values():
            if pub is not None and not pub.wait_for_all_acked(Duration(seconds=5.0)):
                print(f'play: {pub.topic_name}: not every message acknowledged within 5 s',
                      file=sys.stderr)
        print('play: published ' + ', '.join(f'{t}: {n}' for t, n in counts.items()))
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        end_ros()
    return 0 if not error else 3


if __name__ == '__main__':
    sys.exit(main())
