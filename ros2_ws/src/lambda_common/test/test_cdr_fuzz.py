"""Structured mutation fuzzing of the CDR decoders (a seeded generator, 10000 cases per decoder):
valid messages of varied content serialized by rclpy, then a length, the frame_id, a float or
a bit mutated, the bytes truncated in every kind of place or extended. A decoder returns the
fields rclpy reads from the same bytes, or refuses them with a CdrError that names the field
and the check, never another exception. Random bytes rarely get past the encapsulation header
and the stamp; these do: every refusal of the decoders, and with it every length check, is
reached, and the counts by mutation and reason are printed (pytest -s).

Not hypothesis: measured on a 2-vCPU VM, its generation cost 2 ms a case (six times the
decoding and rclpy's work), it spent 628 of 3000 cases on one message (it mutates the
examples it has), and it draws constants from the project modules already imported, so the
cases differed between this file alone and with other test files. Case i is
``random.Random(i)``: the same cases in any run, each a new message, every mutation and field
alike often."""
import array
import collections
import json
import random
import re
import struct
import time
from operator import attrgetter
from typing import NamedTuple

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from lambda_common.cdr import (
    CdrError,
    decode_actuator_command,
    decode_robot_state,
    decode_sensor_sample,
)
from lambda_msgs.msg import ActuatorCommand, RobotState, SensorSample

CASES = 10000            # per decoder: a few seconds of CPU each on a small machine
SLOWEST_DECODE = 0.25    # s of CPU: no decode may cost what a claimed length would


class Spec(NamedTuple):
    """A decoder, its message type and the type's fields in order: (name in the decoder's
    result, attribute path in the rclpy message, CDR kind)."""

    name: str
    decode: object
    msg_type: type
    fields: tuple


HEADER = (('sec', 'header.stamp.sec', 'i32'), ('nanosec', 'header.stamp.nanosec', 'u32'),
          ('frame_id', 'header.frame_id', 'string'))
SENSOR = Spec('SensorSample', decode_sensor_sample, SensorSample, HEADER + (
    ('counter', 'counter', 'u64'), ('sled_position', 'sled_position', 'f64[2]'),
    ('strain', 'strain', 'f64[]'), ('strain_arm', 'strain_arm', 'u8[]'),
    ('strain_position', 'strain_position', 'f64[]'),
    ('drive_force', 'drive_force', 'f64[2]'), ('acceleration', 'acceleration', 'f64[]'),
    ('status', 'status', 'u8')))
COMMAND = Spec('ActuatorCommand', decode_actuator_command, ActuatorCommand, HEADER + (
    ('state_counter', 'state_counter', 'u64'), ('force', 'force', 'f64[]')))
STATE = Spec('RobotState', decode_robot_state, RobotState, HEADER + (
    ('counter', 'counter', 'u64'), ('sled_position', 'sled_position', 'f64[2]'),
    ('sled_velocity', 'sled_velocity', 'f64[2]'), ('joint_angle', 'joint_angle', 'f64[2]'),
    ('joint_rate', 'joint_rate', 'f64[2]'), ('elastic_position', 'elastic_position', 'f64[]'),
    ('elastic_velocity', 'elastic_velocity', 'f64[]'), ('elastic_arm', 'elastic_arm', 'u8[]'),
    ('tip_position', 'tip_position', 'f64[3]'), ('tip_velocity', 'tip_velocity', 'f64[3]'),
    ('applied_force', 'applied_force', 'f64[2]'), ('status', 'status', 'u8')))
SPECS = (SENSOR, COMMAND, STATE)

# kind: element size (also its alignment), numpy dtype of an array, fixed length
KINDS = {'i32': (4, None, None), 'u32': (4, None, None), 'u64': (8, None, None),
         'u8': (1, None, None), 'string': (1, None, None), 'f64[2]': (8, '<f8', 2),
         'f64[3]': (8, '<f8', 3),          # geometry_msgs Point, Vector3: x, y, z
         'f64[]': (8, '<f8', None), 'u8[]': (1, 'u1', None)}
