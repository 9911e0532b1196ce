"""Reading a recording without ROS: messages decoded from the schemas the MCAP file carries
(mcap-ros2-support), the constants those definitions declare, and the file's metadata records.

No rclpy and no generated message classes (lambda_msgs), so the analysis of a recording runs
in a plain shell with the venv's Python. Decoded messages have the fields of their message
definition as attributes (fixed and unbounded arrays as lists, uint8[] as bytes, nested
messages as objects, builtin_interfaces/Time with ``sec`` and ``nanosec``).
"""
from __future__ import annotations

import pathlib
import re
import struct
from dataclasses import dataclass, field

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory

from .mcap_writer import DELIMITER, PRIMITIVES

MAGIC = b'\x89MCAP0\r\n'
# what a damaged or truncated file raises while it is read
READ_ERRORS = (McapError, EOFError, ValueError, KeyError, IndexError, OSError, struct.error)


class RecordingError(ValueError):
    """A file that cannot be read as a recording: missing, no MCAP, or nothing readable."""


@dataclass
class RecordedMessages:
    """What ``read_messages`` took from a file."""

    messages: dict               # topic -> [(log_time_ns, decoded message)], log-time order
    definitions: dict            # topic -> (schema name, complete ros2msg text)
    undecodable: dict = field(default_factory=dict)   # topic -> messages that did not decode
    damage: str = ''             # why reading stopped before the file's end ('' if it did not)


def check_recording(path) -> pathlib.Path:
    """``path`` as a Path; RecordingError when it is no readable file or no MCAP file."""
    path = pathlib.Path(path)
    if not path.exists():
        raise RecordingError(f'{path}: no such file')
    if not path.is_file():
        raise RecordingError(f'{path}: not a file')
    try:
        with open(path, 'rb') as f:
            head = f.read(len(MAGIC))
    except OSError as error:
        raise RecordingError(f'{path}: cannot be read ({error.strerror})') from None
    if head != MAGIC:
        raise RecordingError(f'{path}: not an MCAP file (it does not start with the MCAP magic)')
    return path


def read_messages(path, topics=None) -> RecordedMessages:
    """The messages of ``topics`` (None: every topic) decoded from the file's own schemas.
    Every topic asked for is a key of ``messages`` (an empty list if it was not recorded). A
    damaged file gives what was read before the damage (``damage`` says why it stopped);
    RecordingError when it is no MCAP file or nothing could be read from it."""
    path = check_recording(path)
    factory = DecoderFactory()
    out = RecordedMessages({t: [] for t in topics or ()}, {})
    decoders = {}
    try:
        with open(path, 'rb') as f:
            for schema, channel, message in _records(f, topics):
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                    if schema is not None:
                        out.definitions[channel.topic] = (schema.name, schema.data.decode())
                decode = decoders[channel.id]
                try:
                    if decode is None:
                        raise ValueError('no ros2msg schema')
                    decoded = decode(message.data)
                except READ_ERRORS:
                    out.undecodable[channel.topic] = out.undecodable.get(channel.topic, 0) + 1
                    continue
                out.messages.setdefault(channel.topic, []).append((message.log_time, decoded))
    except READ_ERRORS as error:
        if not any(out.messages.values()):
            raise RecordingError(f'{path}: not a readable MCAP file '
                                 f'({type(error).__name__}: {error})') from None
        out.damage = f'{type(error).__name__}: {error}'
    return out


def _records(f, topics):
    """(schema, channel, message) of ``topics`` (None: all): through the summary's indexes
    in log-time order, or, when the summary cannot be read (a truncated file's end is no
    footer), from the start in file order up to the damage."""
    wanted = list(topics) if topics is not None else None
    try:
        records = iter(make_reader(f).iter_messages(topics=wanted))
        first = next(records, None)
    except READ_ERRORS:
        f.seek(0)
        yield from NonSeekingReader(f).iter_messages(topics=wanted, log_time_order=False)
        return
    if first is not None:
        yield first
        yield from records


def definition_constants(text: str) -> dict:
    """{NAME: value} of the constants the top-level message of a complete ros2msg definition
    (rosbag2's layout: dependencies after a line of '=') declares, e.g. {'STATUS_FAULT': 2}."""
    out = {}
    for line in text.split(DELIMITER, 1)[0].splitlines():
        m = re.match(r'\s*(\w+)\s+([A-Za-z]\w*)\s*=\s*([^#]*)', line)
        if not m or m[1] not in PRIMITIVES:
            continue
        kind, name, value = m[1], m[2], m[3].strip()
        if kind in ('string', 'wstring'):
            out[name] = value.strip('"\'')
        elif kind == 'bool':
            out[name] = value.lower() in ('true', '1')
        elif kind.startswith('float'):
            out[name] = float(value)
        else:
            try:
                out[name] = int(value, 0)
            except ValueError:
                out[name] = int(value)          # int('010', 0) refuses leading zeros
    return out


def metadata_records(path) -> dict:
    """{name: {key: value}} of the file's MCAP metadata records; {} for a file without a
    summary (a recorder that was killed)."""
    with open(check_recording(path), 'rb') as f:
        try:
            return {r.name: dict(r.metadata) for r in make_reader(f).iter_metadata()}
        except READ_ERRORS:
            return {}
