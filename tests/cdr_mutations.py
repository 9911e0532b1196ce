"""Structured mutations of the loop messages' CDR bytes, for fuzzing their decoders
(lambda_common.cdr) and the nodes that take them raw: valid messages of random sizes, then one
mutation each that aims at what a decoder must check (a sequence's or string's length set to
a value that claims too much or too little, the message cut off or extended, the frame_id's
NUL moved or removed, random bytes). Seeded: the same cases in every run.

A plain seeded loop rather than hypothesis: thousands of cases are needed to reach every check
of three decoders, with a count of the refusals by reason; shrinking would not help there."""
from __future__ import annotations

import random
from collections import Counter
from collections.abc import Callable, Iterator

from rclpy.serialization import serialize_message

from lambda_common import cdr
from lambda_msgs.msg import ActuatorCommand, RobotState, SensorSample

# the decoders' refusals, by the check that made them (cdr._Reader's messages)
REASONS = {'too short': 'too short for a message', 'encapsulation': 'not little-endian CDR',
           'length cut off': 'cut off in its length', 'cut off': 'cut off',
           'past the end': 'past the end of the message',
           'string': 'not a NUL-terminated string'}


def reason(error: cdr.CdrError) -> str:
    """Which check refused (a REASONS key)."""
    text = str(error)
    return next(key for key, words in REASONS.items() if words in text)


def _frame_id(rng: random.Random) -> str:
    return rng.choice(['', 'rail', 'r' * rng.randrange(1, 40)])


def sensor_sample(rng: random.Random) -> bytes:
    gauges = rng.randrange(0, 8)
    m = SensorSample(counter=rng.randrange(2 ** 40), sled_position=[rng.uniform(-1, 1)] * 2,
                     strain=[rng.gauss(0, 1e-4) for _ in range(gauges)],
                     strain_arm=[rng.choice([1, 2]) for _ in range(gauges)],
                     strain_position=[rng.random() for _ in range(gauges)],
                     drive_force=[rng.uniform(-60, 60)] * 2,
                     acceleration=[rng.gauss(0, 1) for _ in range(rng.randrange(0, 3))])
    m.header.frame_id = _frame_id(rng)
    return serialize_message(m)


def robot_state(rng: random.Random) -> bytes:
    n = rng.randrange(0, 7)
    m = RobotState(counter=rng.randrange(2 ** 40), elastic_position=[rng.random()] * n,
                   elastic_velocity=[rng.random()] * n,
                   elastic_arm=[rng.choice([1, 2]) for _ in range(n)])
    m.header.frame_id = _frame_id(rng)
    return serialize_message(m)


def actuator_command(rng: random.Random) -> bytes:
    m = ActuatorCommand(state_counter=rng.randrange(2 ** 40),
                        force=[rng.uniform(-60, 60) for _ in range(rng.choice([2, 2, 2, 0, 1, 3]))])
    m.header.frame_id = _frame_id(rng)
    return serialize_message(m)


MESSAGES = {'SensorSample': (sensor_sample, cdr.decode_sensor_sample),
            'RobotState': (robot_state, cdr.decode_robot_state),
            'ActuatorCommand': (actuator_command, cdr.decode_actuator_command)}


def length_offsets(data: bytes, decode: Callable) -> list[int]:
    """Byte offsets of the uint32 lengths (sequences, strings) the decoder reads in ``data``."""
    offsets = []
    read = cdr._Reader.length

    def recording(self, field):
        offsets.append(cdr._align(self.p, 4))
        return read(self, field)
    cdr._Reader.length = recording
    try:
        decode(data)
    finally:
        cdr._Reader.length = read
    return offsets


def mutate(data: bytes, offsets: list[int], rng: random.Random) -> tuple[str, bytes]:
    """One mutation of a valid message's bytes: (its kind, the bytes)."""
    b = bytearray(data)
    kind = rng.choice(['length', 'length', 'length', 'truncate', 'extend', 'string', 'bytes'])
    if kind == 'length' and offsets:
        at = rng.choice(offsets)
        old = int.from_bytes(b[at:at + 4], 'little')
        new = rng.choice([0, 1, old + 1, old + rng.randrange(1, 64), old - 1 if old else 7,
                          len(b), 2 ** 31, 2 ** 32 - 1, rng.randrange(2 ** 32)])
        b[at:at + 4] = (new % 2 ** 32).to_bytes(4, 'little')
    elif kind == 'truncate':
        b = b[:rng.randrange(0, len(b))]
    elif kind == 'extend':
        b += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 16)))
    elif kind == 'string' and offsets:
        start = offsets[0] + 4                  # the first length: header.frame_id's
        n = int.from_bytes(b[offsets[0]:start], 'little')
        if n:
            b[start + rng.randrange(n)] = rng.choice([0, ord('x')])   # a NUL moved or gone
        else:
            kind = 'bytes'
    if kind == 'bytes' or (kind in ('length', 'string') and not offsets):
        kind = 'bytes'
        for _ in range(rng.randrange(1, 5)):
            b[rng.randrange(len(b))] = rng.randrange(256)
    return kind, bytes(b)


def cases(name: str, count: int, seed: int = 2026) -> Iterator[tuple[str, bytes]]:
    """``count`` mutated messages of type ``name`` (a MESSAGES key): (mutation kind, bytes)."""
    rng = random.Random(f'{seed}-{name}')
    make, decode = MESSAGES[name]
    for _ in range(count):
        data = make(rng)
        yield mutate(data, length_offsets(data, decode), rng)


def outcomes(name: str, count: int) -> Counter:
    """Each case decoded: Counter of 'accepted' and the refusals by reason (REASONS keys);
    anything but a CdrError is raised."""
    decode = MESSAGES[name][1]
    seen = Counter()
    for _, data in cases(name, count):
        try:
            decode(data)
        except cdr.CdrError as error:
            seen[reason(error)] += 1
        else:
            seen['accepted'] += 1
    return seen


__all__ = ['MESSAGES', 'REASONS', 'cases', 'outcomes', 'reason']
