"""Two stacks on one machine with different ROS_DOMAIN_IDs never see each other's topics."""
import os
import time

import pytest
import rclpy
import yaml

from lambda_common.process import end_ros
from lambda_common.stamps import to_seconds
from lambda_common.topics import COMMAND_TOPIC, GROUND_TRUTH_TOPIC, loop_qos
from lambda_dynamics.parameters import default_parameters
from lambda_msgs.msg import RobotState
from stack import ROS2, Stack, report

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
            robot = tmp_path / f'robot_{domain}.yaml'
            robot.write_text(yaml.safe_dump(default_parameters().with_overrides(
                {'control.period': 0.001 if domain == own else 0.002}).data))
            stack.start_node('simulator', f'robot_parameters:={robot}')
            stack.start_node('controller')
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=own)
        node = rclpy.create_node('isolation_probe', context=ctx)
        stamps = []
        node.create_subscription(RobotState, GROUND_TRUTH_TOPIC, lambda m: stamps.append(
            to_seconds(m.header.stamp)), loop_qos())
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor(context=ctx)
        executor.add_node(node)
        try:
            end = time.monotonic() + 60
            while time.monotonic() < end and not (
                    node.count_publishers(COMMAND_TOPIC) >= 1 and len(stamps) > 2000):
                executor.spin_once(timeout_sec=0.05)
            publishers = node.count_publishers(GROUND_TRUTH_TOPIC)
            names = node.get_node_names()
        finally:
            executor.shutdown()
            node.destroy_node()
            end_ros(ctx)
            for stack in stacks.values():
                stack.stop()
    # steps between the received stamps in 0.1 ms; each robot stamps sample k at its own start
    # time + k periods, so our samples lie on one 1 ms grid. A loaded probe may drop samples
    # (best effort): steps of several periods, counted. A foreign sample would come from another
    # clock (another start time, 2 ms period): a step back, or off our grid.
    steps = [round((b - a) * 1e4) for a, b in zip(stamps, stamps[1:])]
    missed = sum(s // 10 - 1 for s in steps if s > 10)
    # the other domain runs nodes of the same names: a leak would show them twice
    assert publishers == 1 and names.count('simulator') == 1 and names.count('controller') == 1
    report('isolation', samples_received=len(stamps), missed_by_the_probe=missed)
    assert min(steps) == 10                              # 1 ms: our own 1 kHz robot
    assert all(s > 0 and s % 10 == 0 for s in steps)    # no interleaved foreign samples
