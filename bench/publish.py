#!/usr/bin/env python3
"""What rclpy itself costs per publish, without a reader: prints numbers, asserts nothing.

For each typed message the loop's publisher process sends at 100 Hz (controller status, state
estimate, joint states, /clock), sized as the robot's (``--coordinates`` reduced coordinates),
times in microseconds (median and p99, each call on its own): the typed ``publish()``, rclpy's
serialization alone, and the raw publish of the same bytes. With no subscriber, DDS delivers
nothing, so the difference to the same publish in a run is delivery and the readers' wake-ups.
Then the robot's markers (30 Hz, a full trail): written as CDR bytes from numpy arrays, as the
loop does, against rclpy's serialization of the same MarkerArray as a message object.
"""
from __future__ import annotations

import argparse

import rclpy
from numeric import stats, timed
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from lambda_common.messages.robot import RobotMessages
from lambda_common.stamps import to_stamp
from lambda_common.topics import JOINT_NAMES
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import simulated_robot
from lambda_msgs.msg import ControllerStatus, StateEstimate

TRAIL_POINTS = 300      # the loop's trail: 10 s of markers at 30 Hz


def messages(n: int) -> dict:
    """One message of each kind, sized as the loop's for ``n`` reduced coordinates."""
    status = ControllerStatus(control_law='r-nlc', estimator='ekf',
                              mode=ControllerStatus.MODE_TRACK, coordinate_error=[1e-4] * n,
                              tip_estimate=[0.1, 0.5], force=[1.0, -2.0], force_ff=[0.5, -1.5],
                              compute_time=1e-4)
    estimate = StateEstimate(estimator='ekf', q=[0.1] * n, qd=[0.01] * n,
                             variance=[1e-8] * (2 * n), nis=1.0, nis_mean=1.0, measurements=6,
                             ready=True, healthy=True)
    joints = JointState(name=list(JOINT_NAMES), position=[0.1] * len(JOINT_NAMES),
                        velocity=[0.01] * len(JOINT_NAMES))
    return {'status': status, 'estimate': estimate, 'joint_states': joints,
            'clock': Clock(clock=to_stamp(12.5))}


def report(name: str, label: str, samples_s, size: int) -> None:
    s = stats(samples_s)
    print(f'{name:13s} {label:15s} p50 {s["p50"]:6.1f} us   p99 {s["p99"]:6.1f} us'
          f'   ({size} bytes)')


def marker_timings(calls: int) -> None:
    """The default robot's markers with its trail full, both ways."""
    robot = simulated_robot(default_parameters(), 'ffrf')
    view = RobotMessages.for_robot(robot, TRAIL_POINTS)
    arms, sample, stamp = robot.deformed_arms(), robot.sample(), to_stamp(1.0)
    for _ in range(TRAIL_POINTS):
        data = view.markers(arms, sample, stamp)
    report('markers', 'CDR bytes', timed(view.markers, calls, arms, sample, stamp), len(data))
    msg = deserialize_message(data, MarkerArray)
    report('markers', 'rclpy serialize', timed(serialize_message, calls, msg), len(data))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--coordinates', type=int, default=3,
                        help='reduced coordinates (sleds and elastic) of the messages')
    parser.add_argument('--calls', type=int, default=3000, help='timed calls of each')
    args = parser.parse_args()
    if args.coordinates < 1 or args.calls < 1:
        parser.error('--coordinates and --calls must be >= 1')
    rclpy.init()
    node = rclpy.create_node('bench_publish')
    try:
        for name, msg in messages(args.coordinates).items():
            pub = node.create_publisher(type(msg), f'/bench_publish/{name}', 10)
            data = serialize_message(msg)
            for label, fn, arg in (('typed publish', pub.publish, msg),
                                   ('serialize', serialize_message, msg),
                                   ('raw publish', pub.publish, data)):
                report(name, label, timed(fn, args.calls, arg), len(data))
        marker_timings(min(args.calls, 1000))
    finally:
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
