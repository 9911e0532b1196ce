"""The control loop's topics, published from a process of its own.

Python runs one thread at a time per process (the GIL): a publisher thread beside the loop
takes the interpreter from the loop for every message it builds (measured on the ffrf plant:
the loop's phases 2-3x longer, 10 % deadline misses), and a DDS write that blocked would block
the loop with it. So the loop's process only turns each period record into a tuple of plain
numbers (``compact``, in its forwarding thread) and writes batches of them to a pipe; this
process builds the messages and publishes them (with the same message code as the separate
deployment's nodes). When it falls behind, the pipe fills, the forwarding thread waits on it
(without the GIL) and the loop drops the oldest records of its bounded outbox (counted). It
ends when the pipe closes (the loop's process stopped or died), after publishing everything it
received; SIGINT and SIGTERM are the loop process's to handle. In lockstep nothing is dropped:
each batch is acknowledged once published, and the loop waits when it is a few records ahead;
the readers hold this process back in turn (lambda_common.pacing), so a recorder that falls behind
slows the run down instead of losing samples.
"""
from __future__ import annotations

import math
import pickle
import signal
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from lambda_common import topics as t
from lambda_common.cdr import ActuatorCommandEncoder
from lambda_common.messages.controller import fill_estimate, fill_status
from lambda_common.messages.frames import RobotFrames
from lambda_common.messages.robot import (
    RobotMessages,
    diagnostics,
    loop_statistics,
    robot_status,
)
from lambda_common.pacing import ReaderPacing, lockstep_depth
from lambda_common.stamps import to_stamp
from lambda_control.control_laws import Reference
from lambda_control.control_loop import PeriodRecord
from lambda_control.controller import Controller, Decision, Mode
from lambda_control.estimation import Estimate
from lambda_hardware.driver import RobotSample
from lambda_hardware.loop_monitor import LoopWindow
from lambda_hardware.sensors import SensorReading
from lambda_msgs.msg import (
    ActuatorCommand,
    ControllerStatus,
    LoopStatistics,
    RobotState,
    SensorSample,
    StateEstimate,
)


@dataclass(frozen=True)
class PublisherSettings:
    """What the publisher process needs to know (picklable)."""

    clock_mode: str
    control_law: str
    estimator: str
    publish_ground_truth: bool
    every: dict                 # samples between messages: joint_states, monitor, clock
    status_every: int
    estimate_every: int
    elastic_arm: list
    gauge_arm: list
    gauge_x: list
    trail_points: int


def compact(r: PeriodRecord, controller: Controller, settings: PublisherSettings,
            diagnostics: dict | None = None) -> tuple:
    """The record as plain numbers and strings (cheap to pickle: a numpy scalar costs far more
    than a float, docs/realtime.md): the estimate, the decision's reference and the estimated
    tip only for the samples a decimated topic publishes, the reference's tip (the planned
    tip of /tf) for those of the monitor; ``diagnostics``: the values for /diagnostics with a
    statistics window."""
    k, d, s, rd, e = r.counter, r.decision, r.sample, r.reading, r.estimate
    status_now = k % settings.status_every == 0 or d.stopped_now
    estimate = status = None
    if status_now or k % settings.estimate_every == 0:
        estimate = (e.time, e.q.tolist(), e.qd.tolist(), e.variance.tolist(), float(e.nis),
                    float(e.nis_mean), int(e.measurements), int(e.rejected),
                    tuple(e.failed_gauges), bool(e.ready), bool(e.healthy), e.reason)
    if status_now:
        ref = d.ref
        status = (int(d.mode), None if ref is None else ref.q.tolist(),
                  None if ref is None else ref.force_ff.tolist(),
                  None if d.tip_desired is None else d.tip_desired.tolist(),
                  bool(d.saturated), d.fallback_reason, bool(d.stopped_now),
                  controller.reason, controller.estimated_tip(e), r.compute_s)
    window = None
    if r.window is not None:
        w = r.window
        window = (w.first_counter, w.last_counter, w.overruns, w.deadline_misses,
                  w.latency_us, w.step_time_us, dict(w.phase_us), w.dropped,
                  w.thread_cpu_percent, diagnostics or {})
    planned_tip = None
    if d.tip_desired is not None and k % settings.every['monitor'] == 0:
        planned_tip = d.tip_desired.tolist()
    return (k, r.stamp, (bool(r.watchdog_active), bool(r.drives_enabled)), r.fault,
            (rd.time, rd.sled_position.tolist(), rd.strain.tolist(), rd.acceleration.tolist(),
             rd.drive_force.tolist()),
            (s.time, s.q.tolist(), s.qd.tolist(), s.tip.tolist(), s.tip_velocity.tolist(),
             tuple(s.applied_force)),
            None if d.force is None else tuple(d.force), estimate, status, window,
            None if r.arms is None else [a.tolist() for a in r.arms], planned_tip)


