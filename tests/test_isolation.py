"""Two stacks on one machine with different ROS_DOMAIN_IDs never see each other's topics."""
import os
import time

import pytest
import rclpy

from lambda_interfaces import COMMAND_TOPIC, STATE_TOPIC, loop_qos
from lambda_interfaces.node_tools import end_ros
from lambda_msgs.msg import RobotState
from stack import ROS2, Stack

domain_coordinator = pytest.importorskip('domain_coordinator')
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(ROS2 is None, reason='no ros2 command (source tools/env.sh)')]


def test_two_experiments_on_different_domains_are_isolated(tmp_path):
    own = int(os.environ['ROS_DOMAIN_ID'])
    with domain_coordinator.domain_id() as other:
        stacks = {own: Stack(tmp_path / 'a'), other: Stack(tmp_path / 'b', {
            'ROS_DOMAIN_ID': str(other)})}
        for domain, stack in stacks.items():
            stack.log_dir.mkdir()
            # the second robot runs at another rate, so a leaked sample would show
            stack.start('simulator', f'rate_hz:={1000.0 if domain == own else 500.0}')
            stack.start('controller')
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=own)
        node = rclpy.create_node('isolation_probe', context=ctx)
        stamps = []
        node.create_subscription(RobotState, STATE_TOPIC, lambda m: stamps.append(
            m.header.stamp.sec + m.header.stamp.nanosec * 1e-9), loop_qos())
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor(context=ctx)
        executor.add_node(node)
        try:
            end = time.monotonic() + 60
            while time.monotonic() < end and not (
                    node.count_publishers(COMMAND_TOPIC) >= 1 and len(stamps) > 2000):
                executor.spin_once(timeout_sec=0.05)
            publishers = node.count_publishers(STATE_TOPIC)
            names = node.get_node_names()
        finally:
            executor.shutdown()
            node.destroy_node()
            end_ros(ctx)
            for stack in stacks.values():
                stack.stop_all()
    steps = sorted(round((b - a) * 1e4) for a, b in zip(stamps[-1000:], stamps[-999:]))
    # the other domain runs nodes of the same names: a leak would show them twice
    assert publishers == 1 and names.count('simulator') == 1 and names.count('controller') == 1
    assert steps[len(steps) // 2] == 10                  # 1 ms: only our own 1 kHz robot
    assert all(s > 0 for s in steps)                      # no interleaved foreign samples
