"""The robot's messages filled from the driver's readings: one implementation for the simulator
node and the in-process control loop node. Message objects are built once and reused (a
message per sample would cost the loop its allocation); the 1 kHz SensorSample and
RobotState are written as CDR bytes into templates, the markers as CDR bytes from numpy
arrays (lambda_common.cdr)."""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from visualization_msgs.msg import Marker

from lambda_common.cdr import (
    MarkerFields,
    RobotStateEncoder,
    SensorSampleEncoder,
    encode_marker_array,
)
from lambda_common.messages.frames import advertise_static_frames
from lambda_common.topics import JOINT_NAMES, ROBOT_PARAMETERS_TOPIC, latched_qos
from lambda_hardware.driver import RobotDriver, RobotSample
from lambda_hardware.loop_monitor import LoopWindow
from lambda_hardware.sensors import SensorReading
from lambda_msgs.msg import LoopStatistics, RobotState

ORIGIN, NO_POINTS = (0.0, 0.0, 0.0), np.zeros((0, 3))
ARM_COLOURS = ((0.1, 0.4, 0.9), (0.9, 0.4, 0.1))
TRAIL_COLOUR, GREY, SLED_SIZE = (0.1, 0.7, 0.2, 1.0), (0.5, 0.5, 0.5, 1.0), (0.06, 0.04, 0.03)


def robot_status(fault: str, watchdog_active: bool, drives_enabled: bool = True) -> int:
    """RobotState/SensorSample status of the robot."""
    return (RobotState.STATUS_FAULT if fault else
            RobotState.STATUS_DRIVES_OFF if not drives_enabled else
            RobotState.STATUS_WATCHDOG if watchdog_active else RobotState.STATUS_OK)


def advertise_robot(node, params) -> None:
    """Publish the robot's parameter set (RobotParameters.to_json) once, latched, on
    /lambda/robot_parameters from the managed ``node`` (released at its cleanup): which robot
    this is, for every recording of it (a recorder that matches late still gets it); and its
    static tf frames on /tf_static (lambda_common.messages.frames)."""
    publisher = node.own(node.create_publisher(String, ROBOT_PARAMETERS_TOPIC, latched_qos()))
    publisher.publish(String(data=params.to_json()))
    advertise_static_frames(node, params)


def acknowledged(logger, reason: str) -> tuple[bool, str]:
    """(success, message) of the acknowledge service (std_srvs/Trigger) that cleared the drive
    trip ``reason`` ('' if none was latched); the clearing is logged."""
    if not reason:
        return True, 'no drive trip latched'
    logger.warning(f'drive trip acknowledged: {reason}')
    return True, f'drive trip cleared: {reason}'


class Trail:
    """The newest ``length`` tip positions, oldest first, as (N, 3) points (z = 0)."""

    def __init__(self, length: int):
        self._ring = np.zeros((length, 3))
        self._count = 0         # positions appended so far

    def append(self, xy) -> None:
        self._ring[self._count % len(self._ring), :2] = xy
        self._count += 1

    def points(self) -> np.ndarray:
        n, head = len(self._ring), self._count % len(self._ring)
        if self._count <= n:
            return self._ring[:self._count]
        return np.concatenate((self._ring[head:], self._ring[:head]))


