"""The per-period messages as CDR bytes, without rclpy message objects.

Over topics every period carries a SensorSample (robot -> controller), an ActuatorCommand
(controller -> robot) and the ground truth, a RobotState (robot -> recorder, test probes).
rclpy builds a Python message object for each sample it takes and serializes one for each it
publishes: about 15-35 us per message on a small machine, several times the work of reading the
numbers.
These codecs read the numbers straight from the CDR buffer of a raw subscription (numpy views,
no copy) and write a message's bytes into a template whose layout is fixed per robot (its
gauges, accelerometer and elastic coordinates), for a raw publish. The robot's markers (a
MarkerArray of a few hundred points, 30 times a second) are written from numpy arrays: rclpy
would build and convert a Python object per point.

The encoding is what rmw_fastrtps writes for these types (plain CDR, little endian, 4-byte
encapsulation header; each field aligned to its size, up to 8, from the end of the header; an
empty sequence is its length alone). rclpy's serializer appends 4 bytes to a message with an
empty float64 sequence (its size counts an alignment it does not write); readers ignore them,
and these encoders do not write them. Written here, not taken from a library: the one pure-
Python CDR library at hand (rosbags) rejects those 4 bytes (docs/known-issues.md), and a
generic one would cost what is to be saved.
``tests`` compare every field both ways with rclpy.serialization.

Shapes and units as in lambda_msgs (SensorSample.msg, ActuatorCommand.msg, RobotState.msg).
"""
from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

CDR_LE = b'\x00\x01\x00\x00'     # encapsulation: CDR, little endian, no options
_HEADER = 4
_TIME = struct.Struct('<iI')     # builtin_interfaces/Time: sec, nanosec
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_F64 = np.dtype('<f8')
_EMPTY = np.zeros(0, _F64)
_EMPTY.flags.writeable = False


class CdrError(ValueError):
    """Bytes that are not a well-formed message of the expected type."""


def _align(offset: int, size: int) -> int:
    """``offset`` (from the buffer's start) moved to the next multiple of ``size`` counted
    from the end of the encapsulation header."""
    return _HEADER + (offset - _HEADER + size - 1) // size * size


class SensorFields(NamedTuple):
    """A SensorSample's fields: stamp (s, ns), counter, numpy arrays (read-only views of the
    buffer: float64 sled_position (2,), strain (G,), strain_position (G,), drive_force (2,),
    acceleration (0 or 2,); uint8 strain_arm (G,)) and status."""

    sec: int
    nanosec: int
    frame_id: str
    counter: int
    sled_position: np.ndarray
    strain: np.ndarray
    strain_arm: np.ndarray
    strain_position: np.ndarray
    drive_force: np.ndarray
    acceleration: np.ndarray
    status: int


class CommandFields(NamedTuple):
    """An ActuatorCommand's fields: stamp (s, ns), frame_id, state_counter, force (N,) in N
    (read-only view of the buffer)."""

    sec: int
    nanosec: int
    frame_id: str
    state_counter: int
    force: np.ndarray


class StateFields(NamedTuple):
    """A RobotState's fields: stamp (s, ns), frame_id, counter, numpy arrays (read-only views
    of the buffer: float64 sled_position, sled_velocity, joint_angle, joint_rate (2,),
    elastic_position, elastic_velocity (E,), tip_position, tip_velocity (3,: x, y, z),
    applied_force (2,); uint8 elastic_arm (E,)) and status."""

    sec: int
    nanosec: int
    frame_id: str
    counter: int
    sled_position: np.ndarray
    sled_velocity: np.ndarray
    joint_angle: np.ndarray
    joint_rate: np.ndarray
    elastic_position: np.ndarray
    elastic_velocity: np.ndarray
    elastic_arm: np.ndarray
    tip_position: np.ndarray
    tip_velocity: np.ndarray
    applied_force: np.ndarray
    status: int


