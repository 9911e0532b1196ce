"""MCAP recordings that rosbag2 can read (ROS-free except for type lookup in the ament index).

Layout as rosbag2 (Jazzy) writes it: profile "ros2"; one schema per type, encoding "ros2msg",
the complete definition text (dependencies appended after lines of 80 '=' and 'MSG: pkg/Type');
channels with message encoding "cdr" and metadata offered_qos_profiles (rosbag2 v9 YAML);
chunk and message indexes, statistics, and a "rosbag2" metadata record. Messages are the raw
CDR bytes as received (never re-serialized).
"""
from __future__ import annotations

import os
import pathlib
import re

import yaml
from mcap.writer import CompressionType, Writer

PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
              'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}
DELIMITER = '=' * 80 + '\n'
INFINITE = {'sec': 9223372036, 'nsec': 854775807}
RUN_METADATA = 'lambda_run'     # the metadata record that says how the run was made


def _msg_file(pkg: str, name: str) -> pathlib.Path:
    from ament_index_python.packages import get_package_share_directory
    return pathlib.Path(get_package_share_directory(pkg)) / 'msg' / f'{name}.msg'


def _dependencies(pkg: str, text: str) -> list[str]:
    deps = set()
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        field_type = re.split(r'\s+', line)[0]
        if '=' in line.split(None, 1)[-1] and field_type in PRIMITIVES:
            continue                                   # constant
        base = re.sub(r'\[.*\]$', '', field_type)
        base = re.sub(r'<=\d+$', '', base)
        if base in PRIMITIVES:
            continue
        deps.add(base if '/' in base else f'{pkg}/{base}')
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """Complete ros2msg text of 'pkg/msg/Type' in rosbag2's layout (depth-first, each once)."""
    pkg, _, name = type_name.split('/')
    top = _msg_file(pkg, name).read_text()
    out = [top]
    seen = set()

    def append(parent_pkg, text):
        for dep in _dependencies(parent_pkg, text):
            if dep in seen:
                continue
            seen.add(dep)
            dpkg, dname = dep.split('/')
            dtext = _msg_file(dpkg, dname).read_text()
            out.append('\n' + DELIMITER + f'MSG: {dep}\n' + dtext)
            append(dpkg, dtext)

    append(pkg, top)
    return ''.join(out)


def _duration(d) -> dict:
    ns = d.nanoseconds
    if ns == 0 or ns >= 9223372036854775807:
        return dict(INFINITE)
    return {'sec': ns // 1000000000, 'nsec': ns % 1000000000}


def qos_yaml(profiles) -> str:
    """offered_qos_profiles in rosbag2's v9 format (policy names as strings)."""
    # rmw enum values; discovery does not carry history/depth, which then read 'unknown'/0
    names = {
        'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
        'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                        4: 'best_available'},
        'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                       4: 'best_available'},
        'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
                       5: 'best_available'},
    }
    out = []
    for q in profiles:
        out.append({
            'history': names['history'].get(int(q.history), 'unknown'),
            'depth': int(q.depth),
            'reliability': names['reliability'].get(int(q.reliability), 'unknown'),
            'durability': names['durability'].get(int(q.durability), 'unknown'),
            'deadline': _duration(q.deadline), 'lifespan': _duration(q.lifespan),
            'liveliness': names['liveliness'].get(int(q.liveliness), 'unknown'),
            'liveliness_lease_duration': _duration(q.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': bool(q.avoid_ros_namespace_conventions),
        })
    return yaml.safe_dump(out, sort_keys=False)


class McapRecordingWriter:
    """Writes to ``<path>.tmp`` and renames to ``path`` on :meth:`close`; :meth:`flush` ends
    the open chunk so a killed process loses at most what came after the last flush."""

    def __init__(self, path, chunk_size: int = 64 * 1024, compression: str = 'zstd'):
        self.path = pathlib.Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(self.path.name + '.tmp')
        self.file = open(self.tmp, 'wb')     # noqa: SIM115 - closed in close()
        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}[compression]
        self.writer = Writer(self.file, chunk_size=chunk_size, compression=comp)
        self.writer.start(profile='ros2', library='lambda_recording recorder')
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.topics: dict[str, dict] = {}
        self.counts: dict[str, int] = {}
        self.first_time = None
        self.last_time = 0

    def add_topic(self, topic: str, type_name: str, qos_profiles_yaml: str = '') -> None:
        if type_name not in self.schemas:
            self.schemas[type_name] = self.writer.register_schema(
                name=type_name, encoding='ros2msg',
                data=message_definition(type_name).encode())
        self.channels[topic] = self.writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self.schemas[type_name],
            metadata={'offered_qos_profiles': qos_profiles_yaml, 'topic_type_hash': ''})
        self.topics[topic] = {'name': topic, 'type': type_name, 'serialization_format': 'cdr',
                              'offered_qos_profiles': qos_profiles_yaml,
                              'type_description_hash': ''}
        self.counts[topic] = 0

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record ``name`` of string pairs (e.g. how the run was made)."""
        self.writer.add_metadata(name=name, data=dict(data))

    def write(self, topic: str, data: bytes, log_time_ns: int) -> None:
        self.writer.add_message(channel_id=self.channels[topic], log_time=log_time_ns,
                                data=data, publish_time=log_time_ns)
        self.counts[topic] += 1
        if self.first_time is None:
            self.first_time = log_time_ns
        self.last_time = max(self.last_time, log_time_ns)

    def flush(self) -> None:
        self.writer.flush()

    def close(self, custom_data: dict[str, str] | None = None) -> pathlib.Path:
        """Write the summary and rosbag2's metadata (``custom_data``: string pairs, shown by
        `ros2 bag info`), rename ``<path>.tmp`` to ``path``."""
        start = self.first_time or 0
        meta = {'version': 9, 'storage_identifier': 'mcap',
                'duration': {'nanoseconds': self.last_time - start},
                'starting_time': {'nanoseconds_since_epoch': start},
                'message_count': sum(self.counts.values()),
                'topics_with_message_count': [
                    {'topic_metadata': self.topics[t], 'message_count': n}
                    for t, n in self.counts.items()],
                'compression_format': '', 'compression_mode': '',
                'relative_file_paths': [self.path.name],
                'files': [{'path': self.path.name, 'starting_time':
                           {'nanoseconds_since_epoch': start},
                           'duration': {'nanoseconds': self.last_time - start},
                           'message_count': sum(self.counts.values())}],
                'custom_data': dict(custom_data or {}), 'ros_distro': 'jazzy'}
        self.writer.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(meta)})
        self.writer.finish()
        self.file.close()
        os.replace(self.tmp, self.path)
        return self.path
