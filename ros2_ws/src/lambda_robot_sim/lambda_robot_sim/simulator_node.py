"""`ros2 run lambda_robot_sim simulator`: the simulated lambda robot (hardware stand-in).

Publishes every step what the robot's sensors measured on /lambda/sensors (encoders, strain
gauges: the controllers' input) and the true state on /lambda/ground_truth (evaluation only;
off with publish_ground_truth:=false, as on hardware), joint states, markers of the deformed
arms, diagnostics and the loop's timing (/lambda/loop_statistics); applies the latest valid
command from /lambda/command (zero-order hold, saturation, watchdog ramp). The command answering
sample k acts over the interval from sample k+d to k+d+1 (d = control.command_delay_samples of
the robot's parameters, the supervisor's delay line: the same in both clock modes, in the
in-process loop and in the offline closed loop), like a drive that latches its input at the
sampling instants (so the plant does not depend on how early within the period a command
arrived). Both clocks step the robot through ``lambda_hardware.period.RobotPeriod``, the robot's
side of the in-process loop's period too:

* realtime: steps on a wall-clock timer. The tick at t_k publishes sample k first (like a drive
  sampling at t_k) and latches the command answering sample k-1 into the delay line (a
  deadline miss if it is not there); the line's output acts over [t_k, t_(k+1)]. That interval
  is integrated ahead, as soon as the command answering sample k has arrived (its force is
  already latched, so nothing depends on when), or at the next tick at the latest: the
  controller gets the whole period, and in a composed process the integration never runs
  between a state and its command. Skipped timer periods are overruns.
* lockstep: publishes /clock; after the first command arrives it advances one step whenever the
  command answering the previous state is there (or after lockstep_timeout of wall time, a
  deadline miss), so a whole experiment runs as fast as the computers allow and is deterministic.
"""
from __future__ import annotations

import gc
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from lambda_common.cdr import CdrError, decode_actuator_command
from lambda_common.messages.frames import RobotFrames
from lambda_common.messages.robot import (
    RobotMessages,
    acknowledged,
    advertise_robot,
    diagnostics,
    loop_statistics,
    robot_status,
)
from lambda_common.node import ManagedNode, Param, ParameterError, merge_params
from lambda_common.pacing import ReaderPacing, lockstep_depth
from lambda_common.process import run_node
from lambda_common.stamps import to_stamp
from lambda_common.topics import (
    ACKNOWLEDGE_SERVICE,
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    DIAGNOSTICS_TOPIC,
    GROUND_TRUTH_MONITOR_TOPIC,
    GROUND_TRUTH_TOPIC,
    JOINT_STATES_TOPIC,
    LOOP_RELIABILITY,
    LOOP_STATISTICS_TOPIC,
    MARKERS_TOPIC,
    RESET_SERVICE,
    SENSOR_MONITOR_TOPIC,
    SENSOR_TOPIC,
    TF_TOPIC,
    clock_qos,
    loop_qos,
    slow_qos,
)
from lambda_dynamics.parameters import load_parameters
from lambda_hardware.driver import simulated_robot
from lambda_hardware.loop_monitor import LoopMonitor
from lambda_hardware.node_parameters import ROBOT_PARAMS
from lambda_hardware.period import RobotPeriod
from lambda_hardware.supervisor import CommandSupervisor
from lambda_msgs.msg import ActuatorCommand, LoopStatistics, RobotState, SensorSample
from lambda_msgs.srv import ResetSimulator

PARAMS = merge_params(ROBOT_PARAMS, (
    Param('clock_mode', 'realtime', 'realtime or lockstep', choices=('realtime', 'lockstep')),
    Param('lockstep_timeout', 0.1, 'lockstep: wall s to wait for a command before stepping '
          '(long enough that a busy controller never misses its turn: determinism)',
          0.001, 10.0),
    Param('loop_reliability', 'auto', 'command subscription: reliable, best_effort or auto '
          '(best effort in real time: a repaired command comes too late and holds back newer '
          'ones, the last one is held instead; reliable in lockstep)', choices=LOOP_RELIABILITY),
))


