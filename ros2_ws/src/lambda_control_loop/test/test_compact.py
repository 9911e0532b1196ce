"""What the loop's forwarding thread pickles for the publisher process: plain Python values
only. A numpy scalar pickles far slower than a float (docs/realtime.md), in the thread that
shares the interpreter with the real-time loop. And what the publisher makes of it: /tf with
the planned tip of a controller that tracks."""
import dataclasses

import numpy as np
import pytest
import rclpy
from rclpy.serialization import deserialize_message
from tf2_msgs.msg import TFMessage

from lambda_common.messages.frames import ROBOT_TRANSFORMS
from lambda_common.topics import TF_TOPIC, slow_qos
from lambda_control import assembly
from lambda_control.controller import Mode
from lambda_control_loop.publisher_process import LoopTopics, PublisherSettings, compact
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import simulated_robot
from lambda_hardware.supervisor import CommandSupervisor
from ros_helpers import ros_context, spinning, wait_for

PARAMS = default_parameters()
PLAIN = (bool, int, float, str, type(None))


def plain_values_only(value, path=()) -> list:
    """The paths in ``value`` to anything but a plain scalar, list, tuple or dict."""
    if isinstance(value, (list, tuple)):
        return [p for i, v in enumerate(value) for p in plain_values_only(v, path + (i,))]
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in plain_values_only(v, path + (k,))]
    return [] if type(value) in PLAIN else [(path, type(value).__name__)]


def loop_and_settings(every_record: bool):
    """An r-nlc loop on the ffrf plant in lockstep and its publisher's settings: the monitor
    every 10th sample; status and estimate in every record (``every_record``) or every 10th."""
    robot = simulated_robot(PARAMS, 'ffrf')
    loop = assembly.build(PARAMS, 'r-nlc').control_loop(
        robot, CommandSupervisor.for_robot(PARAMS, 0.005, 0.02, max_age=5),
        clock_mode='lockstep', outbox_size=1000, statistics_every=100, arms_every=50)
    layout = robot.sensor_layout
    decimation = 1 if every_record else 10
    settings = PublisherSettings(
        clock_mode='lockstep', control_law='r-nlc', estimator='ekf',
        publish_ground_truth=True, every={'joint_states': 10, 'monitor': 10, 'markers': 50,
                                          'diagnostics': 100, 'clock': 10},
        status_every=decimation, estimate_every=decimation,
        elastic_arm=robot.elastic_arm.tolist(), gauge_arm=list(layout.gauge_arm),
        gauge_x=list(layout.gauge_x), trail_points=300)
    return loop, settings


def tracking(record, counter: int, tip=(0.2, 0.55)):
    """``record`` as sample ``counter`` of a controller that tracks: its decision carries the
    reference's tip (m)."""
    return dataclasses.replace(record, counter=counter, decision=dataclasses.replace(
        record.decision, tip_desired=np.array(tip)))


@pytest.mark.slow
def test_every_field_of_a_compact_record_is_a_plain_value():
    loop, settings = loop_and_settings(every_record=True)   # status, estimate: all fields
    records = [loop.step() for _ in range(300)]
    assert {r.decision.mode for r in records} >= {Mode.CALIBRATE, Mode.HOLD}
    items = [compact(r, loop.controller, settings, {'commands_rejected_in_window': 0})
             for r in records]
    assert all(item[7] is not None and item[8] is not None for item in items)
    assert sum(item[9] is not None for item in items) >= 2          # statistics windows
    assert sum(item[10] is not None for item in items) >= 5         # the arms' shapes
    assert [p for item in items for p in plain_values_only(item)] == []
    # the numbers are the record's
    last, r = items[-1], records[-1]
    assert last[4][1] == r.reading.sled_position.tolist()
    assert np.array_equal(last[5][1], r.sample.q)


def test_the_planned_tip_goes_with_the_monitor_samples_of_a_reference_only():
    """/tf's planned tip: the decision's desired tip, as plain floats, on the samples the
    ground-truth monitor publishes, and nothing in hold (no desired tip)."""
    loop, settings = loop_and_settings(every_record=False)
    record = loop.step()
    assert record.decision.tip_desired is None
    planned = {k: compact(tracking(record, k), loop.controller, settings)[-1]
               for k in (20, 21, 30)}
    assert planned == {20: [0.2, 0.55], 21: None, 30: [0.2, 0.55]}
    assert all(type(v) is float for v in planned[20])
    assert compact(dataclasses.replace(record, counter=20), loop.controller, settings)[-1] is None


def test_the_publisher_adds_the_planned_tip_to_the_robot_frames():
    loop, settings = loop_and_settings(every_record=False)
    record = loop.step()
    received = []
    with ros_context() as ctx:
        node = rclpy.create_node('control_loop_publisher', context=ctx)
        probe = rclpy.create_node('probe', context=ctx)
        probe.create_subscription(TFMessage, TF_TOPIC, received.append, slow_qos(), raw=True)
        topics = LoopTopics(node, settings)
        with spinning(ctx, probe):
            assert wait_for(lambda: topics.tf_pub.get_subscription_count() >= 1, 20)
            for r in (tracking(record, 10, (0.18, 0.52)), dataclasses.replace(record, counter=20)):
                topics.publish(compact(r, loop.controller, settings))
            assert wait_for(lambda: len(received) >= 2, 20), len(received)
        node.destroy_node()
    planned, holding = (deserialize_message(data, TFMessage) for data in received)
    assert [(t.header.frame_id, t.child_frame_id) for t in planned.transforms] == \
        [*ROBOT_TRANSFORMS, ('rail', 'planned_tip')]
    translation = planned.transforms[-1].transform.translation
    assert (translation.x, translation.y, translation.z) == (0.18, 0.52, 0.0)
    # the robot's frames are the record's state's in both; holding: no planned tip
    assert list(holding.transforms) == list(planned.transforms[:-1])
    assert holding.transforms[0].transform.translation.x == record.sample.q[0]
