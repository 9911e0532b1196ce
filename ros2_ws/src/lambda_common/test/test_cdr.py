"""The loop messages' CDR codecs against rclpy's own serializer, both ways, and malformed bytes
refused with a clear error."""
import numpy as np
import pytest
from geometry_msgs.msg import Point
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from lambda_common.cdr import (
    ActuatorCommandEncoder,
    CdrError,
    MarkerFields,
    RobotStateEncoder,
    SensorSampleEncoder,
    decode_actuator_command,
    decode_robot_state,
    decode_sensor_sample,
    encode_marker_array,
)
from lambda_msgs.msg import ActuatorCommand, RobotState, SensorSample


def sensor_sample(rng, gauges: int, accelerations: int) -> SensorSample:
    m = SensorSample()
    m.header.frame_id = 'rail'
    m.header.stamp.sec, m.header.stamp.nanosec = int(rng.integers(-2**31, 2**31)), 999_999_999
    m.counter = 2 ** 40 + int(rng.integers(0, 1000))
    m.sled_position = rng.normal(size=2)
    m.strain = rng.normal(size=gauges).tolist()
    m.strain_arm = [int(a) for a in rng.integers(1, 3, gauges)]
    m.strain_position = rng.random(gauges).tolist()
    m.drive_force = rng.normal(size=2) * 50
    m.acceleration = rng.normal(size=accelerations).tolist()
    m.status = SensorSample.STATUS_DRIVES_OFF
    return m


@pytest.mark.parametrize('gauges, accelerations', [(6, 2), (6, 0), (0, 0), (3, 2), (1, 0)])
def test_sensor_sample_both_ways(gauges, accelerations):
    rng = np.random.default_rng(gauges * 10 + accelerations)
    m = sensor_sample(rng, gauges, accelerations)
    f = decode_sensor_sample(serialize_message(m))
    assert (f.sec, f.nanosec, f.frame_id, f.counter, f.status) == (
        m.header.stamp.sec, m.header.stamp.nanosec, 'rail', m.counter, m.status)
    for name in ('sled_position', 'strain', 'strain_arm', 'strain_position', 'drive_force',
                 'acceleration'):
        assert np.array_equal(getattr(f, name), np.asarray(getattr(m, name))), name
    encoder = SensorSampleEncoder(m.strain_arm, m.strain_position, accelerations)
    data = encoder.encode(m.header.stamp.sec, m.header.stamp.nanosec, m.counter,
                          m.sled_position, m.strain, m.drive_force, m.acceleration, m.status)
    assert deserialize_message(data, SensorSample) == m
    # the encoder's template is reused: a second sample does not keep the first's numbers
    m2 = sensor_sample(rng, gauges, accelerations)
    m2.strain_arm, m2.strain_position = m.strain_arm, m.strain_position
    data2 = encoder.encode(m2.header.stamp.sec, m2.header.stamp.nanosec, m2.counter,
                           m2.sled_position, m2.strain, m2.drive_force, m2.acceleration,
                           m2.status)
    assert deserialize_message(data2, SensorSample) == m2
    assert deserialize_message(data, SensorSample) == m        # bytes already returned stay


def test_actuator_command_both_ways():
    c = ActuatorCommand(state_counter=2 ** 33 + 5, force=[12.5, -60.0])
    c.header.stamp.sec, c.header.stamp.nanosec = 17, 250_000_000
    f = decode_actuator_command(serialize_message(c))
    assert (f.sec, f.nanosec, f.frame_id, f.state_counter) == (17, 250_000_000, '', c.state_counter)
    assert list(f.force) == [12.5, -60.0]
    data = ActuatorCommandEncoder().encode(17, 250_000_000, c.state_counter, (12.5, -60.0))
    assert deserialize_message(data, ActuatorCommand) == c
    # what a fuzzed command may carry (any length, NaN) is decoded as sent, judged later
    odd = ActuatorCommand(state_counter=1, force=[float('nan')] * 5)
    assert np.isnan(decode_actuator_command(serialize_message(odd)).force).sum() == 5


def test_malformed_bytes_are_refused_with_the_reason():
    good = serialize_message(sensor_sample(np.random.default_rng(0), 6, 2))
    with pytest.raises(CdrError, match='not little-endian CDR'):
        decode_sensor_sample(b'\x00\x00\x00\x00' + good[4:])     # big endian
    for cut in (3, 20, 60, len(good) - 1):
        with pytest.raises(CdrError, match='SensorSample'):
            decode_sensor_sample(good[:cut])
    huge = bytearray(serialize_message(ActuatorCommand(force=[1.0, 2.0])))
    huge[28:32] = (2 ** 31).to_bytes(4, "little")     # the force sequence's length
    with pytest.raises(CdrError, match='float64 past the end'):
        decode_actuator_command(bytes(huge))
    with pytest.raises(ValueError, match='strains'):
        SensorSampleEncoder([1, 2], [0.1, 0.2], 2).encode(0, 0, 0, (0, 0), [1.0], (0, 0),
                                                          (0, 0), 0)
    with pytest.raises(ValueError, match='gauge arms'):
        SensorSampleEncoder([1, 2], [0.1], 0)
    with pytest.raises(ValueError, match='coordinates'):
        RobotStateEncoder([1, 2]).encode(0, 0, 0, np.zeros(5), np.zeros(6), (0, 0), (0, 0),
                                         (0, 0), 0)


