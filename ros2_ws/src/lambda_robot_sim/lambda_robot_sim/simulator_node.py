"""`ros2 run lambda_robot_sim simulator`: the simulated lambda robot (hardware stand-in).

Publishes every step what the robot's sensors measured on /lambda/sensors (encoders, strain
gauges: the controllers' input) and the true state on /lambda/ground_truth (evaluation only;
off with publish_ground_truth:=false, as on hardware), joint states, markers of the deformed
arms, diagnostics and the loop's timing (/lambda/loop_statistics); applies the latest valid
command from /lambda/command (zero-order hold, saturation, watchdog ramp). The command answering
sample k acts over the interval from sample k+1 to k+2: one sample of delay, the same in both
clock modes and in the offline closed loop, like a drive that latches its input at the sampling
instants (so the plant does not depend on how early within the period a command arrived):

* realtime: steps on a wall-clock timer. The tick at t_k publishes sample k first (like a drive
  sampling at t_k) and latches the command answering sample k-1 for [t_k, t_(k+1)] (a deadline
  miss if it is not there). That interval is integrated ahead, as soon as the command answering
  sample k has arrived (its force is already latched, so nothing depends on when), or at the
  next tick at the latest: the controller gets the whole period, and in a composed process the
  integration never runs between a state and its command. Skipped timer periods are overruns.
* lockstep: publishes /clock; after the first command arrives it advances one step whenever the
  command answering the previous state is there (or after lockstep_timeout of wall time, a
  deadline miss), so a whole experiment runs as fast as the computers allow and is deterministic.
"""
from __future__ import annotations

import collections
import dataclasses
import gc
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from lambda_common.node import LambdaNode, Param, ParameterError
from lambda_common.process import run_node
from lambda_common.stamps import to_stamp
from lambda_common.topics import (
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    DIAGNOSTICS_TOPIC,
    GROUND_TRUTH_MONITOR_TOPIC,
    GROUND_TRUTH_TOPIC,
    JOINT_NAMES,
    JOINT_STATES_TOPIC,
    LOOP_RELIABILITY,
    LOOP_STATISTICS_TOPIC,
    MARKERS_TOPIC,
    RESET_SERVICE,
    SENSOR_TOPIC,
    clock_qos,
    loop_qos,
    slow_qos,
)
from lambda_dynamics.parameters import ParameterError as RobotParameterError
from lambda_dynamics.parameters import load_parameters
from lambda_hardware.driver import PLANT_MODELS, PlantFault, simulated_robot
from lambda_hardware.loop_monitor import LoopMonitor
from lambda_hardware.supervisor import CommandSupervisor
from lambda_msgs.msg import ActuatorCommand, LoopStatistics, RobotState, SensorSample
from lambda_msgs.srv import ResetSimulator

PARAMS = (
    Param('robot_parameters', '', 'robot parameter file (YAML); empty: the default set'),
    Param('plant_model', 'exact', 'exact (geometrically exact beams, drives, friction) or ffrf '
          '(the floating-frame plant: fast)', choices=PLANT_MODELS),
    Param('clock_mode', 'realtime', 'realtime or lockstep', choices=('realtime', 'lockstep')),
    Param('joint_states_rate_hz', 100.0, 'rate of /joint_states', 1.0, 1000.0),
    Param('clock_rate_hz', 100.0, 'lockstep: rate of /clock in simulated time (every node on '
          'sim time takes each /clock message in Python; the loop itself runs on the stamps '
          'of the state samples)', 1.0, 5000.0),
    Param('publish_ground_truth', True, 'publish the true state (/lambda/ground_truth and its '
          'decimated monitor); false: only what a real robot has, its sensors'),
    Param('monitor_rate_hz', 100.0, 'rate of /lambda/ground_truth_monitor (decimated ground '
          'truth)', 1.0, 1000.0),
    Param('markers_rate_hz', 30.0, 'rate of /lambda/markers', 0.1, 100.0),
    Param('diagnostics_rate_hz', 1.0, 'rate of /diagnostics and /lambda/loop_statistics',
          0.1, 10.0),
    Param('watchdog_timeout', 0.005, 's without a valid command before the ramp to zero',
          0.0005, 10.0),
    Param('watchdog_ramp_time', 0.02, 's of the linear force ramp to zero', 0.0, 10.0),
    Param('lockstep_timeout', 0.1, 'lockstep: wall s to wait for a command before stepping '
          '(long enough that a busy controller never misses its turn: determinism)',
          0.001, 10.0),
    Param('loop_reliability', 'auto', 'command subscription: reliable, best_effort or auto '
          '(best effort in real time: a repaired command comes too late and holds back newer '
          'ones, the last one is held instead; reliable in lockstep)', choices=LOOP_RELIABILITY),
)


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
        sim.create_timer(sim.period, self.tick, clock=RclClock(clock_type=ClockType.STEADY_TIME))

    def time_base(self) -> float:
        return time.time()

    def tick(self) -> None:
        """Sampling instant t_k: publish sample k, latch the command answering sample k-1."""
        sim, now = self.sim, time.monotonic()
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
        sim.create_timer(max(0.001, timeout / 10.0), self.watch)

    def time_base(self) -> float:
        return 0.0

    def watch(self) -> None:
        """Step on timeout when the awaited command does not come."""
        sim = self.sim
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