class RealTimeClock:
    """The real-time mode: a wall-clock timer ticks at every sampling instant t_k; the tick
    publishes sample k and latches the command answering sample k-1 for [t_k, t_(k+1)]. That
    period is integrated as soon as the command answering k arrives, or at the next tick.

    The timer runs in the node's executor: steps and command callbacks share one thread, so a
    command never waits for the GIL behind a spinning loop thread.
    """

    name = 'realtime'

    def __init__(self, sim: SimulatorNode):
        from rclpy.clock import Clock as RclClock
        from rclpy.clock import ClockType
        self.sim = sim
        self.last_tick = None
        self.latched = (0.0, 0.0)       # force for the period after the current sample
        self.timer = sim.create_timer(sim.period, self.tick,
                                      clock=RclClock(clock_type=ClockType.STEADY_TIME))

    def time_base(self) -> float:
        return time.time()

    def tick(self) -> None:
        """Sampling instant t_k: publish sample k, latch the command answering sample k-1."""
        sim, now = self.sim, time.monotonic()
        if not sim.configured:          # an event queued before cleanup
            return
        if self.last_tick is not None:
            missed = int((now - self.last_tick) / sim.period + 0.5) - 1
            if missed > 0:
                sim.monitor.overrun(missed)
        self.last_tick = now
        if not sim.next_ready:
            sim.integrate(self.latched)
        with sim.lock:
            answered = sim.supervisor.last_counter
        sim.monitor.deadline_check(answered, sim.counter)
        sim.publish_next()
        self.latched, _ = sim.supervised_force()

    def command_accepted(self, counter: int) -> None:
        sim = self.sim
        if counter == sim.counter and not sim.next_ready:
            sim.integrate(self.latched)

    def reset(self) -> None:
        self.sim.time_base = self.time_base()
        self.latched = (0.0, 0.0)


class LockstepClock:
    """The lockstep mode: after the first command the plant advances one period whenever the
    command answering the previous sample is there (or after ``lockstep_timeout`` of wall time,
    a deadline miss). Time starts at 0 and /clock is published from the samples' stamps."""

    name = 'lockstep'

    def __init__(self, sim: SimulatorNode, timeout: float):
        self.sim = sim
        self.timeout = timeout
        self.started = False            # waits for the first command
        self.wait_since = time.monotonic()
        # polls for a late command (wall time) at a tenth of the timeout: a faster poll only
        # costs executor iterations that the states and commands of the loop need
        self.timer = sim.create_timer(max(0.001, timeout / 10.0), self.watch)

    def time_base(self) -> float:
        return 0.0

    def watch(self) -> None:
        """Step on timeout when the awaited command does not come."""
        sim = self.sim
        if not sim.configured:          # an event queued before cleanup
            return
        if not self.started:
            if time.monotonic() - self.wait_since > 0.2:   # re-announce state 0 until answered
                sim.publish_state()
                self.wait_since = time.monotonic()
            return
        if time.monotonic() - self.wait_since > self.timeout:
            force, answered = sim.supervised_force()
            sim.monitor.deadline_check(answered, sim.counter - 1)
            self.advance(force)

    def advance(self, force) -> None:
        self.sim.step(force)
        self.wait_since = time.monotonic()

    def command_accepted(self, counter: int) -> None:
        sim = self.sim
        if not self.started:
            # step 0 has no command answering a previous state: it runs with zero force
            self.started = True
            self.advance((0.0, 0.0))
        # the step from state k uses the command answering state k - 1
        if counter == sim.counter - 1:
            self.advance(sim.supervised_force()[0])

    def reset(self) -> None:
        self.started = False


