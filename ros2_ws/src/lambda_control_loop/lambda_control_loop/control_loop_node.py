"""`ros2 run lambda_control_loop control_loop`: the robot, its estimator and its control law in
one process and one real-time thread (the default deployment; ros2_control's pattern).

The loop (lambda_control.control_loop) reads the driver (the simulated robot here, real
drives later), runs the observer (or the oracle) and the law by direct calls, writes the
command and sleeps to an absolute deadline: no DDS, no executor, no message on its path, so a
slow subscriber, a dying participant or discovery traffic cannot stall it. ROS is at the
edges: reference chunks (/lambda/reference) and reset requests reach the loop through a
bounded inbox (executor thread); a forwarding thread hands the loop's period records to a
publisher process (``publisher_process``: the GIL stays with the loop) that publishes the
topics the separate deployment publishes (sensors, ground truth, command, estimate,
controller status, joint states, markers, diagnostics, loop statistics with per-phase timing,
/clock in lockstep), so recordings, the trajectory node and the live view work unchanged. In
real time the oldest records are dropped when the publisher falls behind (counted in the loop
statistics); in lockstep the loop waits for it (a complete recording) and otherwise runs as
fast as the computation goes.
"""
from __future__ import annotations

import math
import multiprocessing
import sys
import threading
import time

from std_srvs.srv import Trigger

from lambda_common.messages.provenance import advertise_json
from lambda_common.messages.robot import acknowledged, advertise_robot
from lambda_common.node import ManagedNode, Param, ParameterError, merge_params
from lambda_common.process import run_node
from lambda_common.stamps import to_seconds, to_stamp
from lambda_common.topics import (
    ACKNOWLEDGE_SERVICE,
    CONTROLLER_PARAMETERS_TOPIC,
    REFERENCE_TOPIC,
    RESET_SERVICE,
    reference_qos,
)
from lambda_control import assembly
from lambda_control.control_loop import CLOCK_MODES, PostedReference
from lambda_control_loop.publisher_process import (
    BatchSender,
    PublisherSettings,
    compact,
    dumps,
)
from lambda_control_loop.publisher_process import main as publisher_main
from lambda_hardware.driver import simulated_robot
from lambda_hardware.node_parameters import ROBOT_PARAMS
from lambda_hardware.supervisor import CommandSupervisor
from lambda_msgs.msg import ReferenceChunk
from lambda_msgs.srv import ResetSimulator

FORWARDER_STOP_S = 5.0     # s the forwarder may take for its last batch
PUBLISHER_STOP_S = 10.0    # s the publisher process may take to publish what it holds and end
PUBLISHER_STALL_S = 5.0    # s without taking a batch before a real-time publisher is replaced
# s a new publisher process may take to import and create its topics (seconds, more than
# PUBLISHER_STALL_S on a loaded machine: its stall is judged only once it is ready)
PUBLISHER_START_S = 60.0

PARAMS = merge_params(ROBOT_PARAMS, assembly.CONTROLLER_PARAMS, (
    Param('clock_mode', 'realtime', 'realtime (absolute deadlines on the monotonic clock) or '
          'lockstep (as fast as the computation goes, /clock published)', choices=CLOCK_MODES),
    Param('loop_priority', 80, 'SCHED_FIFO priority of the loop thread alone (1-99; 0: normal '
          'scheduling; ignored without CAP_SYS_NICE); in lockstep too, where the loop sleeps '
          'whenever it is lockstep_lead records ahead of its publisher, so it cannot starve '
          'it; realtime_priority would give it to every thread, the publisher and the '
          'middleware too', 0, 99),
    Param('gil_switch_interval', 0.005, 's a thread may hold the GIL while another waits '
          "(sys.setswitchinterval; Python's default). The publisher gives the GIL up after each "
          'record, so the loop rarely waits; shorter intervals force switches in the middle of '
          'the loop\'s work and lengthen every period (docs/realtime.md)', 0.00005, 0.1),
    Param('outbox_size', 2000, 'period records buffered for the publisher thread (real time: '
          'the oldest dropped beyond it, counted)', 10, 100000),
    Param('lockstep_lead', 20, 'lockstep: records the loop may hold for its publisher; with '
          'the two batches on their way to it, it runs at most three leads ahead of its '
          'published topics (the trajectory node follows /clock; a long lead makes its '
          'references late and the topics bursty)', 1, 10000),
))


