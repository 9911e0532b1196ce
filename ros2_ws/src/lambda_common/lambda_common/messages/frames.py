"""The robot's tf frames (tf2_msgs/TFMessage on /tf and /tf_static): one implementation for
the simulator node and the in-process control loop's publisher process.

The planar mechanism lies in the x-y plane of the fixed frame ``rail`` (x along the rail, as
lambda_msgs/RobotState); every rotation is about z, angles counter-clockwise from +x:

* ``rail -> sled1``, ``rail -> sled2``: the sled positions s1, s2 along x;
* ``sled1 -> arm1_chord``, ``sled2 -> arm2_chord``: rotations by the chord angles beta1, beta2
  (x along the chord from the arm's base joint to its other joint, RobotState.joint_angle);
* ``arm1_chord -> tip``: the deformed end-effector (RobotState.tip_position) in arm 1's chord
  frame, axes parallel to the chord;
* ``rail -> planned_tip``: the tip the reference asks for at the same instant (only where the
  reference is known, while the controller has one: in the in-process loop's message, and on
  its own from the controller node of the separate deployment, ``PlannedTipFrame``);
* static (/tf_static, once, latched): ``arm1_chord -> arm1_joint`` at joint_position along arm
  1's chord and ``arm2_chord -> arm2_joint`` at arm 2's length along its chord: the revolute
  joint between the arms, seen from either arm (the same point wherever the loop closes).

The dynamic message is written as CDR bytes into a template (100 Hz beside the ground-truth
monitor, in the simulator's executor thread: an rclpy message object costs several times more);
the template's layout is rclpy's own serialization of the message, so nothing here lays out
CDR by hand.
"""
from __future__ import annotations

import math
import struct

from geometry_msgs.msg import TransformStamped
from rclpy.serialization import serialize_message
from tf2_msgs.msg import TFMessage

from lambda_common.topics import TF_STATIC_TOPIC, latched_qos

RAIL = 'rail'
SLED_FRAMES = ('sled1', 'sled2')
CHORD_FRAMES = ('arm1_chord', 'arm2_chord')
JOINT_FRAMES = ('arm1_joint', 'arm2_joint')
TIP_FRAME = 'tip'
PLANNED_TIP_FRAME = 'planned_tip'
#: (parent, child) of the robot's dynamic frames, in the order of their message
ROBOT_TRANSFORMS = ((RAIL, SLED_FRAMES[0]), (RAIL, SLED_FRAMES[1]),
                    (SLED_FRAMES[0], CHORD_FRAMES[0]), (SLED_FRAMES[1], CHORD_FRAMES[1]),
                    (CHORD_FRAMES[0], TIP_FRAME))
PLANNED_TRANSFORM = (RAIL, PLANNED_TIP_FRAME)

_TIME = struct.Struct('<iI')            # builtin_interfaces/Time: sec, nanosec
_POSE = struct.Struct('<7d')            # translation x, y, z; rotation x, y, z, w
# marks written into the template to find each field's offset in rclpy's bytes
_MARK_SEC, _MARK_NANOSEC, _MARK_X = 0x5EC0_0000, 0x0ABC_0000, -7.0e37


class TransformsEncoder:
    """TFMessage CDR bytes of fixed (parent, child) frame pairs: ``encode`` writes one stamp
    and one pose per transform into a template serialized once by rclpy."""

    def __init__(self, pairs):
        self.pairs = tuple((str(parent), str(child)) for parent, child in pairs)
        message = TFMessage(transforms=[TransformStamped() for _ in self.pairs])
        for i, (transform, (parent, child)) in enumerate(zip(message.transforms, self.pairs)):
            transform.header.frame_id, transform.child_frame_id = parent, child
            transform.header.stamp.sec = _MARK_SEC + i
            transform.header.stamp.nanosec = _MARK_NANOSEC + i
            transform.transform.translation.x = _MARK_X * (i + 1)
        self.buf = bytearray(serialize_message(message))
        self._stamps = [self._offset(_TIME.pack(_MARK_SEC + i, _MARK_NANOSEC + i))
                        for i in range(len(self.pairs))]
        self._poses = [self._offset(struct.pack('<d', _MARK_X * (i + 1)))
                       for i in range(len(self.pairs))]

    def _offset(self, mark: bytes) -> int:
        at = self.buf.find(mark)
        if at < 0 or self.buf.find(mark, at + 1) >= 0:      # frame names that hold a mark
            raise ValueError(f'frames {self.pairs}: no unique place for a field in the template')
        return at

    def encode(self, sec: int, nanosec: int, poses) -> bytes:
        """The message's bytes: every transform stamped ``sec``, ``nanosec``; ``poses``: one
        (x, y, z, qx, qy, qz, qw) per pair (m; unit quaternion). A new bytes object."""
        if len(poses) != len(self.pairs):
            raise ValueError(f'{len(poses)} poses for {len(self.pairs)} frames')
        buf = self.buf
        for at, pose in zip(self._poses, poses):
            _POSE.pack_into(buf, at, *pose)
        for at in self._stamps:
            _TIME.pack_into(buf, at, sec, nanosec)
        return bytes(buf)