class SimulatorNode(LambdaNode):
    def __init__(self, **kwargs):
        super().__init__('simulator', PARAMS, **kwargs)
        v = self.parameters
        try:
            self.robot_params = load_parameters(v['robot_parameters'] or None)
        except RobotParameterError as error:
            raise ParameterError(f'simulator: robot_parameters: {error}') from None
        self.robot = simulated_robot(self.robot_params, v['plant_model'])
        self.period = self.robot_params.control_period
        rate = self.robot_params.control_rate
        lockstep = v['clock_mode'] == 'lockstep'
        self.supervisor = CommandSupervisor(self.robot_params.force_limit, v['watchdog_timeout'],
                                            v['watchdog_ramp_time'],
                                            max_age=max(1, int(v['watchdog_timeout'] /
                                                               self.period)))
        self.lock = threading.Lock()
        self.counter = 0
        self.fault = ''
        self.monitor = LoopMonitor()
        self.max_step_time = 0.0
        self.rejected_reported = 0
        self.joint_every = max(1, round(rate / v['joint_states_rate_hz']))
        self.monitor_every = max(1, round(rate / v['monitor_rate_hz']))
        self.clock_every = max(1, round(rate / v['clock_rate_hz']))
        self.marker_every = max(1, round(rate / v['markers_rate_hz']))
        self.tip_trail = collections.deque(maxlen=max(2, round(10.0 * v['markers_rate_hz'])))
        self.diag_every = max(1, round(rate / v['diagnostics_rate_hz']))
        # offer a deadline (a subscriber's requested deadline must not be shorter): 2 ms, the
        # shortest state_timeout a controller accepts
        self.sensor_pub = self.create_publisher(SensorSample, SENSOR_TOPIC,
                                                loop_qos(deadline_s=0.002))
        self.truth = v['publish_ground_truth']
        self.state_pub = self.create_publisher(RobotState, GROUND_TRUTH_TOPIC,
                                               loop_qos(deadline_s=0.002)) if self.truth else None
        self.monitor_pub = self.create_publisher(RobotState, GROUND_TRUTH_MONITOR_TOPIC,
                                                 slow_qos()) if self.truth else None
        self.joint_pub = self.create_publisher(JointState, JOINT_STATES_TOPIC, slow_qos())
        self.marker_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, slow_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, slow_qos())
        self.stats_pub = self.create_publisher(LoopStatistics, LOOP_STATISTICS_TOPIC, slow_qos())
        self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, clock_qos()) \
            if lockstep else None
        self.create_subscription(ActuatorCommand, COMMAND_TOPIC, self.on_command,
                                 loop_qos(reliability=v['loop_reliability'],
                                          simulated_time=lockstep))
        self.create_service(ResetSimulator, RESET_SERVICE, self.on_reset)
        self.state_msg = RobotState()
        self.state_msg.header.frame_id = 'rail'
        self.state_msg.elastic_arm = self.robot.elastic_arm.tolist()
        layout = self.robot.sensor_layout
        self.sensor_msg = SensorSample(strain_arm=list(layout.gauge_arm),
                                       strain_position=list(layout.gauge_x))
        self.sensor_msg.header.frame_id = 'rail'
        self.sample = self.robot.sample()
        self.next_ready = False          # the sample after the newest published one is ready
        self.integration_time = 0.0
        self.clock = LockstepClock(self, v['lockstep_timeout']) if lockstep \
            else RealTimeClock(self)
        self.time_base = self.clock.time_base()
        self.publish_state()
        self.get_logger().info(
            f"simulator: {v['clock_mode']} at {rate:.0f} Hz, {self.robot.description}, "
            f'parameter set {self.robot_params.hash}')

    @property
    def sim_time(self) -> float:
        return self.counter * self.period

    # --- stepping (shared by both clock modes) -----------------------------------------------

    def supervised_force(self) -> tuple[tuple, int]:
        """Force of the held command (or watchdog ramp) from now on, and the newest sample a
        command has answered."""
        with self.lock:
            return self.supervisor.force_for_step(self.sim_time), self.supervisor.last_counter

    def integrate(self, force) -> None:
        """Integrate the period after the newest published sample with ``force`` held (the
        result is the next sample, published by the next step or tick)."""
        t0 = time.perf_counter()
        if not self.fault:
            try:
                self.sample = self.robot.step(force, self.period)
            except PlantFault as error:
                self.fault = str(error)
                self.sample = dataclasses.replace(self.sample, applied_force=(0.0, 0.0))
                self.get_logger().error(f'plant stopped: {error}')
        self.next_ready = True
        self.integration_time = time.perf_counter() - t0

    def step(self, force) -> None:
        """Advance one period with ``force`` held and publish the new sample."""
        self.integrate(force)
        self.publish_next()

    def publish_next(self) -> None:
        """Publish the integrated sample as the next one, then the decimated topics."""
        t0 = time.perf_counter()
        self.counter += 1
        self.next_ready = False
        self.publish_state()
        dt = self.integration_time + time.perf_counter() - t0   # step time: CPU of the step
        self.monitor.step_done(dt)
        self.max_step_time = max(self.max_step_time, dt)
        if self.counter % self.joint_every == 0:
            self.publish_joint_states()
        if self.counter % self.marker_every == 0:
            self.publish_markers()
        if self.counter % self.diag_every == 0:
            self.publish_diagnostics()

    # --- ROS callbacks --------------------------------------------------------------------

    def on_command(self, msg: ActuatorCommand) -> None:
        received = time.perf_counter()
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

    def on_reset(self, request, response):
        try:
            with self.lock:
                self.sample = self.robot.reset(None if request.use_home
                                               else list(request.sled_position))
                self.supervisor.reset(0.0)
                self.counter = 0
                self.fault = ''
                self.monitor.reset()
                self.clock.reset()
                self.next_ready = False
        except ValueError as error:
            response.success, response.message = False, str(error)
            return response
        self.publish_state()
        response.success = True
        return response

    def destroy_node(self) -> None:
        self.robot.close()          # ends the exact plant's solver thread
        super().destroy_node()

    # --- publishing -----------------------------------------------------------------------

    def publish_state(self) -> None:
        """The sample of the current instant: sensors first (the loop's input), then the
        ground truth and /clock."""
        s, m = self.sample, self.state_msg
        t = self.time_base + self.sim_time
        stamp = to_stamp(t)
        status = (RobotState.STATUS_FAULT if self.fault else
                  RobotState.STATUS_WATCHDOG if self.supervisor.watchdog_active else
                  RobotState.STATUS_OK)
        reading, sm = self.robot.measure(), self.sensor_msg
        sm.header.stamp = stamp
        sm.counter = self.counter
        sm.sled_position = reading.sled_position
        sm.strain = reading.strain.tolist()
        sm.acceleration = reading.acceleration.tolist()
        sm.drive_force = reading.drive_force
        sm.status = status
        self.monitor.sample_published(self.counter, time.perf_counter())
        self.sensor_pub.publish(sm)
        if self.clock_pub is not None and self.counter % self.clock_every == 0:
            self.clock_pub.publish(Clock(clock=stamp))
        if self.state_pub is None:
            return
        m.header.stamp = stamp
        m.counter = self.counter
        q, qd = s.q, s.qd
        m.sled_position = q[0:2]
        m.sled_velocity = qd[0:2]
        m.joint_angle = q[2:4]
        m.joint_rate = qd[2:4]
        m.elastic_position = q[4:].tolist()
        m.elastic_velocity = qd[4:].tolist()
        m.tip_position.x, m.tip_position.y = float(s.tip[0]), float(s.tip[1])
        m.tip_velocity.x, m.tip_velocity.y = float(s.tip_velocity[0]), float(s.tip_velocity[1])
        m.applied_force = s.applied_force
        m.status = status
        self.state_pub.publish(m)
        if self.counter % self.monitor_every == 0:
            self.monitor_pub.publish(m)

    def publish_joint_states(self) -> None:
        q, qd = self.sample.q, self.sample.qd
        msg = JointState(name=JOINT_NAMES, position=q[:4].tolist(), velocity=qd[:4].tolist(),
                         effort=list(self.sample.applied_force) + [0.0, 0.0])
        msg.header.stamp = self.sensor_msg.header.stamp
        self.joint_pub.publish(msg)

    def publish_markers(self) -> None:
        """The deformed arms, the sleds and the true tip's trail (the last 10 s)."""
        arms = self.robot.deformed_arms()
        self.tip_trail.append(Point(x=float(self.sample.tip[0]), y=float(self.sample.tip[1])))
        out = MarkerArray()
        for i, (line, colour) in enumerate(zip(arms, ((0.1, 0.4, 0.9), (0.9, 0.4, 0.1)))):
            mk = Marker(ns='lambda_robot', id=i, type=Marker.LINE_STRIP, action=Marker.ADD)
            mk.header.frame_id = 'rail'
            mk.header.stamp = self.sensor_msg.header.stamp
            mk.scale.x = 0.01
            mk.color.r, mk.color.g, mk.color.b, mk.color.a = (*colour, 1.0)
            mk.pose.orientation.w = 1.0
            mk.points = [Point(x=float(x), y=float(y)) for x, y in line]
            out.markers.append(mk)
        for i, s in enumerate(self.sample.q[:2]):
            mk = Marker(ns='lambda_robot', id=10 + i, type=Marker.CUBE, action=Marker.ADD)
            mk.header = out.markers[0].header
            mk.pose.position.x = float(s)
            mk.pose.orientation.w = 1.0
            mk.scale.x, mk.scale.y, mk.scale.z = 0.06, 0.04, 0.03
            mk.color.r = mk.color.g = mk.color.b = 0.5
            mk.color.a = 1.0
            out.markers.append(mk)
        trail = Marker(ns='tip_trail', id=20, type=Marker.LINE_STRIP, action=Marker.ADD)
        trail.header = out.markers[0].header
        trail.scale.x = 0.002
        trail.color.r, trail.color.g, trail.color.b, trail.color.a = 0.1, 0.7, 0.2, 1.0
        trail.pose.orientation.w = 1.0
        trail.points = list(self.tip_trail)
        out.markers.append(trail)
        self.marker_pub.publish(out)

    def publish_diagnostics(self) -> None:
        """Loop statistics of the window since the last report, and the diagnostics summary."""
        window = self.monitor.take_window()
        c = self.supervisor.counts
        stats = LoopStatistics(clock_mode=self.clock.name,
                               first_counter=max(0, window.first_counter),
                               last_counter=max(0, window.last_counter),
                               overruns=window.overruns, deadline_misses=window.deadline_misses,
                               latency_us=window.latency_us, step_time_us=window.step_time_us,
                               commands_rejected=c.rejected - self.rejected_reported)
        stats.header.stamp = self.sensor_msg.header.stamp
        self.rejected_reported = c.rejected
        self.stats_pub.publish(stats)
        latency = np.array(window.latency_us or [np.nan])
        times = np.array(window.step_time_us or [np.nan])
        level = (DiagnosticStatus.ERROR if self.fault else
                 DiagnosticStatus.WARN if self.supervisor.watchdog_active else DiagnosticStatus.OK)
        m = self.monitor
        values = {
            'clock_mode': stats.clock_mode,
            'steps': self.counter, 'step_time_p50_us': float(np.median(times)),
            'step_time_p99_us': float(np.percentile(times, 99)),
            'step_time_max_us': self.max_step_time * 1e6,
            'latency_p50_us': float(np.median(latency)),
            'latency_p99_us': float(np.percentile(latency, 99)),
            'latency_max_us': float(np.max(latency)),
            'overruns': m.total_overruns, 'deadline_misses': m.total_deadline_misses,
            'commands_accepted': c.accepted, 'commands_rejected': c.rejected,
            'rejected_non_finite': c.rejected_non_finite, 'rejected_length': c.rejected_length,
            'rejected_stale': c.rejected_stale, 'rejected_future': c.rejected_future,
            'watchdog_active': self.supervisor.watchdog_active, 'fault': self.fault,
        }
        status = DiagnosticStatus(level=level, name='lambda_robot_sim: loop',
                                  hardware_id='lambda_robot_sim',
                                  message=self.fault or ('watchdog: forces ramped to zero'
                                                         if self.supervisor.watchdog_active
                                                         else 'running'),
                                  values=[KeyValue(key=k, value=str(v))
                                          for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.sensor_msg.header.stamp
        self.diag_pub.publish(msg)
        gc.collect(1)   # young generations only, off the step (lambda_common.process)


def main(argv=None) -> int:
    return run_node(SimulatorNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