class _Reader:
    """Fields read in order from a message's bytes. Every refusal names the field
    (``Type.field``) and the check: cut off (the message ends inside the field or its length),
    past the end (a length claims more than the message holds), not a NUL-terminated string."""

    def __init__(self, data: bytes, type_name: str):
        if len(data) < _HEADER + 8:
            raise CdrError(f'{type_name}: {len(data)} bytes, too short for a message')
        if data[:2] != CDR_LE[:2]:
            raise CdrError(f'{type_name}: not little-endian CDR (encapsulation {data[0]} '
                           f'{data[1]}, expected 0 1)')
        self.data, self.p, self.type_name = data, _HEADER, type_name

    def _cut(self, field: str, where: str = '') -> CdrError:
        return CdrError(f'{self.type_name}.{field}: cut off{where} (the message ends at byte '
                        f'{len(self.data)})')

    def _past_end(self, field: str, what: str) -> CdrError:
        return CdrError(f'{self.type_name}.{field}: {what} past the end of the message '
                        f'({len(self.data)} bytes)')

    def header(self) -> tuple[int, int, str]:
        """std_msgs/Header: stamp (s, ns), frame_id. The stamp is inside the minimum size."""
        sec, nanosec = _TIME.unpack_from(self.data, self.p)
        self.p += 8
        n = self.length('header.frame_id')
        start, end = self.p, self.p + n
        if end > len(self.data):
            raise self._past_end('header.frame_id', f'{n} bytes')
        # its one NUL is its last byte (rclpy would read all of a string without one, and
        # up to the first NUL of one with more)
        if self.data.find(b'\0', start, end) != end - 1:
            raise CdrError(f'{self.type_name}.header.frame_id: not a NUL-terminated string '
                           f'({n} bytes)')
        self.p = end
        return sec, nanosec, self.data[start:end - 1].decode('utf-8', 'replace')

    def length(self, field: str) -> int:
        """A sequence's or a string's uint32 length."""
        self.p = _align(self.p, 4)
        try:
            n = _U32.unpack_from(self.data, self.p)[0]
        except struct.error:
            raise self._cut(field, ' in its length') from None
        self.p += 4
        return n

    def u64(self, field: str) -> int:
        self.p = _align(self.p, 8)
        try:
            value = _U64.unpack_from(self.data, self.p)[0]
        except struct.error:
            raise self._cut(field) from None
        self.p += 8
        return value

    def doubles(self, field: str, n: int | None = None) -> np.ndarray:
        """A float64[n] array, or with ``n`` None a float64 sequence (length first)."""
        if n is None:
            n = self.length(field)
            if n == 0:
                return _EMPTY
        self.p = _align(self.p, 8)
        end = self.p + 8 * n
        if end > len(self.data):
            raise self._past_end(field, f'{n} float64')
        values = np.frombuffer(self.data, _F64, n, self.p)
        self.p = end
        return values

    def octets(self, field: str) -> np.ndarray:
        n = self.length(field)
        start, end = self.p, self.p + n
        if end > len(self.data):
            raise self._past_end(field, f'{n} bytes')
        self.p = end
        return np.frombuffer(self.data, np.uint8, n, start)

    def octet(self, field: str) -> int:
        if self.p >= len(self.data):
            raise self._cut(field)
        self.p += 1
        return self.data[self.p - 1]


def decode_sensor_sample(data: bytes) -> SensorFields:
    """A SensorSample's CDR bytes (a raw subscription's) -> its fields. CdrError if malformed."""
    r = _Reader(data, 'SensorSample')
    sec, nanosec, frame_id = r.header()
    counter = r.u64('counter')
    sled = r.doubles('sled_position', 2)
    strain = r.doubles('strain')
    strain_arm = r.octets('strain_arm')
    strain_position = r.doubles('strain_position')
    drive = r.doubles('drive_force', 2)
    acceleration = r.doubles('acceleration')
    return SensorFields(sec, nanosec, frame_id, counter, sled, strain, strain_arm,
                        strain_position, drive, acceleration, r.octet('status'))