def _turn(angle: float) -> tuple:
    """The pose of a rotation by ``angle`` (rad) about z, at the origin."""
    return 0.0, 0.0, 0.0, 0.0, 0.0, math.sin(0.5 * angle), math.cos(0.5 * angle)


def _shift(x: float, y: float) -> tuple:
    """The pose of a translation by (x, y) m in the plane, not rotated."""
    return x, y, 0.0, 0.0, 0.0, 0.0, 1.0


class RobotFrames:
    """The /tf message of one robot state, as CDR bytes (with the planned tip or without)."""

    def __init__(self):
        self._robot = TransformsEncoder(ROBOT_TRANSFORMS)
        self._planned = TransformsEncoder(ROBOT_TRANSFORMS + (PLANNED_TRANSFORM,))

    def encode(self, q, tip, stamp, planned_tip=None) -> bytes:
        """q: (4 + E,) [s1, s2, beta1, beta2, elastic...] (m, rad); tip: (2,) the deformed tip
        in the rail frame (m); stamp: builtin_interfaces/Time; planned_tip: (2,) the
        reference's tip (m), or None (no planned_tip frame)."""
        s1, s2, beta1, beta2 = float(q[0]), float(q[1]), float(q[2]), float(q[3])
        cos1, sin1 = math.cos(beta1), math.sin(beta1)
        dx, dy = float(tip[0]) - s1, float(tip[1])
        poses = [_shift(s1, 0.0), _shift(s2, 0.0), _turn(beta1), _turn(beta2),
                 _shift(cos1 * dx + sin1 * dy, cos1 * dy - sin1 * dx)]
        if planned_tip is None:
            return self._robot.encode(stamp.sec, stamp.nanosec, poses)
        poses.append(_shift(float(planned_tip[0]), float(planned_tip[1])))
        return self._planned.encode(stamp.sec, stamp.nanosec, poses)


class PlannedTipFrame:
    """The /tf message of the planned tip alone, as CDR bytes: what a controller node knows
    (the reference, not the robot's state)."""

    def __init__(self):
        self._encoder = TransformsEncoder((PLANNED_TRANSFORM,))

    def encode(self, planned_tip, stamp) -> bytes:
        """planned_tip: (2,) the reference's tip in the rail frame (m); stamp:
        builtin_interfaces/Time."""
        return self._encoder.encode(stamp.sec, stamp.nanosec,
                                    [_shift(float(planned_tip[0]), float(planned_tip[1]))])


def static_frames(params) -> TFMessage:
    """The joint between the arms seen from each arm's chord (``params``: RobotParameters),
    stamped 0: tf2 takes a static transform as valid at every time."""
    message = TFMessage()
    for chord, joint, length in zip(CHORD_FRAMES, JOINT_FRAMES,
                                    (params.joint_position, params.arm2_length)):
        transform = TransformStamped(child_frame_id=joint)
        transform.header.frame_id = chord
        transform.transform.translation.x = float(length)
        transform.transform.rotation.w = 1.0
        message.transforms.append(transform)
    return message


def advertise_static_frames(node, params) -> None:
    """Publish static_frames(params) once on /tf_static from the managed ``node`` (released
    at its cleanup), latched as tf2's static broadcaster does (reliable, transient local,
    depth 1): a viewer that connects later still gets them."""
    publisher = node.own(node.create_publisher(TFMessage, TF_STATIC_TOPIC, latched_qos()))
    publisher.publish(static_frames(params))
