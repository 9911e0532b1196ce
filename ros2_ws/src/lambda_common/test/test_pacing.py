"""Lockstep's wait for the readers: it returns once they acknowledged, and gives up (with a
warning) on a reader that stays silent, instead of stalling the run for good."""
import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from lambda_common.pacing import ReaderPacing, lockstep_depth
from lambda_msgs.msg import SensorSample

READER = '''
import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from lambda_msgs.msg import SensorSample
rclpy.init()
node = rclpy.create_node('pacing_reader')
node.create_subscription(SensorSample, '/pacing_test', lambda m: None, QoSProfile(
    history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))
rclpy.spin(node)
'''


class Log:
    def __init__(self):
        self.warnings = []

    def warning(self, text):
        self.warnings.append(text)


def test_wait_until_acknowledged_and_give_up_on_a_silent_reader():
    reader = subprocess.Popen([sys.executable, '-c', READER])
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0')))
    try:
        node = rclpy.create_node('pacing_writer', context=ctx)
        qos = lockstep_depth(QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                        reliability=ReliabilityPolicy.RELIABLE), every=1)
        pub = node.create_publisher(SensorSample, '/pacing_test', qos)
        end = time.monotonic() + 30
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            time.sleep(0.05)
        assert pub.get_subscription_count() == 1, 'the reader did not match'
        alive = ReaderPacing([pub], Log(), window=100, patience_s=60.0)
        for _ in range(250):            # two waits, the reader alive: both acknowledged
            pub.publish(SensorSample())
            alive.published()
        assert alive.given_up == 0 and alive.unacknowledged == 50
        log = Log()
        pacing = ReaderPacing([pub], log, window=50, patience_s=1.5)
        os.kill(reader.pid, signal.SIGSTOP)     # the reader's middleware threads stop too
        start = time.monotonic()
        for _ in range(50):
            pub.publish(SensorSample())
            pacing.published()
        waited = time.monotonic() - start
        assert pacing.given_up == 1 and pacing.unacknowledged == 0
        assert waited >= 1.5                     # it did wait its patience
        assert any('waiting for a reader of /pacing_test' in w for w in log.warnings)
        assert any('going on without it' in w for w in log.warnings)
    finally:
        reader.kill()
        reader.wait()
        rclpy.shutdown(context=ctx)


def test_depth_holds_two_windows_and_never_shrinks():
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10)
    assert lockstep_depth(qos, every=10).depth == 810        # 2 x 4000 / 10 + 10
    assert lockstep_depth(QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=9000)).depth == 9000
    with pytest.raises(ValueError, match='window'):
        ReaderPacing([], Log(), window=0)
