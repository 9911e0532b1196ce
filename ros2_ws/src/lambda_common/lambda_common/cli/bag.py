"""`ros2 bag`: info (rosbag2's summary of an MCAP file, read with the mcap library: no ROS
needed), record and play (the project's recorder and player, lambda_recording's `record` and
`play`, with rosbag2's flags mapped onto theirs).

A bag is one MCAP file, or a folder of them as rosbag2 writes it (`-o NAME` makes
NAME/NAME_0.mcap; a NAME ending in .mcap is the file itself).
"""
from __future__ import annotations

import datetime
import os
import pathlib
import struct
import time

from .base import CliError, Exec

DESCRIPTION = 'Various rosbag related sub-commands'
INDENT = 19                       # rosbag2: the longest field name ("Topic information:") + 1
SERVICE_EVENT_SUFFIX = '/_service_event'


def add_verbs(verbs) -> None:
    p = verbs.add_parser('info', help='Print information about a bag to the screen',
                         description='Print information about a bag to the screen.')
    p.add_argument('bag_path', help='Bag to open (an .mcap file or a folder of them)')
    p.add_argument('-s', '--storage', choices=('mcap',), default='mcap',
                   help='Storage implementation of bag (only mcap here)')
    p.add_argument('-t', '--topic-name', action='store_true', help='Only display topic names.')
    p.set_defaults(main=info)

    p = verbs.add_parser('record', help='Record ROS data to a bag',
                         description="Record ROS data to a bag: the project's recorder "
                         '(lambda_recording record), which takes each named topic as soon as '
                         "it appears, with its publishers' QoS. Stop it with Ctrl-C.")
    p.add_argument('topics_positional', nargs='*', default=[], metavar='topic',
                   help='Space-delimited list of topics to record (default: the stack\'s '
                   'topics, the recorder\'s default list)')
    p.add_argument('--topics', nargs='+', default=[], metavar='topic',
                   help='Space-delimited list of topics to record.')
    p.add_argument('-o', '--output', help='Destination of the bag to create: NAME makes '
                   'NAME/NAME_0.mcap, NAME.mcap that file; default: a timestamped folder in '
                   'the current directory')
    p.add_argument('-s', '--storage', choices=('mcap',), default='mcap',
                   help='Storage identifier to be used (only mcap here)')
    p.add_argument('-a', '--all', action='store_true',
                   help='Not supported: the recorder records named topics')
    p.add_argument('--use-sim-time', action='store_true',
                   help='Use simulation time for message timestamps (/clock)')
    p.add_argument('--node-name', help='Specify the recorder node name (default: recorder)')
    p.set_defaults(main=record)

    p = verbs.add_parser('play', help='Play back ROS data from a bag',
                         description="Play back ROS data from a bag: the project's player "
                         '(lambda_recording play), with the recorded timing and QoS.')
    p.add_argument('bag_path', help='Bag to open (an .mcap file or a folder with one)')
    p.add_argument('-s', '--storage', choices=('mcap',), default='mcap',
                   help='Storage implementation of bag (only mcap here)')
    p.add_argument('-r', '--rate', type=_positive, default=1.0,
                   help='rate at which to play back messages. Valid range > 0.0.')
    p.add_argument('--topics', nargs='+', default=[], metavar='topic',
                   help='Space-delimited list of topics to play.')
    p.add_argument('--clock', type=_positive, nargs='?', const=40.0, default=0.0,
                   metavar='HZ', help='Publish /clock from the recorded times (here before '
                   'every message played, whatever HZ says)')
    p.add_argument('--clock-topics-all', action='store_true',
                   help='Publish /clock before each replayed message')
    p.add_argument('--wait-for-subscribers', type=float, metavar='S',
                   help="s to wait, before playing, for every topic's subscriber (the "
                   "player's own option)")
    p.set_defaults(main=play)


def _positive(text: str) -> float:
    import argparse
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f'{text} is not positive')
    return value


def bag_files(path: str) -> list[pathlib.Path]:
    """The MCAP files of a bag: the file itself, or the .mcap files of a folder."""
    bag = pathlib.Path(path)
    if bag.is_dir():
        files = sorted(bag.glob('*.mcap'))
        if not files:
            raise CliError(f"No storage could be initialized from the inputs: no .mcap file in "
                           f"'{path}'")
        return files
    if not bag.is_file():
        raise CliError(f"Bag path '{path}' does not exist")
    return [bag]


def _summary(path: pathlib.Path):
    """(summary, ros distro) of one MCAP file; CliError if it has no summary."""
    import yaml
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    try:
        with open(path, 'rb') as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            distro = ''
            if summary is not None:
                for record in reader.iter_metadata():
                    if record.name != 'rosbag2':
                        continue
                    meta = yaml.safe_load(record.metadata.get('serialized_metadata') or '{}')
                    distro = record.metadata.get('ROS_DISTRO') or (meta or {}).get(
                        'ros_distro', '')
    except (McapError, EOFError, KeyError, OSError, ValueError, struct.error,
            yaml.YAMLError) as error:
        raise CliError(f"'{path}' cannot be read as MCAP: {error}") from None
    if summary is None or summary.statistics is None:
        raise CliError(f"'{path}' has no summary with statistics (a recording that was not "
                       'closed properly?)')
    return summary, distro


