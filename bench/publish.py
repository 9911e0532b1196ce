#!/usr/bin/env python3
"""What rclpy itself costs per publish, without a reader: prints numbers, asserts nothing.

For each typed message the loop's publisher process sends at 100 Hz (controller status, state
estimate, joint states, /clock), sized as the robot's (``--coordinates`` reduced coordinates),
times in microseconds (median and p99, each call on its own): the typed ``publish()``, rclpy's
serialization alone, and the raw publish of the same bytes. With no subscriber, DDS delivers
nothing, so the difference to the same publish in a run is delivery and the readers' wake-ups.
"""
from __future__ import annotations

import argparse

import rclpy
from builtin_interfaces.msg import Time
from numeric import stats, timed
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from lambda_common.topics import JOINT_NAMES
from lambda_msgs.msg import ControllerStatus, StateEstimate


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
            'clock': Clock(clock=Time(sec=12, nanosec=345))}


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
                s = stats(timed(fn, args.calls, arg))
                print(f'{name:13s} {label:14s} p50 {s["p50"]:6.1f} us   p99 {s["p99"]:6.1f} us'
                      f'   ({len(data)} bytes)')
    finally:
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
