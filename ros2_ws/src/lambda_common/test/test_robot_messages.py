"""The robot's markers as a viewer reads them: both arms' deformed shapes, the sleds where
they are, the tip's trail oldest first and no longer than asked."""
import numpy as np
from rclpy.serialization import deserialize_message
from visualization_msgs.msg import Marker, MarkerArray

from lambda_common.messages.robot import RobotMessages, Trail
from lambda_common.stamps import to_stamp
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import RobotSample, simulated_robot


def test_markers_show_the_arms_the_sleds_and_the_trail_oldest_first():
    robot = simulated_robot(default_parameters(), 'ffrf')
    messages = RobotMessages.for_robot(robot, tip_trail_points=5)
    arms = robot.deformed_arms()
    n = 4 + len(robot.elastic_arm)
    for k in range(8):
        q = np.zeros(n)
        q[:2] = 0.01 * k, 0.4 + 0.01 * k
        sample = RobotSample(1e-3 * k, q, np.zeros(n), np.array([0.1 * k, 0.5 + k]),
                             np.zeros(2), (0.0, 0.0))
        data = messages.markers(arms, sample, to_stamp(12.5))
    markers = deserialize_message(data, MarkerArray).markers
    assert [(m.ns, m.id, m.type) for m in markers] == [
        ('lambda_robot', 0, Marker.LINE_STRIP), ('lambda_robot', 1, Marker.LINE_STRIP),
        ('lambda_robot', 10, Marker.CUBE), ('lambda_robot', 11, Marker.CUBE),
        ('tip_trail', 20, Marker.LINE_STRIP)]
    assert all(m.header.frame_id == 'rail' and m.header.stamp.sec == 12
               and m.header.stamp.nanosec == 500_000_000 for m in markers)
    for m, line in zip(markers[:2], arms):
        assert [(p.x, p.y, p.z) for p in m.points] == [(x, y, 0.0) for x, y in line]
    assert [m.pose.position.x for m in markers[2:4]] == [0.01 * 7, 0.4 + 0.01 * 7]
    # the last 5 of 8 tip positions, oldest first
    assert [(p.x, p.y) for p in markers[4].points] == [(0.1 * k, 0.5 + k) for k in range(3, 8)]


def test_a_trail_keeps_the_newest_positions_in_order():
    trail = Trail(3)
    assert trail.points().shape == (0, 3)
    for k in range(3):
        trail.append((k, -k))
    assert trail.points().tolist() == [[0, 0, 0], [1, -1, 0], [2, -2, 0]]
    trail.append((3, -3))
    assert trail.points().tolist() == [[1, -1, 0], [2, -2, 0], [3, -3, 0]]
