"""`ros2 run lambda_controller controller`: computes a command for every sensor sample.

The state the law needs comes from the estimator: ``ekf`` (default), the observer on the robot's
sensors (/lambda/sensors: encoders, strain gauges; lambda_control.estimation), or ``oracle``, the
true state from /lambda/ground_truth (a research option for comparisons: no real robot has it).
After start-up the observer tares the gauges at rest (MODE_CALIBRATE, the sleds held); an
unhealthy estimator stops the commands (MODE_STOPPED with the reason, logged) until the robot is
reset. The command is computed in the sample's callback (no timer latency) and echoes the
sample counter; the estimate is published on /lambda/estimate.

Reference chunks (/lambda/reference) are buffered and interpolated by stamp: desired state at
the sample's stamp, feedforward terms at stamp + the robot's feedforward_lead (the middle of the
period the command acts over, one sample later). Without an active reference the controller
holds the sled positions it had when the reference ended. A deadline on the measurement
subscription detects a stale stream; the controller then stops commanding until it returns.
"""
from __future__ import annotations

import math
import time

from builtin_interfaces.msg import Time
from rclpy.event_handler import SubscriptionEventCallbacks
from tf2_msgs.msg import TFMessage

from lambda_common.cdr import ActuatorCommandEncoder, CdrError, decode_sensor_sample
from lambda_common.messages.controller import (
    fill_estimate,
    fill_status,
    offer_chunk,
    stale_status,
)
from lambda_common.messages.frames import PlannedTipFrame
from lambda_common.messages.provenance import advertise_json
from lambda_common.node import ManagedNode, Param, ParameterError, merge_params
from lambda_common.pacing import lockstep_depth
from lambda_common.process import run_node
from lambda_common.stamps import to_seconds
from lambda_common.topics import (
    COMMAND_MONITOR_TOPIC,
    COMMAND_TOPIC,
    CONTROLLER_PARAMETERS_TOPIC,
    CONTROLLER_STATUS_TOPIC,
    ESTIMATE_TOPIC,
    GROUND_TRUTH_TOPIC,
    LOOP_RELIABILITY,
    REFERENCE_TOPIC,
    SENSOR_TOPIC,
    TF_TOPIC,
    loop_qos,
    reference_qos,
    slow_qos,
)
from lambda_control import assembly
from lambda_control.controller import ReferenceResult
from lambda_hardware.sensors import SensorReading
from lambda_msgs.msg import (
    ActuatorCommand,
    ControllerStatus,
    ReferenceChunk,
    RobotState,
    SensorSample,
    StateEstimate,
)

PARAMS = merge_params(assembly.CONTROLLER_PARAMS, (
    Param('state_timeout', 0.05, 's without a sample (sensors, or ground truth for the oracle) '
          'before the stream counts as stale', 0.002, 10.0),
    Param('state_queue_depth', 0, 'state subscription depth; 0: automatic (1 in real time, '
          'so a late controller answers the newest state; 10 with use_sim_time, since lockstep '
          'pipelines two states)', 0, 100),
    Param('loop_reliability', 'auto', 'state subscription: reliable, best_effort or auto (best '
          'effort in real time: a repaired sample comes too late and holds back newer ones; '
          'reliable with use_sim_time)', choices=LOOP_RELIABILITY),
    Param('monitor_decimation', 10, 'publish /lambda/command_monitor (the decimated twin of '
          '/lambda/command, for monitoring and the live view) every this many samples',
          1, 1000),
))