def _size(n: int) -> str:
    size, unit = float(n), 0
    while size >= 1024 and unit < 4:
        size /= 1024
        unit += 1
    return f"{size:.{0 if unit == 0 else 1}f} {('B', 'KiB', 'MiB', 'GiB', 'TiB')[unit]}"


def _seconds(ns: int) -> str:
    return f'{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}'


def _time_point(ns: int) -> str:
    local = time.localtime(ns // 1_000_000_000)
    return (f"{time.strftime('%b %e %Y %H:%M:%S', local)}.{ns % 1_000_000_000:09d} "
            f'({_seconds(ns)})')


def _is_service_event(topic: str, type_name: str) -> bool:
    return topic.endswith(SERVICE_EVENT_SUFFIX) and '/srv/' in type_name \
        and type_name.endswith('_Event')


def info(args):
    files = bag_files(args.bag_path)
    topics: dict[str, list] = {}        # topic: [type, count, serialization format]
    start, end, count, distro = None, None, 0, ''
    for path in files:
        summary, file_distro = _summary(path)
        stats = summary.statistics
        distro = distro or file_distro
        count += stats.message_count
        if stats.message_count:
            start = stats.message_start_time if start is None \
                else min(start, stats.message_start_time)
            end = stats.message_end_time if end is None else max(end, stats.message_end_time)
        for channel_id, channel in sorted(summary.channels.items()):
            schema = summary.schemas.get(channel.schema_id)
            entry = topics.setdefault(channel.topic, [schema.name if schema else '', 0,
                                                      channel.message_encoding])
            entry[1] += stats.channel_message_counts.get(channel_id, 0)
    plain = [(t, *v) for t, v in topics.items() if not _is_service_event(t, v[0])]
    services = [(t[:-len(SERVICE_EVENT_SUFFIX)], v[0][:-len('_Event')], v[1], v[2])
                for t, v in topics.items() if _is_service_event(t, v[0])]
    if args.topic_name:
        for topic, *_ in plain:
            print(topic)
        return 0
    start = start or 0
    pad = '\n' + ' ' * INDENT
    lines = ['', 'Files:             ' + pad.join(p.name for p in files),
             f'Bag size:          {_size(sum(os.path.getsize(p) for p in files))}',
             'Storage id:        mcap',
             f"ROS Distro:        {distro or 'unknown'}",
             f'Duration:          {_seconds((end or start) - start)}s',
             f'Start:             {_time_point(start)}',
             f'End:               {_time_point(end or start)}',
             f'Messages:          {count - sum(s[2] for s in services)}',
             'Topic information: ' + pad.join(
                 f'Topic: {t} | Type: {ty} | Count: {n} | Serialization Format: {fmt}'
                 for t, ty, n, fmt in plain),
             f'Service:           {len(services)}',
             'Service information: ' + ('\n' + ' ' * (INDENT + 2)).join(
                 f'Service: {s} | Type: {ty} | Event Count: {n} | Serialization Format: {fmt}'
                 for s, ty, n, fmt in services)]
    print('\n'.join(lines))
    return 0


def record(args):
    if args.all:
        return ('ros2 bag record: -a/--all is not supported here: the recorder records named '
                "topics (each as soon as it appears); name them, or give none for the stack's")
    topics = list(args.topics_positional) + list(args.topics)
    if args.output and args.output.endswith('.mcap'):
        output = pathlib.Path(args.output)
    else:
        folder = pathlib.Path(args.output or datetime.datetime.now().strftime(
            'rosbag2_%Y_%m_%d-%H_%M_%S'))
        if folder.exists():
            return f"Output folder '{folder}' already exists."
        output = folder / f'{folder.name}_0.mcap'
    ros_args = ['--ros-args', '-p', f'output:={output.resolve()}']
    if topics:
        ros_args += ['-p', f"topics:=[{', '.join(topics)}]"]
    if args.use_sim_time:
        ros_args += ['-p', 'use_sim_time:=true']
    if args.node_name:
        ros_args += ['-r', f'__node:={args.node_name}']
    return Exec('lambda_recording', 'record', ros_args)


def play(args):
    files = bag_files(args.bag_path)
    if len(files) > 1:
        return (f"'{args.bag_path}' holds {len(files)} MCAP files; the player plays one file: "
                'name it')
    argv = [str(files[0]), '--rate', repr(args.rate)]
    if args.topics:
        argv += ['--topics', *args.topics]
    if args.clock or args.clock_topics_all:
        argv.append('--clock')
    if args.wait_for_subscribers is not None:
        argv += ['--wait-for-subscribers', repr(args.wait_for_subscribers)]
    return Exec('lambda_recording', 'play', argv)