class RobotMessages:
    """Reusable messages of one robot: its gauges (arm, position along it in m), the arm of
    each elastic coordinate; ``tip_trail_points``: length of the markers' trail."""

    def __init__(self, gauge_arm, gauge_x, elastic_arm, tip_trail_points: int = 300):
        self.strain_arm, self.strain_position = list(gauge_arm), list(gauge_x)
        self._sensor_encoder = SensorSampleEncoder(self.strain_arm, self.strain_position, 0)
        self.last_sensors = b''         # the newest SensorSample's bytes
        self._state_encoder = RobotStateEncoder(elastic_arm)
        self.tip_trail = Trail(max(2, tip_trail_points))

    @classmethod
    def for_robot(cls, robot: RobotDriver, tip_trail_points: int = 300) -> RobotMessages:
        layout = robot.sensor_layout
        return cls(layout.gauge_arm, layout.gauge_x, robot.elastic_arm.tolist(),
                   tip_trail_points)

    def sensors(self, reading: SensorReading, counter: int, stamp, status: int) -> bytes:
        """The SensorSample's CDR bytes (lambda_common.cdr), for a raw publish."""
        acceleration = reading.acceleration
        if len(acceleration) != self._sensor_encoder.n_acceleration:   # the robot's, once
            self._sensor_encoder = SensorSampleEncoder(self.strain_arm, self.strain_position,
                                                       len(acceleration))
        self.last_sensors = self._sensor_encoder.encode(
            stamp.sec, stamp.nanosec, counter, reading.sled_position, reading.strain,
            reading.drive_force, acceleration, status)
        return self.last_sensors

    def ground_truth(self, s: RobotSample, counter: int, stamp, status: int) -> bytes:
        """The RobotState's CDR bytes (lambda_common.cdr), for a raw publish."""
        return self._state_encoder.encode(stamp.sec, stamp.nanosec, counter, s.q, s.qd, s.tip,
                                          s.tip_velocity, s.applied_force, status)

    @staticmethod
    def joint_states(s: RobotSample, stamp) -> JointState:
        msg = JointState(name=JOINT_NAMES, position=s.q[:4].tolist(), velocity=s.qd[:4].tolist(),
                         effort=list(s.applied_force) + [0.0, 0.0])
        msg.header.stamp = stamp
        return msg

    def markers(self, arms: list, s: RobotSample, stamp) -> bytes:
        """The MarkerArray's CDR bytes (lambda_common.cdr), for a raw publish: the deformed
        arms (``RobotDriver.deformed_arms``: (N, 2) m each), the sleds and the true tip's
        trail."""
        self.tip_trail.append(s.tip[:2])
        planar = [np.column_stack((line, np.zeros(len(line)))) for line in arms]
        markers = [MarkerFields('lambda_robot', i, Marker.LINE_STRIP, ORIGIN, (0.01, 0.0, 0.0),
                                (*colour, 1.0), line)
                   for i, (line, colour) in enumerate(zip(planar, ARM_COLOURS))]
        markers += [MarkerFields('lambda_robot', 10 + i, Marker.CUBE, (float(sled), 0.0, 0.0),
                                 SLED_SIZE, GREY, NO_POINTS)
                    for i, sled in enumerate(s.q[:2])]
        markers.append(MarkerFields('tip_trail', 20, Marker.LINE_STRIP, ORIGIN,
                                    (0.002, 0.0, 0.0), TRAIL_COLOUR,
                                    self.tip_trail.points()))
        return encode_marker_array(stamp.sec, stamp.nanosec, 'rail', markers)


def loop_statistics(window: LoopWindow, clock_mode: str, rejected: int, stamp) -> LoopStatistics:
    """The loop's figures of one reporting window; ``rejected``: commands rejected in it."""
    phases = window.phase_us
    stats = LoopStatistics(clock_mode=clock_mode, first_counter=max(0, window.first_counter),
                           last_counter=max(0, window.last_counter), overruns=window.overruns,
                           deadline_misses=window.deadline_misses,
                           latency_us=window.latency_us, step_time_us=window.step_time_us,
                           commands_rejected=rejected, phase_names=list(phases),
                           phase_p50_us=[float(np.median(v)) if v else 0.0
                                         for v in phases.values()],
                           phase_p99_us=[float(np.percentile(v, 99)) if v else 0.0
                                         for v in phases.values()],
                           phase_max_us=[float(max(v)) if v else 0.0 for v in phases.values()],
                           dropped=window.dropped)
    stats.header.stamp = stamp
    return stats


def diagnostics(name: str, hardware_id: str, values: dict, fault: str, watchdog_active: bool,
                stamp) -> DiagnosticArray:
    """One diagnostics status: ERROR on a fault, WARN while the watchdog ramps, else OK."""
    level = (DiagnosticStatus.ERROR if fault else
             DiagnosticStatus.WARN if watchdog_active else DiagnosticStatus.OK)
    status = DiagnosticStatus(level=level, name=name, hardware_id=hardware_id,
                              message=fault or ('watchdog: forces ramped to zero'
                                                if watchdog_active else 'running'),
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp
    return msg