def decode_robot_state(data: bytes) -> StateFields:
    """A RobotState's CDR bytes (the 1 kHz ground truth) -> its fields. CdrError if malformed.
    A fraction of rclpy's deserialize_message, which builds a message object."""
    r = _Reader(data, 'RobotState')
    sec, nanosec, frame_id = r.header()
    counter = r.u64('counter')
    pairs = [r.doubles(name, 2) for name in ('sled_position', 'sled_velocity', 'joint_angle',
                                              'joint_rate')]
    elastic = r.doubles('elastic_position'), r.doubles('elastic_velocity')
    arm = r.octets('elastic_arm')
    tip, tip_velocity = r.doubles('tip_position', 3), r.doubles('tip_velocity', 3)
    return StateFields(sec, nanosec, frame_id, counter, *pairs, *elastic, arm, tip,
                       tip_velocity, r.doubles('applied_force', 2), r.octet('status'))


def decode_actuator_command(data: bytes) -> CommandFields:
    """An ActuatorCommand's CDR bytes -> its fields. CdrError if malformed."""
    r = _Reader(data, 'ActuatorCommand')
    sec, nanosec, frame_id = r.header()
    return CommandFields(sec, nanosec, frame_id, r.u64('state_counter'), r.doubles('force'))


class _Template:
    """A message's bytes with a fixed layout; fields written in place at known offsets."""

    def __init__(self, frame_id: str):
        frame = frame_id.encode() + b'\0'
        self.buf = bytearray(CDR_LE + bytes(8) + _U32.pack(len(frame)) + frame)

    def pad_to(self, size: int) -> None:
        self.buf += bytes(_align(len(self.buf), size) - len(self.buf))

    def doubles(self, n: int, sequence: bool) -> int:
        """Room for n float64 (after their length if ``sequence``); their offset."""
        if sequence:
            self.pad_to(4)
            self.buf += _U32.pack(n)
            if n == 0:
                return len(self.buf)
        self.pad_to(8)
        at = len(self.buf)
        self.buf += bytes(8 * n)
        return at

    def u64(self) -> int:
        self.pad_to(8)
        at = len(self.buf)
        self.buf += bytes(8)
        return at


class SensorSampleEncoder:
    """SensorSample bytes for one robot: ``strain_arm`` and ``strain_position`` (G gauges) and
    the accelerometer's ``n_acceleration`` (0 or 2) are fixed; ``encode`` writes the rest."""

    def __init__(self, strain_arm, strain_position, n_acceleration: int,
                 frame_id: str = 'rail'):
        arms, positions = list(strain_arm), [float(x) for x in strain_position]
        if len(arms) != len(positions):
            raise ValueError(f'{len(arms)} gauge arms for {len(positions)} gauge positions')
        t = _Template(frame_id)
        self.n_strain, self.n_acceleration = len(arms), n_acceleration
        self._counter = t.u64()
        self._sled = t.doubles(2, sequence=False)
        self._strain = t.doubles(self.n_strain, sequence=True)
        t.pad_to(4)
        t.buf += _U32.pack(len(arms)) + bytes(arms)
        at = t.doubles(len(positions), sequence=True)
        t.buf[at:at + 8 * len(positions)] = np.asarray(positions, _F64).tobytes()
        self._drive = t.doubles(2, sequence=False)
        self._acceleration = t.doubles(n_acceleration, sequence=True)
        self._status = len(t.buf)
        t.buf += b'\0'
        self.buf = t.buf
        # one view per array field: writing the numbers is a numpy assignment
        self._arrays = {name: np.ndarray((n,), _F64, self.buf, at) for name, n, at in (
            ('sled', 2, self._sled), ('strain', self.n_strain, self._strain),
            ('drive', 2, self._drive),
            ('acceleration', n_acceleration, self._acceleration))}

    def encode(self, sec: int, nanosec: int, counter: int, sled_position, strain,
               drive_force, acceleration, status: int) -> bytes:
        """The message's bytes (a new bytes object; the template is reused)."""
        a = self._arrays
        if len(strain) != self.n_strain or len(acceleration) != self.n_acceleration:
            raise ValueError(f'{len(strain)} strains and {len(acceleration)} accelerations for '
                             f'an encoder of {self.n_strain} and {self.n_acceleration}')
        _TIME.pack_into(self.buf, _HEADER, sec, nanosec)
        _U64.pack_into(self.buf, self._counter, counter)
        a['sled'][:] = sled_position
        a['strain'][:] = strain
        a['drive'][:] = drive_force
        a['acceleration'][:] = acceleration
        self.buf[self._status] = status
        return bytes(self.buf)