def dumps(batch: list) -> bytes:
    return pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)


class BatchSender:
    """The loop's end of the pipe to the publisher process: ``send`` writes one batch (bytes).
    With ``acknowledged`` (lockstep: the publisher answers each batch once published) at most
    ``in_flight`` batches are sent and not yet answered: the next batch is on its way while
    the publisher works on one (waiting for each answer left it idle about 30 % of the time), and
    the loop stays within that many batches of its published topics. ``alive``: whether the
    publisher process still runs (a dead one raises RuntimeError instead of a wait for good)."""

    def __init__(self, sender, acknowledged=None, alive=lambda: True, in_flight: int = 2):
        if in_flight < 1:
            raise ValueError(f'in_flight must be >= 1, got {in_flight}')
        self.sender, self.acknowledged, self.alive = sender, acknowledged, alive
        self.max_in_flight = in_flight
        self.in_flight = 0          # batches sent and not yet answered

    def send(self, data: bytes) -> None:
        self.sender.send_bytes(data)
        if self.acknowledged is None:
            return
        self.in_flight += 1
        while self.in_flight >= self.max_in_flight or (
                self.in_flight and self.acknowledged.poll()):
            while not self.acknowledged.poll(0.1):
                if not self.alive():
                    raise RuntimeError('the publisher process ended')
            self.acknowledged.recv_bytes()
            self.in_flight -= 1

    def close(self) -> None:
        """The publisher ends once it has published everything sent."""
        self.sender.close()