class ControllerNode(ManagedNode):
    """The controller as a managed node (a ros2_control controller):

    * configure: robot parameters, settings, model, gains, observer, topics; inactive, the
      observer runs on the samples (and tares at rest) and the status says MODE_INACTIVE, but
      no command is sent;
    * activate: commands (hold, track the references that arrive);
    * deactivate: references refused; the sleds stop smoothly from the desired state within
      stop_time and are held there (a deactivated controller never lets go of a moving robot;
      the trajectory node aborts its goal on MODE_INACTIVE);
    * cleanup / shutdown: no more commands; topics and model released.
    """

    stops_robot = True          # SIGINT/SIGTERM: a controlled stop first (stop_time)

    def __init__(self, **kwargs):
        super().__init__('controller', PARAMS, **kwargs)

    def refuse_parameter(self, name: str, value) -> str:
        if name in assembly.FEEDBACK_GAINS and self.configured:
            return assembly.check_feedback_gain(self.law, name, value)
        return ''

    def parameter_changed(self, name: str, value) -> None:
        if name == 'stop_time' and self.configured:
            self.core.stop_time = value          # a refused goal's stop
        if name in assembly.FEEDBACK_GAINS and self.configured:
            assembly.set_feedback_gain(self.law, name, value)      # checked: refuse_parameter
            advertise_json(self, CONTROLLER_PARAMETERS_TOPIC, self.built.description(),
                           self.described)

    def activate(self) -> None:
        self.core.activate()

    def deactivate(self) -> None:
        self.core.deactivate(self.parameters['stop_time'])

    def configure(self) -> None:
        v = self.parameters
        try:
            built = assembly.from_parameters(v)
        except ParameterError as error:
            raise ParameterError(f'controller: {error}') from None
        self.params, self.reduced, self.law = built.params, built.reduced, built.law
        self.built = built
        self.described = advertise_json(self, CONTROLLER_PARAMETERS_TOPIC, built.description())
        self.show_gains(assembly.feedback_gain_values(self.law))
        gains = built.gains
        self.estimator_name = v['estimator']
        # the two estimators read different topics: the callbacks call them directly
        self.observer, self.oracle = built.estimator.observer, built.estimator.oracle
        self.core = built.controller
        self.state_timeout = v['state_timeout']
        self.stale = True
        self.last_state_wall = 0.0
        self.rejected_references = 0
        self.late_references = 0       # chunks whose first sample the robot had already passed
        self.last_counter = -1
        self.last_estimate = None      # of sample last_counter
        self.answered = -1             # the newest sample a command answered
        self.pending_reset = None      # a lower counter not yet confirmed as a reset
        self.rejected_states = 0
        self.inactive_references = 0
        own = self.own
        sim_time = self.get_parameter('use_sim_time').value
        self.status_every = v['status_decimation']
        self.estimate_every = v['estimate_decimation']
        self.monitor_every = v['monitor_decimation']

        def pub(message_type, topic, qos, every=1):
            # lockstep: as deep as the simulator's writers (lambda_common.pacing). The
            # controller does not wait for its readers itself (the simulator would time out
            # waiting for its command); the simulator's pacing holds both
            return own(self.create_publisher(message_type, topic, lockstep_depth(qos, every)
                                             if sim_time else qos))
        self.command_pub = pub(ActuatorCommand, COMMAND_TOPIC, loop_qos())
        self.command_monitor_pub = pub(ActuatorCommand, COMMAND_MONITOR_TOPIC, slow_qos(),
                                       self.monitor_every)
        self.status_pub = pub(ControllerStatus, CONTROLLER_STATUS_TOPIC, loop_qos())
        # the planned tip's frame beside the robot's (the simulator publishes those)
        self.tf_pub = pub(TFMessage, TF_TOPIC, slow_qos(), self.monitor_every)
        self.planned_frame = PlannedTipFrame()
        self.estimate_pub = pub(StateEstimate, ESTIMATE_TOPIC, loop_qos(), self.estimate_every)
        state_qos = loop_qos(deadline_s=self.state_timeout, reliability=v['loop_reliability'],
                             simulated_time=sim_time)
        state_qos.depth = v['state_queue_depth'] or (10 if sim_time else 1)
        events = SubscriptionEventCallbacks(deadline=self.on_state_deadline)
        if self.observer is not None:       # raw: the numbers read from the CDR bytes
            own(self.create_subscription(SensorSample, SENSOR_TOPIC, self.on_sensors,
                                         state_qos, event_callbacks=events, raw=True))
        else:
            own(self.create_subscription(RobotState, GROUND_TRUTH_TOPIC, self.on_ground_truth,
                                         state_qos, event_callbacks=events))
        own(self.create_subscription(ReferenceChunk, REFERENCE_TOPIC, self.on_reference,
                                     reference_qos()))
        # backs up the QoS deadline
        own(self.create_timer(self.state_timeout, self.check_stale))
        self.command = ActuatorCommandEncoder()
        self.status = ControllerStatus(control_law=self.law.name, estimator=self.estimator_name,
                                       phase_names=['convert', 'estimate', 'law', 'publish'])
        self.estimate_msg = StateEstimate(estimator=self.estimator_name)
        self.get_logger().info(f'controller: {self.law.name}, estimator {self.estimator_name}, '
                               f'gains {gains.as_dict()}')
        if self.observer is not None and self.observer.unused_gauges:
            self.get_logger().info(f'strain gauges {list(self.observer.unused_gauges)} are not '
                                   'used: the reduced model has no elastic coordinate there')

    # --- measurement ------------------------------------------------------------------------

    def on_sensors(self, data: bytes) -> None:
        """A SensorSample's CDR bytes (lambda_common.cdr: no message object)."""
        started = time.perf_counter()
        try:
            m = decode_sensor_sample(data)
        except CdrError as error:
            self.rejected_states += 1
            self.warn(f'sensor sample rejected: {error}; {self.rejected_states} so far')
            return
        stamp = Time(sec=m.sec, nanosec=m.nanosec)
        if not self.sample_arrived(m.counter, stamp, started):
            return
        reading = SensorReading(time=to_seconds(stamp), sled_position=m.sled_position,
                                strain=m.strain, acceleration=m.acceleration,
                                drive_force=m.drive_force)
        converted = time.perf_counter()
        estimate = self.observer.step(reading)
        self.answer(m.counter, stamp, estimate, started, converted)

    def on_ground_truth(self, msg: RobotState) -> None:
        started = time.perf_counter()
        if not self.sample_arrived(msg.counter, msg.header.stamp, started):
            return
        converted = time.perf_counter()
        estimate = self.oracle.step(to_seconds(msg.header.stamp), msg.sled_position,
                                    msg.sled_velocity, msg.elastic_position,
                                    msg.elastic_velocity, msg.elastic_arm)
        if not estimate.healthy:
            # not answered: a single bad sample is skipped, a stream of them lets the robot's
            # watchdog ramp the forces to zero
            self.rejected_states += 1
            self.warn(f'ground truth sample rejected: {estimate.reason}; '
                      f'{self.rejected_states} so far')
            return
        self.answer(msg.counter, msg.header.stamp, estimate, started, converted)

    def sample_arrived(self, counter: int, stamp, started: float) -> bool:
        """Liveness and reset bookkeeping for a new sample; False to skip it."""
        if not self.configured:         # an event queued before cleanup
            return False
        self.last_state_wall = time.monotonic()
        if self.stale:
            self.stale = False
            self.get_logger().info('measurement stream active')
        if counter == self.last_counter and self.last_estimate is not None:
            # a repeat: lockstep re-announces its first sample until a command answers it
            # (e.g. while this controller is inactive); the estimator takes each sample once
            if counter != self.answered:
                self.answer(counter, stamp, self.last_estimate, started, started)
            return False
        if counter < self.last_counter:
            # a reset of the robot restarts its counter: taken once the next sample confirms it
            # (it repeats this one, as lockstep re-announces its first, or follows it). A single
            # sample with a lower counter (reordered, corrupted, another robot's) is skipped and
            # changes nothing, least of all a latched stop.
            pending = self.pending_reset
            if pending is None or counter not in (pending, pending + 1):
                self.pending_reset = counter
                self.warn(f'sample counter went back from {self.last_counter} to {counter}: '
                          'skipped (a reset of the robot once the next sample follows it)')
                return False
            self.pending_reset = None
            self.core.reset()                   # forget hold, goal, health
            if self.observer is not None:
                self.observer.reset()           # at the next reading's sled positions
            self.get_logger().info('robot reset detected (sample counter went back)')
        self.pending_reset = None
        self.last_counter = counter
        if not math.isfinite(to_seconds(stamp)):
            self.rejected_states += 1
            self.warn(f'sample with a non-finite stamp rejected; {self.rejected_states} so far')
            return False
        return True

    # --- the command ------------------------------------------------------------------------

    def answer(self, counter: int, stamp, estimate, started: float, converted: float) -> None:
        """The command for one estimate (or none when the estimator is unhealthy); started /
        converted: perf_counter when the sample's callback began / its reading was built."""
        estimated = time.perf_counter()
        self.last_estimate = estimate
        decision = self.core.decide(to_seconds(stamp), estimate)
        decided = time.perf_counter()
        if decision.stopped_now:
            self.get_logger().error(f'{self.core.stop_reason}; a controlled stop on the '
                                    'encoders, then no commands until the robot is reset')
        if decision.force is not None:
            cmd = self.command.encode(stamp.sec, stamp.nanosec, counter, decision.force)
            self.command_pub.publish(cmd)
            self.answered = counter
            if counter % self.monitor_every == 0:
                self.command_monitor_pub.publish(cmd)
        published = time.perf_counter()
        if decision.tip_desired is not None and counter % self.monitor_every == 0:
            self.tf_pub.publish(self.planned_frame.encode(decision.tip_desired, stamp))
        if counter % self.estimate_every == 0:       # after the command: off its latency
            self.estimate_pub.publish(fill_estimate(self.estimate_msg, counter, stamp,
                                                    estimate))
        if decision.fallback_reason:
            self.warn(f'fallback command: {decision.fallback_reason}')
        if counter % self.status_every == 0 or decision.stopped_now:
            st = fill_status(self.status, counter, stamp, decision, estimate,
                             self.core.estimated_tip(estimate), self.core.reason,
                             published - started)
            st.phase_us = [1e6 * (b - a) for a, b in zip(
                (started, converted, estimated, decided),
                (converted, estimated, decided, published))]
            self.status_pub.publish(st)

    def on_reference(self, msg: ReferenceChunk) -> None:
        if not self.configured:
            return
        result = offer_chunk(self.core, msg, to_seconds(msg.header.stamp))
        if result == ReferenceResult.REJECTED:
            self.rejected_references += 1
            self.warn(f'reference chunk rejected (lengths, non-finite values or stamps); '
                      f'{self.rejected_references} so far')
        elif result == ReferenceResult.LATE:
            # references are streamed ahead: a late one means the trajectory node fell behind
            # the robot's clock (in lockstep the simulator waits for the controller, not for it)
            self.late_references += 1
            self.warn(f'reference chunk late: its first sample is behind the robot (the '
                      f'trajectory node is behind); {self.late_references} so far')
        elif result == ReferenceResult.INACTIVE:
            self.inactive_references += 1
            self.warn(f'reference chunk refused: the controller is inactive; '
                      f'{self.inactive_references} so far')
        elif result == ReferenceResult.OUT_OF_TRAVEL:
            self.rejected_references += 1
            self.warn(f'reference chunk refused: {self.core.reference_error}; '
                      f'{self.rejected_references} rejected so far')

    def on_state_deadline(self, _event) -> None:
        self.mark_stale()

    def check_stale(self) -> None:
        if not self.stale and time.monotonic() - self.last_state_wall > self.state_timeout:
            self.mark_stale()

    def mark_stale(self) -> None:
        if self.stale or not self.configured:
            return
        self.stale = True
        self.core.release_hold()
        # an inactive controller stays INACTIVE (it commands nothing either way)
        mode = ControllerStatus.MODE_STOPPED if self.core.active else \
            ControllerStatus.MODE_INACTIVE
        st = stale_status(self.law.name, self.estimator_name, mode,
                          self.get_clock().now().to_msg())
        self.status_pub.publish(st)
        self.get_logger().warning('measurement stream stale: no commands until it returns')

    def warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=1.0)


def main(argv=None) -> int:
    return run_node(ControllerNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