class ActuatorCommandEncoder:
    """ActuatorCommand bytes with ``n_force`` forces (2 for the lambda robot)."""

    def __init__(self, n_force: int = 2, frame_id: str = ''):
        t = _Template(frame_id)
        self.n_force = n_force
        self._counter = t.u64()
        self._force = np.ndarray((n_force,), _F64, t.buf, t.doubles(n_force, sequence=True))
        self.buf = t.buf

    def encode(self, sec: int, nanosec: int, state_counter: int, force) -> bytes:
        if len(force) != self.n_force:
            raise ValueError(f'{len(force)} forces for an encoder of {self.n_force}')
        _TIME.pack_into(self.buf, _HEADER, sec, nanosec)
        _U64.pack_into(self.buf, self._counter, state_counter)
        self._force[:] = force
        return bytes(self.buf)


class RobotStateEncoder:
    """RobotState (ground truth) bytes for one robot: ``elastic_arm`` (the arm, 1 or 2, of each
    elastic coordinate) is fixed; ``encode`` writes the rest."""

    def __init__(self, elastic_arm, frame_id: str = 'rail'):
        arms = [int(a) for a in elastic_arm]
        t = _Template(frame_id)
        self.n_elastic = n = len(arms)
        at = {'counter': t.u64()}
        for name in ('sled_position', 'sled_velocity', 'joint_angle', 'joint_rate'):
            at[name] = (t.doubles(2, sequence=False), 2)
        at['elastic_position'] = (t.doubles(n, sequence=True), n)
        at['elastic_velocity'] = (t.doubles(n, sequence=True), n)
        t.pad_to(4)
        t.buf += _U32.pack(n) + bytes(arms)
        # geometry_msgs Point and Vector3: x, y, z; z stays 0 (planar robot)
        at['tip_position'] = (t.doubles(3, sequence=False), 2)
        at['tip_velocity'] = (t.doubles(3, sequence=False), 2)
        at['applied_force'] = (t.doubles(2, sequence=False), 2)
        self._counter = at.pop('counter')
        self._status = len(t.buf)
        t.buf += b'\0'
        self.buf = t.buf
        self._arrays = {name: np.ndarray((size,), _F64, self.buf, offset)
                        for name, (offset, size) in at.items()}

    def encode(self, sec: int, nanosec: int, counter: int, q, qd, tip, tip_velocity,
               applied_force, status: int) -> bytes:
        """q, qd: (4 + E,) [s1, s2, beta1, beta2, elastic...] in m, rad (per s); tip,
        tip_velocity: (2,) m, m/s; applied_force: (2,) N. A new bytes object each call."""
        a = self._arrays
        if len(q) != 4 + self.n_elastic or len(qd) != 4 + self.n_elastic:
            raise ValueError(f'q of {len(q)} and qd of {len(qd)} for an encoder of '
                             f'{4 + self.n_elastic} coordinates')
        _TIME.pack_into(self.buf, _HEADER, sec, nanosec)
        _U64.pack_into(self.buf, self._counter, counter)
        a['sled_position'][:] = q[0:2]
        a['sled_velocity'][:] = qd[0:2]
        a['joint_angle'][:] = q[2:4]
        a['joint_rate'][:] = qd[2:4]
        a['elastic_position'][:] = q[4:]
        a['elastic_velocity'][:] = qd[4:]
        a['tip_position'][:] = tip[:2]
        a['tip_velocity'][:] = tip_velocity[:2]
        a['applied_force'][:] = applied_force
        self.buf[self._status] = status
        return bytes(self.buf)