def main(connection, acknowledge, settings: PublisherSettings, ready=None) -> None:
    """The publisher process: publish every batch received on ``connection`` until it
    closes; in lockstep, answer each batch on ``acknowledge`` once it is published (the loop
    then runs at most a batch ahead of its topics: the trajectory node's clock is /clock).
    ``ready`` (an Event) is set once the topics exist, before the first batch is taken."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from lambda_common.process import end_ros
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    node = rclpy.create_node('control_loop_publisher', start_parameter_services=False)
    topics = LoopTopics(node, settings)
    pacing = ReaderPacing(topics.publishers(), node.get_logger()) \
        if acknowledge is not None else None
    if ready is not None:
        ready.set()
    try:
        while True:
            try:
                data = connection.recv_bytes()
            except (EOFError, OSError):
                break
            for item in pickle.loads(data):
                topics.publish(item)
                if pacing is not None:
                    pacing.published()
            if acknowledge is not None:
                acknowledge.send_bytes(b'1')
    finally:
        node.destroy_node()
        end_ros()


class LoopTopics:
    """The loop's publishers and reusable messages: what the simulator and the controller
    node publish in the separate deployment, filled by the same code. In lockstep each writer
    keeps what the pacing may have outstanding."""

    def __init__(self, node, st: PublisherSettings):
        self.st = st
        lockstep = st.clock_mode == 'lockstep'

        def pub(message_type, topic, qos, every=1):
            return node.create_publisher(message_type, topic,
                                         lockstep_depth(qos, every) if lockstep else qos)

        monitor, stats = st.every['monitor'], st.every['diagnostics']
        self.sensor_pub = pub(SensorSample, t.SENSOR_TOPIC, t.loop_qos())
        self.sensor_monitor_pub = pub(SensorSample, t.SENSOR_MONITOR_TOPIC, t.slow_qos(),
                                      monitor)
        self.state_pub = pub(RobotState, t.GROUND_TRUTH_TOPIC, t.loop_qos()) \
            if st.publish_ground_truth else None
        self.monitor_pub = pub(RobotState, t.GROUND_TRUTH_MONITOR_TOPIC, t.slow_qos(),
                               monitor) if st.publish_ground_truth else None
        # the frames come from the true state: with its monitor, or not at all (the static
        # ones are the loop node's, lambda_common.messages.robot.advertise_robot)
        self.tf_pub = pub(TFMessage, t.TF_TOPIC, t.slow_qos(), monitor) \
            if st.publish_ground_truth else None
        self.command_pub = pub(ActuatorCommand, t.COMMAND_TOPIC, t.loop_qos())
        self.command_monitor_pub = pub(ActuatorCommand, t.COMMAND_MONITOR_TOPIC, t.slow_qos(),
                                       monitor)
        # a stop publishes the status at once: the status topic as deep as a loop-rate one
        self.status_pub = pub(ControllerStatus, t.CONTROLLER_STATUS_TOPIC, t.loop_qos())
        self.estimate_pub = pub(StateEstimate, t.ESTIMATE_TOPIC, t.loop_qos(),
                                st.estimate_every)
        self.joint_pub = pub(JointState, t.JOINT_STATES_TOPIC, t.slow_qos(),
                             st.every['joint_states'])
        self.marker_pub = pub(MarkerArray, t.MARKERS_TOPIC, t.slow_qos(), st.every['markers'])
        self.diag_pub = pub(DiagnosticArray, t.DIAGNOSTICS_TOPIC, t.slow_qos(), stats)
        self.stats_pub = pub(LoopStatistics, t.LOOP_STATISTICS_TOPIC, t.slow_qos(), stats)
        self.clock_pub = pub(Clock, t.CLOCK_TOPIC, t.clock_qos(), st.every['clock']) \
            if lockstep else None
        self.messages = RobotMessages(st.gauge_arm, st.gauge_x, st.elastic_arm, st.trail_points)
        self.frames = RobotFrames()
        self.command = ActuatorCommandEncoder()
        self.status = ControllerStatus(control_law=st.control_law, estimator=st.estimator)
        self.estimate = StateEstimate(estimator=st.estimator)

    def publishers(self) -> list:
        return [p for p in (self.sensor_pub, self.sensor_monitor_pub, self.state_pub,
                            self.monitor_pub, self.tf_pub, self.command_pub,
                            self.command_monitor_pub, self.status_pub, self.estimate_pub,
                            self.joint_pub,
                            self.marker_pub, self.diag_pub, self.stats_pub, self.clock_pub)
                if p is not None]

    def publish(self, item: tuple) -> None:
        k, stamp_s, (watchdog, drives), fault, rd, s, force, est, status, window, arms, \
            planned_tip = item
        st, stamp, code = self.st, to_stamp(stamp_s), robot_status(fault, watchdog, drives)
        reading = SensorReading(time=rd[0], sled_position=rd[1], strain=np.asarray(rd[2]),
                                acceleration=np.asarray(rd[3]), drive_force=rd[4])
        sample = RobotSample(time=s[0], q=np.asarray(s[1]), qd=np.asarray(s[2]),
                             tip=np.asarray(s[3]), tip_velocity=np.asarray(s[4]),
                             applied_force=s[5])
        monitored = k % st.every['monitor'] == 0
        sensors = self.messages.sensors(reading, k, stamp, code)
        self.sensor_pub.publish(sensors)
        if monitored:
            self.sensor_monitor_pub.publish(sensors)
        if self.clock_pub is not None and k % st.every['clock'] == 0:
            self.clock_pub.publish(Clock(clock=stamp))
        if self.state_pub is not None:
            m = self.messages.ground_truth(sample, k, stamp, code)
            self.state_pub.publish(m)
            if monitored:
                self.monitor_pub.publish(m)
                self.tf_pub.publish(self.frames.encode(sample.q, sample.tip, stamp,
                                                       planned_tip))
        if force is not None:
            c = self.command.encode(stamp.sec, stamp.nanosec, k, force)
            self.command_pub.publish(c)
            if monitored:
                self.command_monitor_pub.publish(c)
        estimate = None if est is None else Estimate(
            est[0], np.asarray(est[1]), np.asarray(est[2]), np.asarray(est[3]), *est[4:])
        if estimate is not None and k % st.estimate_every == 0:
            self.estimate_pub.publish(fill_estimate(self.estimate, k, stamp, estimate))
        if status is not None:
            mode, ref_q, force_ff, tip_d, saturated, reason, stopped, stop_reason, tip, \
                compute = status
            zero = np.zeros(len(estimate.q))
            ref = None if ref_q is None else Reference(q=np.asarray(ref_q), qd=zero, qdd=zero,
                                                       force_ff=np.asarray(force_ff))
            decision = Decision(Mode(mode), force, ref,
                                None if tip_d is None else np.asarray(tip_d), saturated,
                                reason, stopped)
            self.status_pub.publish(fill_status(self.status, k, stamp, decision, estimate,
                                                tip, stop_reason, compute))
        if k % st.every['joint_states'] == 0:
            self.joint_pub.publish(self.messages.joint_states(sample, stamp))
        if arms is not None:
            self.marker_pub.publish(self.messages.markers([np.asarray(a) for a in arms],
                                                          sample, stamp))
        if window is not None:
            self._statistics(window, stamp, fault, watchdog)

    def _statistics(self, window, stamp, fault, watchdog) -> None:
        first, last, overruns, misses, latency, steps, phases, dropped, cpu, values = window
        w = LoopWindow(first, last, overruns, misses, latency, steps, phases, dropped, cpu)
        values = dict(values)
        rejected = int(values.pop('commands_rejected_in_window', 0))
        if math.isfinite(cpu):      # in /diagnostics: LoopStatistics recordings keep their type
            values['loop_thread_cpu_percent'] = f'{cpu:.1f}'
        self.stats_pub.publish(loop_statistics(w, self.st.clock_mode, rejected, stamp))
        self.diag_pub.publish(diagnostics('lambda_control_loop: loop', 'lambda_control_loop',
                                          values, fault, watchdog, stamp))
