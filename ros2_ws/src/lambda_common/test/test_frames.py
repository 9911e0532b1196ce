"""The robot's tf frames as a tf reader composes them: from the rail through a sled and arm 1's
chord the tip lands where the state says, the arms' joint frames meet where the loop closes,
and the planned tip is there only when it is given."""
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from tf2_msgs.msg import TFMessage

from lambda_common.messages.frames import (
    PLANNED_TRANSFORM,
    ROBOT_TRANSFORMS,
    PlannedTipFrame,
    RobotFrames,
    TransformsEncoder,
    static_frames,
)
from lambda_common.stamps import to_stamp
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import simulated_robot

PARAMS = default_parameters()


def planar(transform) -> tuple[float, float, float]:
    """(x, y, angle about z) of a geometry_msgs/Transform in the plane (asserted planar)."""
    t, r = transform.translation, transform.rotation
    assert t.z == 0.0 and r.x == 0.0 and r.y == 0.0
    assert r.z ** 2 + r.w ** 2 == pytest.approx(1.0, abs=1e-15)
    return t.x, t.y, 2.0 * math.atan2(r.z, r.w)


def compose(*poses) -> tuple[float, float, float]:
    """The parent-to-last-child pose of a chain of planar poses (x, y, angle)."""
    x = y = angle = 0.0
    for dx, dy, da in poses:
        x, y = x + math.cos(angle) * dx - math.sin(angle) * dy, \
            y + math.sin(angle) * dx + math.cos(angle) * dy
        angle += da
    return x, y, angle


def by_child(message: TFMessage) -> dict:
    return {t.child_frame_id: t for t in message.transforms}


def moved_robot_sample():
    """A true state away from home: the ffrf plant pushed for 0.2 s (the arms deflected)."""
    robot = simulated_robot(PARAMS, 'ffrf')
    for _ in range(200):
        sample = robot.step((8.0, -5.0), PARAMS.control_period)
    assert np.max(np.abs(sample.q[4:])) > 1e-5         # elastic coordinates excited
    return sample


def test_the_tip_frame_composes_to_the_true_tip_and_the_joints_meet():
    sample = moved_robot_sample()
    message = deserialize_message(RobotFrames().encode(sample.q, sample.tip, to_stamp(3.25)),
                                  TFMessage)
    assert [(t.header.frame_id, t.child_frame_id) for t in message.transforms] == \
        list(ROBOT_TRANSFORMS)
    assert all((t.header.stamp.sec, t.header.stamp.nanosec) == (3, 250_000_000)
               for t in message.transforms)
    frames = {child: planar(t.transform) for child, t in by_child(message).items()}
    s1, s2, beta1, beta2 = sample.q[:4]
    assert frames['sled1'] == (s1, 0.0, 0.0) and frames['sled2'] == (s2, 0.0, 0.0)
    assert frames['arm1_chord'][2] == pytest.approx(beta1, abs=1e-15)
    assert frames['arm2_chord'][2] == pytest.approx(beta2, abs=1e-15)
    tip = compose(frames['sled1'], frames['arm1_chord'], frames['tip'])
    assert tip[:2] == pytest.approx(sample.tip[:2], abs=1e-14)
    # the arm 2 joint, seen from either arm, is one point: the loop closes in the frames too
    static = {child: planar(t.transform) for child, t in by_child(static_frames(PARAMS)).items()}
    joint1 = compose(frames['sled1'], frames['arm1_chord'], static['arm1_joint'])
    joint2 = compose(frames['sled2'], frames['arm2_chord'], static['arm2_joint'])
    assert joint1[:2] == pytest.approx(joint2[:2], abs=1e-9)
    assert static['arm1_joint'] == (PARAMS.joint_position, 0.0, 0.0)
    assert static['arm2_joint'] == (PARAMS.arm2_length, 0.0, 0.0)


def test_the_planned_tip_is_a_rail_frame_only_when_given():
    sample = moved_robot_sample()
    frames = RobotFrames()
    without = deserialize_message(frames.encode(sample.q, sample.tip, to_stamp(1.0)), TFMessage)
    assert 'planned_tip' not in by_child(without)
    planned = deserialize_message(frames.encode(sample.q, sample.tip, to_stamp(1.0),
                                                (0.21, 0.57)), TFMessage)
    transform = by_child(planned)['planned_tip']
    assert (transform.header.frame_id, transform.child_frame_id) == PLANNED_TRANSFORM
    assert planar(transform.transform) == (0.21, 0.57, 0.0)
    # the robot's frames are the same in both
    assert [t for t in planned.transforms if t.child_frame_id != 'planned_tip'] == \
        list(without.transforms)


def test_the_template_is_rewritten_each_time_not_appended_to():
    frames = RobotFrames()
    first = frames.encode([0.0, 0.35, 1.0, 2.0], (0.1, 0.5), to_stamp(1.0))
    frames.encode([0.1, 0.2, 0.3, 0.4], (0.3, 0.3), to_stamp(2.0), (0.0, 0.0))
    again = frames.encode([0.0, 0.35, 1.0, 2.0], (0.1, 0.5), to_stamp(1.0))
    assert deserialize_message(first, TFMessage) == deserialize_message(again, TFMessage)


def test_the_encoder_refuses_poses_that_do_not_fit_its_frames():
    encoder = TransformsEncoder([('rail', 'a'), ('a', 'b')])
    with pytest.raises(ValueError, match='1 poses for 2 frames'):
        encoder.encode(0, 0, [(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)])


def test_the_planned_tip_alone_is_a_frame_of_the_rail():
    """What the controller node of the separate deployment publishes: the reference's tip."""
    message = deserialize_message(PlannedTipFrame().encode((0.125, -0.5), to_stamp(2.5)),
                                  TFMessage)
    (transform,) = message.transforms
    assert (transform.header.frame_id, transform.child_frame_id) == PLANNED_TRANSFORM
    assert planar(transform.transform) == (0.125, -0.5, 0.0)
    assert (transform.header.stamp.sec, transform.header.stamp.nanosec) == (2, 500_000_000)