class ControlLoopNode(ManagedNode):
    """The in-process loop as a managed node (a controller manager with its hardware):

    * configure: robot parameters, settings, plant, model, observer, publisher process; the
      loop thread starts with the drives off and the controller inactive (it estimates, and
      tares at rest, but does not command; status MODE_INACTIVE);
    * activate: drives on, the controller commands;
    * deactivate: references refused, the sleds stopped smoothly within stop_time and held
      (the drives stay on: the robot is held, not dropped);
    * cleanup / shutdown: the loop stops, what it did last is published, everything released.
    """

    stops_robot = True          # SIGINT/SIGTERM: a controlled stop first (stop_time)

    def __init__(self, **kwargs):
        super().__init__('control_loop', PARAMS, **kwargs)
        self.loop = None

    def refuse_parameter(self, name: str, value) -> str:
        if name in assembly.FEEDBACK_GAINS and self.loop is not None:
            return assembly.check_feedback_gain(self.loop.controller.law, name, value)
        return ''

    def parameter_changed(self, name: str, value) -> None:
        if name == 'stop_time' and self.loop is not None:
            self.loop.stop_time = value         # the late stop's (a float: atomic for the loop)
            self.loop.controller.stop_time = value      # a refused goal's
        if name in assembly.FEEDBACK_GAINS and self.loop is not None:
            # checked (refuse_parameter); the loop's next command takes them
            assembly.set_feedback_gain(self.loop.controller.law, name, value)
            advertise_json(self, CONTROLLER_PARAMETERS_TOPIC, self.built.description(),
                           self.described)

    def activate(self) -> None:
        self._transition(True)

    def deactivate(self) -> None:
        self._transition(False)

    def _transition(self, active: bool) -> None:
        if not self.loop.request_activation(active, self.parameters['stop_time']).wait(5.0):
            self.get_logger().error('the control loop did not apply the transition in 5 s')

    def configure(self) -> None:
        v = self.parameters
        try:
            built = assembly.from_parameters(v)
        except ParameterError as error:
            raise ParameterError(f'control_loop: {error}') from None
        params, law = built.params, built.law
        sys.setswitchinterval(v['gil_switch_interval'])
        rate = params.control_rate
        self.robot = simulated_robot(params, v['plant_model'])
        self.estimator, self.controller = built.estimator, built.controller
        supervisor = CommandSupervisor.for_robot(params, v['watchdog_timeout'],
                                                 v['watchdog_ramp_time'])
        supervisor.disable(0.0)
        every = {k: max(1, round(rate / v[f'{k}_rate_hz']))
                 for k in ('joint_states', 'monitor', 'markers', 'diagnostics', 'clock')}
        self.every = every
        self.status_every = v['status_decimation']
        self.estimate_every = v['estimate_decimation']
        self.clock_mode = v['clock_mode']
        self.loop = built.control_loop(
            self.robot, supervisor, clock_mode=self.clock_mode,
            statistics_every=every['diagnostics'],
            outbox_size=v['outbox_size'] if self.clock_mode == 'realtime' else v['lockstep_lead'],
            priority=v['loop_priority'], arms_every=every['markers'],
            stamp_time=lambda t: to_seconds(to_stamp(t)), wait_for_activation=True,
            stop_time=v['stop_time'])
        self.built = built
        self.described = advertise_json(self, CONTROLLER_PARAMETERS_TOPIC, built.description())
        self.show_gains(assembly.feedback_gain_values(law))
        self.own(self.create_subscription(ReferenceChunk, REFERENCE_TOPIC, self.on_reference,
                                          reference_qos()))
        self.own(self.create_service(ResetSimulator, RESET_SERVICE, self.on_reset))
        self.own(self.create_service(Trigger, ACKNOWLEDGE_SERVICE, self.on_acknowledge))
        advertise_robot(self, params)
        layout = self.robot.sensor_layout
        self.publisher_settings = PublisherSettings(
            clock_mode=self.clock_mode, control_law=law.name, estimator=self.estimator.name,
            publish_ground_truth=v['publish_ground_truth'], every=every,
            status_every=self.status_every, estimate_every=self.estimate_every,
            elastic_arm=self.robot.elastic_arm.tolist(), gauge_arm=list(layout.gauge_arm),
            gauge_x=list(layout.gauge_x), trail_points=round(10.0 * v['markers_rate_hz']))
        self.publisher_restarts = 0
        self.sending_since: float | None = None      # monotonic s: the pipe write under way
        self._start_publisher()
        if self.clock_mode == 'realtime':
            self.own(self.create_timer(1.0, self._watch_publisher))
        self.references_rejected = 0      # malformed chunks (the loop counts its own refusals)
        self.rejected_reported = 0
        self._stop = threading.Event()
        self.forwarder = threading.Thread(target=self.forward, name='loop_forwarder',
                                          daemon=True)
        self.loop.start()
        self.forwarder.start()
        self.get_logger().info(
            f'control_loop: {self.clock_mode} at {rate:.0f} Hz, {self.robot.description}, '
            f'{law.name} with estimator {self.estimator.name}, parameter set {params.hash}')

    # --- edges (executor thread) ------------------------------------------------------------

    def on_reference(self, msg: ReferenceChunk) -> None:
        """Copied out of the message here, applied by the loop at its next period."""
        if not self.configured:         # an event queued before cleanup
            return
        N, n = len(msg.time_offset), self.controller.n
        if msg.n_coordinates != n or len(msg.phase) != N or not math.isfinite(
                to_seconds(msg.header.stamp)):
            self.references_rejected += 1
            self.get_logger().warning(f'reference chunk rejected (shape or stamp); '
                                      f'{self.references_rejected} so far',
                                      throttle_duration_sec=1.0)
            return
        self.loop.post_reference(PostedReference(
            msg.goal_id, to_seconds(msg.header.stamp), list(msg.time_offset), list(msg.q),
            list(msg.qd), list(msg.qdd), list(msg.force_ff), list(msg.tip_position)))

    def on_reset(self, request, response):
        if not self.configured:
            response.success, response.message = False, 'the control loop is not configured'
            return response
        done = self.loop.request_reset(None if request.use_home else list(request.sled_position))
        if not done.wait(5.0):
            response.success, response.message = False, 'the control loop did not answer'
        else:
            response.success = not self.loop.reset_error
            response.message = self.loop.reset_error
        return response

    def on_acknowledge(self, _request, response):
        """The operator's acknowledge of a drive trip (the reason logged)."""
        if not self.configured:
            response.success, response.message = False, 'the control loop is not configured'
            return response
        if not self.loop.request_acknowledge().wait(5.0):
            response.success, response.message = False, 'the control loop did not answer'
            return response
        response.success, response.message = acknowledged(self.get_logger(),
                                                          self.loop.acknowledged)
        return response

    # --- the forwarding thread -------------------------------------------------------------

    def _start_publisher(self) -> None:
        """The publisher process and the pipe to it (lockstep: and the pipe of its answers)."""
        context = multiprocessing.get_context('spawn')
        self.publisher_ready = context.Event()        # set by the process once its topics exist
        self.publisher_started, self.publisher_ready_at = time.monotonic(), None
        receiver, sender = context.Pipe(duplex=False)
        acknowledged, acknowledge = context.Pipe(duplex=False) \
            if self.clock_mode == 'lockstep' else (None, None)
        self.publisher_process = context.Process(
            target=publisher_main,
            args=(receiver, acknowledge, self.publisher_settings, self.publisher_ready),
            name='control_loop_publisher', daemon=True)
        self.sender = BatchSender(sender, acknowledged, self.publisher_process.is_alive)
        self.publisher_process.start()
        receiver.close()
        if acknowledge is not None:
            acknowledge.close()

    def _watch_publisher(self) -> None:
        """Real time, on the executor: a publisher process that has taken no batch for
        PUBLISHER_STALL_S (stuck in the middleware, e.g. on the shared-memory port of a reader
        that was killed: docs/known-issues.md) is killed; the forwarder then starts a new one.
        The loop never waits for it (its outbox drops the oldest records, counted). A new
        process is judged from the moment it is ready: until then the pipe fills while it
        imports, which on a loaded machine takes longer than the stall's timeout."""
        if self._stop.is_set():
            return
        now = time.monotonic()
        if self.publisher_ready_at is None:
            if self.publisher_ready.is_set():
                self.publisher_ready_at = now
            elif now - self.publisher_started > PUBLISHER_START_S:
                self.get_logger().error(f'the publisher process did not start within '
                                        f'{PUBLISHER_START_S:.0f} s: killed')
                self.publisher_process.kill()
            return
        since = self.sending_since
        if since is not None and now - max(since, self.publisher_ready_at) > PUBLISHER_STALL_S:
            self.get_logger().error(f'the publisher process took no records for '
                                    f'{PUBLISHER_STALL_S:.0f} s: killed')
            self.publisher_process.kill()

    def _restart_publisher(self, reason: str) -> None:
        old = self.publisher_process
        if old.is_alive():
            old.kill()
        old.join(PUBLISHER_STOP_S)
        self.sender.close()
        self.publisher_restarts += 1
        self.get_logger().error(f'{reason}: publisher process restarted (restart '
                                f'{self.publisher_restarts}); the records meanwhile are lost')
        self._start_publisher()

    def forward(self) -> None:
        """Records to the publisher process, in batches (one pipe write per batch). The only
        writer of the pipe: once stopped (``release``: the loop first), it sends what the
        loop did last and ends. In real time a publisher process that ended or stalled is
        replaced (the robot's topics resume); in lockstep, where the loop waits for it, its end
        ends the node."""
        loop = self.loop
        while True:
            try:
                while not self._stop.is_set():
                    self.send(loop.take_records(0.1))
                    if loop.error is not None:
                        self.fail(f'control loop ended: {loop.error!r}')
                        return
                    if not self.publisher_process.is_alive():
                        reason = ('the publisher process ended (exit code '
                                  f'{self.publisher_process.exitcode})')
                        if self.clock_mode != 'realtime':
                            self.fail(reason)
                            return
                        self._restart_publisher(reason)
                self.send(loop.take_records(0.0))
                return
            except OSError:
                if self._stop.is_set():
                    return
                if self.clock_mode != 'realtime':
                    self.fail('the pipe to the publisher process broke')
                    return
                self._restart_publisher('the pipe to the publisher process broke')
            except Exception as error:  # noqa: BLE001 - a silent forwarder would hide the robot
                self.fail(f'forwarding to the publisher failed: {error!r}')
                return

    def send(self, records) -> None:
        if not records:
            return
        batch = [compact(r, self.controller, self.publisher_settings,
                         self.diagnostics() if r.window is not None else None)
                 for r in records]
        self.sending_since = time.monotonic()
        try:
            self.sender.send(dumps(batch))
        finally:
            self.sending_since = None

    def diagnostics(self) -> dict:
        """/diagnostics values with a statistics window (totals since start-up)."""
        loop, c = self.loop, self.loop.supervisor.counts
        m = loop.monitor
        values = {'clock_mode': self.clock_mode, 'steps': loop.counter,
                  'overruns': m.total_overruns, 'deadline_misses': m.total_deadline_misses,
                  'records_dropped': m.total_dropped,
                  'publisher_restarts': self.publisher_restarts, 'commands_accepted': c.accepted,
                  'commands_rejected': c.rejected,
                  'commands_rejected_in_window': c.rejected - self.rejected_reported,
                  'references_rejected': loop.references_rejected + self.references_rejected,
                  'references_late': loop.references_late,
                  'references_refused_inactive': loop.references_inactive,
                  'references_out_of_travel': loop.references_out_of_travel,
                  'reference_error': loop.controller.reference_error,
                  'watchdog_active': loop.supervisor.watchdog_active,
                  'drive_coasted_periods': loop.robot_period.coasted,
                  'fault': loop.robot_period.robot_fault,
                  'drives_enabled': loop.supervisor.enabled,
                  'controller_active': loop.controller.active,
                  'late_stop': loop.late_reason,
                  'loop_priority': loop.priority_error or loop.priority}
        self.rejected_reported = c.rejected
        return values

    def fail(self, reason: str) -> None:
        """The loop or its publisher failed for good: stop the loop (no more commands: the
        drives' own watchdog takes over on hardware) and end the process with exit code 1."""
        self.exit_code = 1
        loop = self.loop
        if loop is not None:
            loop.stop()
        self.get_logger().error(f'control_loop stopping: {reason}')
        self.context.try_shutdown()

    def release(self) -> None:
        """Stop the loop, publish what it did last, end the publisher, close the plant
        (cleanup, shutdown, the end of the process; also after a failed configure)."""
        if self.loop is not None:
            self.loop.stop()
        if getattr(self, 'forwarder', None) is not None:
            self._stop.set()                # it sends what the loop did last, then ends
            self.forwarder.join(FORWARDER_STOP_S)
            if self.forwarder.is_alive():   # its write waits on a publisher that reads no more
                self.get_logger().error('the publisher process took no records for '
                                        f'{FORWARDER_STOP_S:.0f} s: killed, its last records '
                                        'lost')
                self.publisher_process.kill()
                self.forwarder.join(FORWARDER_STOP_S)
            self.forwarder = None
        if getattr(self, 'sender', None) is not None:
            self.sender.close()                         # the publisher ends when it has all
            self.publisher_process.join(PUBLISHER_STOP_S)
            if self.publisher_process.is_alive():       # it ignores SIGTERM (the loop's to end)
                self.get_logger().error(f'the publisher process did not end within '
                                        f'{PUBLISHER_STOP_S:.0f} s: killed')
                self.publisher_process.kill()
                self.publisher_process.join()
            self.sender = None
        if getattr(self, 'robot', None) is not None:
            self.robot.close()
            self.robot = None
        self.loop = None


def main(argv=None) -> int:
    return run_node(ControlLoopNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