RANGES = {'i32': (-2 ** 31, 2 ** 31 - 1), 'u32': (0, 2 ** 32 - 1), 'u64': (0, 2 ** 64 - 1),
          'u8': (0, 255)}
SEQUENCES = ('string', 'f64[]', 'u8[]')     # a uint32 length first


class Field(NamedTuple):
    """Where one field of a serialized message lies: from ``start`` (the end of the field
    before: its alignment padding included) to ``end``; its uint32 length at ``length_at``
    (sequences and strings); ``count`` elements of ``size`` bytes from ``data_at``."""

    path: str
    kind: str
    start: int
    length_at: int | None
    data_at: int
    count: int
    size: int
    end: int


def align(p: int, size: int) -> int:
    """CDR alignment, counted from the end of the 4-byte encapsulation header."""
    return 4 + -(-(p - 4) // size) * size


def layout(spec: Spec, msg) -> list[Field]:
    """The fields' places in the message's bytes, from its own lengths (not from the bytes:
    the decoder's reading is what is tested)."""
    fields, p = [Field('encapsulation', 'header', 0, None, 0, 4, 1, 4)], 4
    for _, path, kind in spec.fields:
        start, length_at, size = p, None, KINDS[kind][0]
        if kind in SEQUENCES:
            length_at = p = align(p, 4)
            p += 4
            value = attrgetter(path)(msg)
            count = len(value.encode()) + 1 if kind == 'string' else len(value)
            if count:
                p = align(p, size)
        else:
            count = KINDS[kind][2] or 1
            p = align(p, size)
        fields.append(Field(path, kind, start, length_at, p, count, size, p + count * size))
        p += count * size
    return fields


NAN_PAYLOAD = struct.unpack('<d', struct.pack('<Q', 0xFFF8_0000_0000_0123))[0]
SPECIAL_FLOATS = (float('nan'), NAN_PAYLOAD, float('inf'), float('-inf'), -0.0, 5e-324, 1e308,
                  -1e308)
LENGTHS = ('0', 'true - 1', 'true + 1', 'what fits', 'what fits + 1', '2^31', '2^32 - 1',
           'negative', 'any')
CUTS = ('at a field', 'in padding', 'in a length', 'in content', 'one byte short',
        'in the extra bytes')
MUTATIONS = (('valid', 'trailing bytes', 'flip encapsulation', 'flip options', 'flip payload',
              'frame_id without NUL', 'frame_id with inner NUL', 'frame_id not UTF-8')
             + tuple(f'length {v}' for v in LENGTHS) + tuple(f'truncate {c}' for c in CUTS)
             + ('float NaN, inf, -0.0, denormal or 1e308',))
# what must be read (and read as rclpy reads it)
MUST_ACCEPT = ('valid', 'trailing bytes', 'flip options', 'frame_id not UTF-8', 'float',
               'truncate in the extra bytes')


def cut_ranges(kind: str, fields: list[Field], size: int) -> list[tuple[int, int]]:
    """Where a truncation of this position class may cut, per field: (first, last) length
    of what is kept."""
    if kind == 'truncate in the extra bytes':       # those rclpy writes after the last field
        return [(fields[-1].end, size - 1)] if size > fields[-1].end else []
    if kind == 'truncate one byte short':           # of the last field
        return [(fields[-1].end - 1, fields[-1].end - 1)]
    ranges = []
    for f in fields:
        head = f.data_at if f.length_at is None else f.length_at
        in_length = (1, 0) if f.length_at is None else (head + 1, head + 4)
        ranges.append({'truncate at a field': (f.start, f.start),
                       'truncate in padding': (f.start + 1, head),
                       'truncate in a length': in_length,
                       'truncate in content': (f.data_at + 1, f.end - 1)}[kind])
    return [(a, b) for a, b in ranges if a <= b]


def applies(kind: str, fields: list[Field], size: int) -> bool:
    """Whether the message has what the mutation changes."""
    if kind.startswith('float'):
        return any(f.kind.startswith('f64') and f.count for f in fields)
    return not kind.startswith('truncate') or bool(cut_ranges(kind, fields, size))


class Case(NamedTuple):
    kind: str
    data: bytes


# every length modulo 8 (the padding after it), multi-byte UTF-8, and a long one
FRAME_IDS = ('', 'r', 'ra', 'rai', 'rail', 'rail1', 'rail12', 'rail123', 'ü', 'gauge→', '🙂',
             'f' * 300)
SIZES = (0, 1, 2, 3, 4, 5, 6, 17, 300)        # array lengths: empty, short, long


def between(rng: random.Random, low: int, high: int, *edges: int) -> int:
    """An integer in [low, high]: one of its ends (or ``edges``) as often as any other."""
    return rng.choice((low, high, *edges)) if rng.random() < 0.5 else rng.randint(low, high)


def messages(rng: random.Random, spec: Spec):
    """A message of ``spec``'s type: stamp, counter and status anywhere in their ranges (0 and
    their ends as often as not), a frame id of FRAME_IDS, arrays of SIZES of random bits
    (floats of every scale, NaN among them)."""
    msg = spec.msg_type()
    for _, path, kind in spec.fields:
        owner, _, name = path.rpartition('.')
        if kind in RANGES:
            value = between(rng, *RANGES[kind], 0)
        elif kind == 'string':
            value = rng.choice(FRAME_IDS)
        elif kind == 'u8[]':
            value = array.array('B', rng.randbytes(rng.choice(SIZES)))
        elif kind == 'f64[2]':
            value = np.frombuffer(rng.randbytes(16), '<f8').copy()
        elif kind == 'f64[3]':
            x, y, z = struct.unpack('<3d', rng.randbytes(24))
            value = type(attrgetter(path)(msg))(x=x, y=y, z=z)
        else:
            value = array.array('d', rng.randbytes(8 * rng.choice(SIZES)))
        setattr(attrgetter(owner)(msg) if owner else msg, name, value)
    return msg


def serialized(msg, fields: list[Field]) -> bytearray:
    """rclpy's bytes of the message with their padding zeroed: rclpy leaves it unwritten
    (whatever its buffer held), and a frame_id whose length is mutated ends in it, so the
    cases would differ from run to run."""
    data = serialize_message(msg)
    # rclpy writes up to 12 bytes more with empty float64 sequences: its size counts the
    # alignment of data it does not write (cdr.py)
    assert fields[-1].end <= len(data) <= fields[-1].end + 12
    out = bytearray(len(data))
    for f in fields:
        if f.length_at is not None:
            out[f.length_at:f.length_at + 4] = data[f.length_at:f.length_at + 4]
        out[f.data_at:f.end] = data[f.data_at:f.end]
    return out


def mutated(rng: random.Random, spec: Spec) -> Case:
    """A valid message's bytes with one mutation of MUTATIONS (the next one that applies to
    the message: a float needs a float, a truncation a place of its class)."""
    msg = messages(rng, spec)
    fields = layout(spec, msg)
    data = serialized(msg, fields)
    i = rng.randrange(len(MUTATIONS))
    while not applies(MUTATIONS[i], fields, len(data)):
        i = (i + 1) % len(MUTATIONS)
    kind = MUTATIONS[i]
    frame = next(f for f in fields if f.kind == 'string')
    if kind == 'trailing bytes':
        data += rng.randbytes(between(rng, 1, 64))
    elif kind.startswith('flip'):
        first, last = {'flip encapsulation': (0, 1), 'flip options': (2, 3),
                       'flip payload': (4, len(data) - 1)}[kind]
        data[between(rng, first, last)] ^= 1 << rng.randrange(8)
    elif kind == 'frame_id without NUL':
        data[frame.end - 1] = ord('x')
    elif kind.startswith('frame_id'):
        if frame.count == 1:            # empty: one character to spoil
            msg.header.frame_id = 'a'
            fields = layout(spec, msg)
            data = serialized(msg, fields)
            frame = next(f for f in fields if f.kind == 'string')
        data[between(rng, frame.data_at, frame.end - 2)] = \
            0 if kind == 'frame_id with inner NUL' else 0xFF
    elif kind.startswith('length'):
        f = rng.choice([f for f in fields if f.length_at is not None])
        fits = (len(data) - align(f.length_at + 4, f.size)) // f.size
        n = {'0': 0, 'true - 1': f.count - 1, 'true + 1': f.count + 1, 'what fits': fits,
             'what fits + 1': fits + 1, '2^31': 2 ** 31, '2^32 - 1': 2 ** 32 - 1,
             'negative': -between(rng, 1, 8),
             'any': between(rng, 0, 2 ** 32 - 1)}[kind[len('length '):]]
        data[f.length_at:f.length_at + 4] = struct.pack('<I', n % 2 ** 32)
    elif kind.startswith('truncate'):
        data = data[:between(rng, *rng.choice(cut_ranges(kind, fields, len(data))))]
    elif kind.startswith('float'):
        f = rng.choice([f for f in fields if f.kind.startswith('f64') and f.count])
        at = f.data_at + 8 * between(rng, 0, f.count - 1)
        data[at:at + 8] = struct.pack('<d', rng.choice(SPECIAL_FLOATS))
    return Case(kind, bytes(data))


def read_by_rclpy(spec: Spec, data: bytes):
    """rclpy's message from the bytes, None if it refuses them."""
    try:
        return deserialize_message(data, spec.msg_type)
    except RuntimeError:            # rclpy's RMWError
        return None


def check_fields(spec: Spec, got, expected, where: str) -> None:
    """The decoder's fields have their declared types and lengths and equal rclpy's message
    (floats bit for bit: NaN payloads included)."""
    assert got._fields == tuple(name for name, _, _ in spec.fields)
    for name, path, kind in spec.fields:
        value, want = getattr(got, name), attrgetter(path)(expected)
        if kind == 'f64[3]':
            want = (want.x, want.y, want.z)
        _, dtype, fixed = KINDS[kind]
        what = f'{where}: {name}'
        if dtype:
            assert isinstance(value, np.ndarray) and value.dtype == np.dtype(dtype), what
            assert value.ndim == 1 and (fixed is None or len(value) == fixed), what
            assert value.tobytes() == np.asarray(want, dtype).tobytes(), what
        elif kind == 'string':
            assert type(value) is str and value == want, what
        else:
            low, high = RANGES[kind]
            assert type(value) is int and low <= value <= high and value == want, what


def reasons(spec: Spec) -> set[str]:
    """Every refusal the decoder has (numbers as N): a length check of every field."""
    t = spec.name
    out = {f'{t}: N bytes, too short for a message',
           f'{t}: not little-endian CDR (encapsulation N N, expected N N)'}
    for _, path, kind in spec.fields:
        f = f'{t}.{path}'
        if kind in SEQUENCES:
            out.add(f'{f}: cut off in its length (the message ends at byte N)')
        if kind == 'string':
            out |= {f'{f}: N bytes past the end of the message (N bytes)',
                    f'{f}: not a NUL-terminated string (N bytes)'}
        elif kind == 'u8[]':
            out.add(f'{f}: N bytes past the end of the message (N bytes)')
        elif kind.startswith('f64'):
            out.add(f'{f}: N float64 past the end of the message (N bytes)')
        elif kind in ('u64', 'u8'):
            out.add(f'{f}: cut off (the message ends at byte N)')
    return out


# stricter than rclpy on purpose: it also reads big-endian CDR, and a frame_id without its
# NUL (all of it) or with one inside (up to it)
STRICTER = ('not little-endian CDR', 'not a NUL-terminated string')


@pytest.mark.parametrize('spec', SPECS, ids=lambda s: s.name)
def test_mutated_messages_are_read_as_rclpy_reads_them_or_refused_with_the_reason(spec):
    """Each case read as rclpy reads it, or refused for a reason of the decoder's (and not
    where it must be read, nor where rclpy reads it unless on purpose); over all cases every
    mutation made and every reason given: each length check reached."""
    outcomes = collections.Counter()
    slowest = 0.0
    known = reasons(spec)
    for i in range(CASES):
        case = mutated(random.Random(i), spec)
        where = f'case {i} ({case.kind}, mutated(random.Random({i}), {spec.name}))'
        started = time.thread_time()        # CPU time: a loaded machine does not count
        try:
            got, reason = spec.decode(case.data), None
        except CdrError as error:
            got, reason = None, str(error)
        slowest = max(slowest, time.thread_time() - started)
        expected = read_by_rclpy(spec, case.data)
        if got is not None:
            assert expected is not None, f'{where}: read what rclpy refuses'
            check_fields(spec, got, expected, where)
            outcomes[case.kind, 'accepted'] += 1
            continue
        key = re.sub(r'\b\d+\b', 'N', reason)
        assert key in known, f'{where}: {reason}'
        assert not case.kind.startswith(MUST_ACCEPT), f'{where}: {reason}'
        assert expected is None or any(s in reason for s in STRICTER), \
            f'{where}: refused what rclpy reads: {reason}'
        outcomes[case.kind, key] += 1

    by_kind = collections.defaultdict(dict)
    for (kind, outcome), n in sorted(outcomes.items()):
        by_kind[kind][outcome] = n
    by_reason = collections.Counter()
    for (_, outcome), n in outcomes.items():
        by_reason[outcome] += n
    print(f'\nreliability cdr fuzz {spec.name}: ' + json.dumps(
        {'cases': sum(outcomes.values()), 'slowest decode (s CPU)': round(slowest, 5),
         'by reason': dict(by_reason.most_common()), 'by mutation': by_kind}))
    assert set(by_kind) == set(MUTATIONS)
    assert known - set(by_reason) == set(), 'checks the fuzzer never reached'
    assert slowest < SLOWEST_DECODE


def with_frame_id(spec: Spec, frame: bytes) -> bytes:
    """A valid message's bytes with ``frame`` written over its frame_id (of that length)."""
    msg = spec.msg_type()
    msg.header.frame_id = 'x' * (len(frame) - 1)
    data = bytearray(serialize_message(msg))
    data[16:16 + len(frame)] = frame
    return bytes(data)


@pytest.mark.parametrize('spec', SPECS, ids=lambda s: s.name)
@pytest.mark.parametrize('frame, rclpy_reads', [(b'railx', 'railx'), (b'ra\0l\0', 'ra')])
def test_a_frame_id_that_is_not_one_nul_terminated_string_is_refused(spec, frame, rclpy_reads):
    """Found by the fuzzer: the decoders took a frame_id's last byte for its NUL without
    looking at it, so one without a NUL was read a character short ('rail' where rclpy reads
    'railx') and one with a NUL inside was read past it (rclpy stops there): a wrong frame_id,
    silently. Refused now, as a frame_id of length 0 already was."""
    data = with_frame_id(spec, frame)
    assert deserialize_message(data, spec.msg_type).header.frame_id == rclpy_reads
    with pytest.raises(CdrError, match=rf'^{spec.name}\.header\.frame_id: not a NUL-terminated '
                                       r'string \(5 bytes\)$'):
        spec.decode(data)
    assert spec.decode(with_frame_id(spec, b'rail\0')).frame_id == 'rail'