@pytest.mark.parametrize('elastic', [6, 1, 0])
def test_robot_state_written_as_rclpy_reads_it(elastic):
    rng = np.random.default_rng(elastic)
    arms = [int(a) for a in rng.integers(1, 3, elastic)]
    encoder = RobotStateEncoder(arms)

    def check(sec):
        q, qd = rng.normal(size=4 + elastic), rng.normal(size=4 + elastic)
        tip, tip_velocity, force = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
        data = encoder.encode(sec, 999_999_999, 2 ** 40 + sec, q, qd, tip, tip_velocity,
                              tuple(force), RobotState.STATUS_WATCHDOG)
        m = deserialize_message(data, RobotState)
        assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id, m.counter,
                m.status) == (sec, 999_999_999, 'rail', 2 ** 40 + sec, RobotState.STATUS_WATCHDOG)
        for name, value in (('sled_position', q[:2]), ('sled_velocity', qd[:2]),
                            ('joint_angle', q[2:4]), ('joint_rate', qd[2:4]),
                            ('elastic_position', q[4:]), ('elastic_velocity', qd[4:]),
                            ('applied_force', force)):
            assert np.array_equal(np.asarray(getattr(m, name)), value), name
        assert list(m.elastic_arm) == arms
        assert (m.tip_position.x, m.tip_position.y, m.tip_position.z) == (*tip, 0.0)
        assert (m.tip_velocity.x, m.tip_velocity.y, m.tip_velocity.z) == (*tip_velocity, 0.0)
        return data, m

    first, m = check(-7)
    check(12)                     # the template reused: the bytes returned before stay
    assert deserialize_message(first, RobotState) == m


@pytest.mark.parametrize('elastic', [6, 1, 0])
def test_robot_state_read_as_rclpy_reads_it(elastic):
    """rclpy's RobotState bytes (its own serializer, a frame id of any length) decoded field
    by field, floats bit for bit."""
    rng = np.random.default_rng(10 + elastic)
    m = RobotState(counter=2 ** 63 + elastic, status=RobotState.STATUS_FAULT,
                   elastic_arm=[int(a) for a in rng.integers(1, 3, elastic)])
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = -3, 7, 'r' * elastic
    for name in ('sled_position', 'sled_velocity', 'joint_angle', 'joint_rate',
                 'applied_force'):
        setattr(m, name, rng.normal(size=2))
    elastic_position = rng.normal(size=elastic)
    elastic_position[:1] = np.nan
    m.elastic_position, m.elastic_velocity = elastic_position, rng.normal(size=elastic)
    m.tip_position.x, m.tip_position.y, m.tip_position.z = rng.normal(size=3)
    m.tip_velocity.x, m.tip_velocity.y, m.tip_velocity.z = rng.normal(size=3)
    f = decode_robot_state(serialize_message(m))
    assert (f.sec, f.nanosec, f.frame_id, f.counter, f.status) == (
        -3, 7, 'r' * elastic, 2 ** 63 + elastic, RobotState.STATUS_FAULT)
    for name in ('sled_position', 'sled_velocity', 'joint_angle', 'joint_rate',
                 'elastic_position', 'elastic_velocity', 'applied_force'):
        assert getattr(f, name).tobytes() == np.asarray(getattr(m, name), '<f8').tobytes(), name
    assert f.elastic_arm.tolist() == list(m.elastic_arm)
    for name in ('tip_position', 'tip_velocity'):
        v = getattr(m, name)
        assert getattr(f, name).tolist() == [v.x, v.y, v.z], name
    exact = RobotStateEncoder(m.elastic_arm).encode(   # no bytes after the status
        0, 0, 1, np.zeros(4 + elastic), np.zeros(4 + elastic), (0, 0), (0, 0), (0, 0), 0)
    with pytest.raises(CdrError, match='RobotState.applied_force: 2 float64 past the end'):
        decode_robot_state(exact[:-9])


@pytest.mark.parametrize('points', [(12, 0, 300), (0, 1, 2), ()])
def test_marker_array_reads_back_as_the_markers_rclpy_builds(points):
    rng = np.random.default_rng(len(points))
    fields = [MarkerFields(f'ns{i}', 10 * i - 3, (Marker.LINE_STRIP, Marker.CUBE)[i % 2],
                           tuple(rng.normal(size=3)), tuple(rng.random(3)),
                           tuple(rng.random(4).astype(np.float32)), rng.normal(size=(n, 3)))
              for i, n in enumerate(points)]
    expected = MarkerArray()
    for f in fields:
        m = Marker(ns=f.ns, id=f.id, type=f.type, action=Marker.ADD)
        m.header.frame_id = 'rail'
        m.header.stamp.sec, m.header.stamp.nanosec = -5, 999_999_999
        m.pose.position.x, m.pose.position.y, m.pose.position.z = f.position
        m.pose.orientation.w = 1.0
        m.scale.x, m.scale.y, m.scale.z = f.scale
        m.color.r, m.color.g, m.color.b, m.color.a = (float(c) for c in f.color)
        m.points = [Point(x=x, y=y, z=z) for x, y, z in f.points]
        expected.markers.append(m)
    data = encode_marker_array(-5, 999_999_999, 'rail', fields)
    assert deserialize_message(data, MarkerArray) == expected
    # the same layout (rclpy leaves its padding bytes unwritten: lengths, not bytes)
    assert len(data) == len(serialize_message(expected))


def test_marker_points_of_another_shape_are_refused():
    with pytest.raises(ValueError, match=r'ns/1: points of shape \(4, 2\), not \(N, 3\)'):
        encode_marker_array(0, 0, 'rail', [MarkerFields('ns', 1, Marker.CUBE, (0, 0, 0),
                                                        (1, 1, 1), (1, 1, 1, 1),
                                                        np.zeros((4, 2)))])