class MarkerFields(NamedTuple):
    """One visualization_msgs/Marker as the robot's view draws them (action ADD, identity
    orientation, no lifetime, colours per marker, no texture, text or mesh): ``type``
    (Marker.LINE_STRIP, CUBE, ...), ``position`` (3,) m, ``scale`` (3,) m, ``color`` (4,) RGBA
    in [0, 1], ``points`` (N, 3) m (N may be 0)."""

    ns: str
    id: int
    type: int
    position: tuple
    scale: tuple
    color: tuple
    points: np.ndarray


class _Writer:
    """A message's bytes written field by field, each aligned to its size from the end of
    the encapsulation header."""

    _I32 = struct.Struct('<i')

    def __init__(self):
        self.buf = bytearray(CDR_LE)

    def pad_to(self, size: int) -> None:
        self.buf += bytes(_align(len(self.buf), size) - len(self.buf))

    def u32(self, value: int) -> None:
        self.pad_to(4)
        self.buf += _U32.pack(value)

    def i32(self, value: int) -> None:
        self.pad_to(4)
        self.buf += self._I32.pack(value)

    def string(self, text: str) -> None:
        data = text.encode() + b'\0'
        self.u32(len(data))
        self.buf += data

    def doubles(self, values) -> None:
        self.pad_to(8)
        self.buf += np.ascontiguousarray(values, _F64).tobytes()

    def floats(self, values) -> None:
        self.pad_to(4)
        self.buf += np.ascontiguousarray(values, '<f4').tobytes()

    def header(self, sec: int, nanosec: int, frame_id: str) -> None:
        self.pad_to(4)
        self.buf += _TIME.pack(sec, nanosec)
        self.string(frame_id)


def _marker_tail() -> bytes:
    """A marker's fields after its points, all empty: colors, texture_resource, texture
    (header, format, data), uv_coordinates, text, mesh_resource, mesh_file (filename, data),
    mesh_use_embedded_materials. Fields of 4 bytes at most: the same bytes at any offset that
    is a multiple of 4, as the end of the points always is."""
    w = _Writer()
    w.u32(0)
    w.string('')
    w.header(0, 0, '')
    w.string('')
    w.u32(0)
    w.u32(0)
    for _ in range(3):
        w.string('')
    w.u32(0)
    w.buf += b'\0'
    return bytes(w.buf[len(CDR_LE):])


_MARKER_TAIL = _marker_tail()


def encode_marker_array(sec: int, nanosec: int, frame_id: str, markers) -> bytes:
    """A visualization_msgs/MarkerArray's CDR bytes: ``markers`` (MarkerFields), each stamped
    ``sec``, ``nanosec`` in ``frame_id``. rclpy builds one Python object per point and
    converts each: about 0.6 ms for the robot's view (two arms, two sleds, a 300-point trail)."""
    w = _Writer()
    w.u32(len(markers))
    for m in markers:
        w.header(sec, nanosec, frame_id)
        w.string(m.ns)
        for value in (m.id, m.type, 0):         # action ADD
            w.i32(value)
        w.doubles((*m.position, 0.0, 0.0, 0.0, 1.0))     # pose: position, orientation
        w.doubles(m.scale)
        w.floats(m.color)
        w.i32(0)                                # lifetime 0: for ever
        w.u32(0)
        w.buf += b'\0'                          # frame_locked
        points = np.asarray(m.points, _F64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f'marker {m.ns}/{m.id}: points of shape {points.shape}, not (N, 3)')
        w.u32(len(points))
        if len(points):
            w.doubles(points)
        w.buf += _MARKER_TAIL
    return bytes(w.buf)