class SimulatorNode(ManagedNode):
    """The simulated robot as a managed node (the hardware component of ros2_control):

    * configure: robot parameters, plant, sensors, publishers; the loop starts with the drives
      off (sensors and ground truth published, commands answered but not applied, zero force),
      as a robot's encoders and gauges report while its drives are disabled;
    * activate: drives on, the latest valid command is applied;
    * deactivate: drives off: the force ramps to zero over watchdog_ramp_time (the watchdog's
      ramp), the plant keeps running (a robot's physics does not pause);
    * cleanup / shutdown: the loop stops, plant and publishers are released.
    """

    def __init__(self, **kwargs):
        super().__init__('simulator', PARAMS, **kwargs)
        self.robot = None
        self.pacing = None

    def configure(self) -> None:
        v = self.parameters
        try:
            self.robot_params = load_parameters(v['robot_parameters'] or None)
        except ParameterError as error:
            raise ParameterError(f'simulator: robot_parameters: {error}') from None
        lockstep = v['clock_mode'] == 'lockstep'
        self.robot = simulated_robot(self.robot_params, v['plant_model'])
        self.period = self.robot_params.control_period
        rate = self.robot_params.control_rate
        self.supervisor = CommandSupervisor.for_robot(
            self.robot_params, v['watchdog_timeout'], v['watchdog_ramp_time'],
            max_age=max(1, int(v['watchdog_timeout'] / self.period)))
        self.supervisor.disable(0.0)
        self.logged_trip = ''
        self.robot_period = RobotPeriod(self.robot, self.supervisor, self.period)
        self.lock = threading.Lock()     # the supervisor's: commands arrive on the executor
        self.monitor = LoopMonitor()
        self.max_step_time = 0.0
        self.rejected_reported = 0
        self.joint_every = max(1, round(rate / v['joint_states_rate_hz']))
        self.monitor_every = max(1, round(rate / v['monitor_rate_hz']))
        self.clock_every = max(1, round(rate / v['clock_rate_hz']))
        self.marker_every = max(1, round(rate / v['markers_rate_hz']))
        self.diag_every = max(1, round(rate / v['diagnostics_rate_hz']))
        own = self.own

        def pub(message_type, topic, qos, every=1):
            # lockstep: deep enough for the readers' pacing (lambda_common.pacing)
            return own(self.create_publisher(message_type, topic, lockstep_depth(qos, every)
                                             if lockstep else qos))
        # offer a deadline (a subscriber's requested deadline must not be shorter): 2 ms, the
        # shortest state_timeout a controller accepts
        self.sensor_pub = pub(SensorSample, SENSOR_TOPIC, loop_qos(deadline_s=0.002))
        self.sensor_monitor_pub = pub(SensorSample, SENSOR_MONITOR_TOPIC, slow_qos(),
                                      self.monitor_every)
        self.truth = v['publish_ground_truth']
        self.state_pub = pub(RobotState, GROUND_TRUTH_TOPIC,
                             loop_qos(deadline_s=0.002)) if self.truth else None
        self.monitor_pub = pub(RobotState, GROUND_TRUTH_MONITOR_TOPIC, slow_qos(),
                               self.monitor_every) if self.truth else None
        # the frames come from the true state: with its monitor, or not at all
        self.tf_pub = pub(TFMessage, TF_TOPIC, slow_qos(), self.monitor_every) \
            if self.truth else None
        self.joint_pub = pub(JointState, JOINT_STATES_TOPIC, slow_qos(), self.joint_every)
        self.marker_pub = pub(MarkerArray, MARKERS_TOPIC, slow_qos(), self.marker_every)
        self.diag_pub = pub(DiagnosticArray, DIAGNOSTICS_TOPIC, slow_qos(), self.diag_every)
        self.stats_pub = pub(LoopStatistics, LOOP_STATISTICS_TOPIC, slow_qos(), self.diag_every)
        self.clock_pub = pub(Clock, CLOCK_TOPIC, clock_qos(), self.clock_every) \
            if lockstep else None
        advertise_robot(self, self.robot_params)
        # lockstep: a recorder that falls behind holds the simulator back (and the controller
        # with it), instead of losing samples
        self.pacing = ReaderPacing([p for p in (
            self.sensor_pub, self.sensor_monitor_pub, self.state_pub, self.monitor_pub,
            self.tf_pub, self.joint_pub, self.marker_pub, self.diag_pub, self.stats_pub,
            self.clock_pub)
            if p is not None], self.get_logger()) if lockstep else None
        own(self.create_subscription(ActuatorCommand, COMMAND_TOPIC, self.on_command,
                                      loop_qos(reliability=v['loop_reliability'],
                                               simulated_time=lockstep), raw=True))
        own(self.create_service(ResetSimulator, RESET_SERVICE, self.on_reset))
        own(self.create_service(Trigger, ACKNOWLEDGE_SERVICE, self.on_acknowledge))
        self.messages = RobotMessages.for_robot(self.robot, round(10.0 * v['markers_rate_hz']))
        self.frames = RobotFrames()
        self.stamp = to_stamp(0.0)
        self.sample = self.robot.sample()
        self.next_ready = False          # the sample after the newest published one is ready
        self.integration_time = 0.0
        self.clock = LockstepClock(self, v['lockstep_timeout']) if lockstep \
            else RealTimeClock(self)
        own(self.clock.timer)
        self.time_base = self.clock.time_base()
        self.publish_state()
        self.get_logger().info(
            f"simulator: {v['clock_mode']} at {rate:.0f} Hz, {self.robot.description}, "
            f'parameter set {self.robot_params.hash}; drives off until activated')

    def activate(self) -> None:
        with self.lock:
            self.supervisor.enable(self.sim_time)

    def deactivate(self) -> None:
        with self.lock:
            self.supervisor.disable(self.sim_time)

    def release(self) -> None:
        if self.robot is not None:
            self.robot.close()          # ends the exact plant's solver thread
            self.robot = None
        self.pacing = None              # its publishers are released with the node's own

    @property
    def robot_fault(self) -> str:
        """The plant's fault or the drives' latched trip ('' if neither)."""
        return self.robot_period.robot_fault

    @property
    def fault(self) -> str:
        """Why the plant stopped ('' while it runs)."""
        return self.robot_period.fault

    @property
    def counter(self) -> int:
        """The number of the newest published sample."""
        return self.robot_period.counter

    @property
    def sim_time(self) -> float:
        """Its robot time (s)."""
        return self.robot_period.time

    # --- stepping (shared by both clock modes) -----------------------------------------------

    def supervised_force(self) -> tuple[tuple, int]:
        """Force of the held command (or watchdog ramp) from now on, and the newest sample a
        command has answered."""
        with self.lock:
            return self.robot_period.force(), self.supervisor.last_counter

    def integrate(self, force) -> None:
        """Integrate the period after the newest published sample with ``force`` held (the
        result is the next sample, published by the next step or tick)."""
        t0 = time.perf_counter()
        running = not self.robot_period.fault
        self.robot_period.integrate(force)
        if running and self.robot_period.fault:
            self.get_logger().error(f'plant stopped: {self.robot_period.fault}')
        trip = self.supervisor.trip
        if trip != self.logged_trip:        # latched here (the watchdog) or by a command
            if trip:
                self.get_logger().error(f'drives tripped: {trip}; no command is applied until '
                                        'the acknowledge (/lambda/acknowledge)')
            self.logged_trip = trip
        self.sample = self.robot_period.sample()
        self.next_ready = True
        self.integration_time = time.perf_counter() - t0
        self.monitor.phase('integrate', self.integration_time)

    def step(self, force) -> None:
        """Advance one period with ``force`` held and publish the new sample."""
        self.integrate(force)
        self.publish_next()

    def publish_next(self) -> None:
        """Publish the integrated sample as the next one, then the decimated topics."""
        t0 = time.perf_counter()
        self.robot_period.next_sample()
        self.next_ready = False
        self.publish_state()
        published = time.perf_counter() - t0
        self.monitor.phase('publish', published)
        dt = self.integration_time + published   # step time: CPU of the step
        self.monitor.step_done(dt)
        self.max_step_time = max(self.max_step_time, dt)
        if self.counter % self.joint_every == 0:
            self.publish_joint_states()
        if self.counter % self.marker_every == 0:
            self.publish_markers()
        if self.counter % self.diag_every == 0:
            self.publish_diagnostics()

    # --- ROS callbacks --------------------------------------------------------------------

    def on_command(self, data: bytes) -> None:
        """An ActuatorCommand's CDR bytes (lambda_common.cdr: no message object)."""
        received = time.perf_counter()
        if not self.configured:         # an event queued before cleanup
            return
        try:
            msg = decode_actuator_command(data)
        except CdrError as error:
            reason = str(error)
            with self.lock:
                self.supervisor.refuse_malformed()
        else:
            with self.lock:
                reason = self.supervisor.offer(msg.state_counter, msg.force, self.counter,
                                               self.sim_time)
        if reason:
            self.get_logger().warning(f'command rejected: {reason} (total rejected '
                                      f'{self.supervisor.counts.rejected})',
                                      throttle_duration_sec=1.0)
            return
        self.monitor.command_received(msg.state_counter, received)
        self.clock.command_accepted(msg.state_counter)

    def on_acknowledge(self, _request, response):
        """The operator's acknowledge of a drive trip (the reason logged); a reset of the
        robot does not clear one."""
        if not self.configured:
            response.success, response.message = False, 'the simulator is not configured'
            return response
        with self.lock:
            reason = self.supervisor.acknowledge(self.sim_time)
        response.success, response.message = acknowledged(self.get_logger(), reason)
        return response

    def on_reset(self, request, response):
        if not self.configured:
            response.success, response.message = False, 'the simulator is not configured'
            return response
        try:
            with self.lock:
                self.sample = self.robot_period.reset(None if request.use_home
                                                 else list(request.sled_position))
                self.monitor.reset()
                self.clock.reset()
                self.next_ready = False
        except ValueError as error:
            response.success, response.message = False, str(error)
            return response
        self.publish_state()
        response.success = True
        return response

    # --- publishing -----------------------------------------------------------------------

    def publish_state(self) -> None:
        """The sample of the current instant: sensors first (the loop's input), then the
        ground truth and /clock."""
        stamp = to_stamp(self.time_base + self.sim_time)
        status = robot_status(self.robot_fault, self.supervisor.watchdog_active,
                              self.supervisor.enabled)
        self.stamp = stamp
        self.monitor.sample_published(self.counter, time.perf_counter())
        monitored = self.counter % self.monitor_every == 0
        sensors = self.messages.sensors(self.robot.measure(), self.counter, stamp, status)
        self.sensor_pub.publish(sensors)
        if monitored:
            self.sensor_monitor_pub.publish(sensors)
        if self.clock_pub is not None and self.counter % self.clock_every == 0:
            self.clock_pub.publish(Clock(clock=stamp))
        if self.state_pub is not None:
            m = self.messages.ground_truth(self.sample, self.counter, stamp, status)
            self.state_pub.publish(m)
            if monitored:
                self.monitor_pub.publish(m)
                self.tf_pub.publish(self.frames.encode(self.sample.q, self.sample.tip, stamp))
        if self.pacing is not None:
            self.pacing.published()

    def publish_joint_states(self) -> None:
        self.joint_pub.publish(self.messages.joint_states(self.sample, self.stamp))

    def publish_markers(self) -> None:
        self.marker_pub.publish(self.messages.markers(self.robot.deformed_arms(), self.sample,
                                                      self.stamp))

    def publish_diagnostics(self) -> None:
        """Loop statistics of the window since the last report, and the diagnostics summary."""
        window = self.monitor.take_window()
        c = self.supervisor.counts
        self.stats_pub.publish(loop_statistics(window, self.clock.name,
                                               c.rejected - self.rejected_reported, self.stamp))
        self.rejected_reported = c.rejected
        latency = np.array(window.latency_us or [np.nan])
        times = np.array(window.step_time_us or [np.nan])
        m = self.monitor
        values = {
            'clock_mode': self.clock.name,
            'steps': self.counter, 'step_time_p50_us': float(np.median(times)),
            'step_time_p99_us': float(np.percentile(times, 99)),
            'step_time_max_us': self.max_step_time * 1e6,
            'latency_p50_us': float(np.median(latency)),
            'latency_p99_us': float(np.percentile(latency, 99)),
            'latency_max_us': float(np.max(latency)),
            'overruns': m.total_overruns, 'deadline_misses': m.total_deadline_misses,
            'commands_accepted': c.accepted, 'commands_rejected': c.rejected,
            'rejected_non_finite': c.rejected_non_finite, 'rejected_length': c.rejected_length,
            'rejected_malformed': c.rejected_malformed,
            'rejected_implausible': c.rejected_implausible, 'rejected_slew': c.rejected_slew,
            'rejected_stale': c.rejected_stale, 'rejected_future': c.rejected_future,
            'watchdog_active': self.supervisor.watchdog_active, 'fault': self.robot_fault,
            'drives_enabled': self.supervisor.enabled,
            'commands_not_applied': c.not_applied,
        }
        self.diag_pub.publish(diagnostics('lambda_robot_sim: loop', 'lambda_robot_sim', values,
                                          self.robot_fault, self.supervisor.watchdog_active,
                                          self.stamp))
        gc.collect(1)   # young generations only, off the step (lambda_common.process)


def main(argv=None) -> int:
    return run_node(SimulatorNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
