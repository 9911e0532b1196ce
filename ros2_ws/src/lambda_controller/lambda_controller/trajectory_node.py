"""`ros2 run lambda_controller trajectory`: the follow-path action server.

On a goal it computes (or loads from the cache) the feedforward of the path, refuses an
infeasible path before anything moves, then streams the reference samples on /lambda/reference
ahead of time in chunks (each sample with the time it applies to), sends feedback, and
returns the run's tracking metrics from the decimated ground truth (/lambda/ground_truth_monitor;
without ground truth, as on hardware, the result says so and carries no metrics, and the tip
the controller estimates (/lambda/controller_status) serves for the start check and feedback).
A goal waits for the controller to finish its observer's tare (and to be active). A cancel
ends the goal's references at once (a chunk of no goal: the controller drops what was streamed
ahead), and the controller brings the sleds to rest from the desired state there
(lambda_control.controller.SledStop, closed form: nothing to plan, no jump); the goal returns
CANCELED once the robot is at rest. The action aborts when the robot's streams are lost or the
controller is deactivated, and, as joint_trajectory_controller's, when the tip error leaves the
goal's path tolerance (the robot is then brought to rest from where it is: a SledStop from the
sleds' measured state, streamed) or is beyond its goal tolerance at the end of the horizon (the
result's error_code says which; lambda_control.paths.GoalTolerances).
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
from geometry_msgs.msg import Point
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from visualization_msgs.msg import Marker, MarkerArray

from lambda_common.messages.provenance import advertise_json
from lambda_common.node import LambdaNode, Param, ParameterError
from lambda_common.process import run_node
from lambda_common.stamps import to_seconds, to_stamp
from lambda_common.topics import (
    CONTROLLER_STATUS_TOPIC,
    FOLLOW_PATH_ACTION,
    GROUND_TRUTH_MONITOR_TOPIC,
    MARKERS_TOPIC,
    PATH_PARAMETERS_TOPIC,
    REFERENCE_TOPIC,
    monitor_qos,
    reference_qos,
    slow_qos,
)
from lambda_control.controller import NO_GOAL, SledStop
from lambda_control.inversion import InfeasiblePathError, compute_feedforward
from lambda_control.metrics import METRIC_NAMES, run_metrics
from lambda_control.paths import (
    PHASE_STOP,
    GoalTolerances,
    PathError,
    load_path_config,
    make_path,
)
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import ROBOT_PARAMETERS, load_parameters
from lambda_msgs.action import FollowPath
from lambda_msgs.msg import ControllerStatus, ReferenceChunk, RobotState

# s a controller may report STOPPED before its goal aborts (a stall it recovers from is shorter)
STOPPED_GRACE = 0.5
# after a cancel: the sleds are at rest below REST_SPEED m/s (the arm's decaying vibration moves
# them a little) for REST_WINDOW s of robot time; the goal returns at the latest stop_time +
# REST_MARGIN s of robot time after the references ended
REST_SPEED = 0.005
REST_WINDOW = 0.05
REST_MARGIN = 0.5
# s after a path tolerance violation the stop from the measured state starts: its first
# samples are computed and sent in less
STOP_LEAD = 0.01
# the run metrics the goal's result has fields for (static_offset_mm: recordings and studies)
RESULT_METRICS = tuple(k for k in METRIC_NAMES
                       if k in FollowPath.Result.get_fields_and_field_types())

def stop_reason(status: ControllerStatus) -> str:
    """': <the status's stop reason>' to end a message with, '' without one."""
    return f': {status.stop_reason}' if status.stop_reason else ''


PARAMS = (
    ROBOT_PARAMETERS,
    Param('paths_file', '', 'paths.yaml with the path definitions; empty: the package default'),
    Param('feedforward', 'stable', "'stable' inversion or the naive 'rigid' feedforward",
          choices=('stable', 'rigid'),
          runtime=True),
    Param('cache_dir', '', 'feedforward cache directory; empty: ~/.cache/lambda_robot',
          runtime=True),
    Param('lookahead', 1.0, 's of references streamed ahead of the current time (real time): '
          'a trajectory node starved for longer lets the controller run out of references, '
          'which stops the sleds (a cancel or an abort replaces what is buffered at once)',
          0.01, 10.0, runtime=True),
    Param('lookahead_simulated_time', 10.0, 's of references streamed ahead on simulated time '
          '(lockstep): the simulator waits for the controller, not for this node, so a long '
          'lead keeps a slow trajectory node from falling behind the robot', 0.01, 20.0,
          runtime=True),
    Param('chunk_duration', 0.02, 's of samples per reference message (fewer, larger messages '
          'cost far less CPU in every node than one message per sample)', 0.001, 1.0,
          runtime=True),
    Param('start_delay', 0.3, 's between accepting a goal and the start of its horizon',
          0.0, 10.0,
          runtime=True),
    Param('start_tolerance', 0.005, 'm: a goal is refused when the tip is further than this '
          'from the start of its path', 1e-5, 1.0,
          runtime=True),
    Param('stop_time', 0.5, "s of the stop after a cancel (the controller's own stop_time, "
          'which stops the sleds: a cancelled goal returns once they are at rest, at the '
          'latest this plus 0.5 s of robot time after the cancel) and of the stop streamed '
          'after a path tolerance violation', 0.05, 10.0,
          runtime=True),
    Param('state_timeout', 2.0, 'wall s without a state sample, or without a controller '
          'status, before the goal aborts (the robot itself is safe sooner: controller '
          'deadline, simulator watchdog); long enough for lockstep pauses',
          0.01, 60.0,
          runtime=True),
    Param('controller_ready_timeout', 60.0, 'wall s a goal waits for the controller to finish '
          'its start-up tare (and to hear the references) before it is refused', 0.0, 600.0,
          runtime=True),
    Param('controller_nodes', ['controller', 'control_loop'], 'names of the nodes that steer '
          'the robot by the references: a goal streams only once a reference reader of one of '
          'them is in the graph and every reader there has matched this node'),
    Param('recorder_nodes', [''], 'names of the nodes that record the references (the '
          "experiment's recorder; '' none): a goal streams only once a reference reader of "
          'each is in the graph too, so that the recording holds the whole goal'),
)


class TrajectoryNode(LambdaNode):
    def __init__(self, **kwargs):
        super().__init__('trajectory', PARAMS, **kwargs)
        v = self.parameters
        try:
            self.params = load_parameters(v['robot_parameters'] or None)
            self.path_config = load_path_config(v['paths_file'] or None)
        except (ParameterError, PathError) as error:
            raise ParameterError(f'trajectory: {error}') from None
        self.v = v
        # the paths file as resolved, with the newest goal's path once one runs
        self.described = advertise_json(self, PATH_PARAMETERS_TOPIC,
                                        {'paths': self.path_config, 'goal': None})
        self.reduced = LambdaModel(self.params, 'reduced')
        self.home_tip = self.reduced.tip_position(self.reduced.home()[0])
        group = ReentrantCallbackGroup()
        self.ref_pub = self.create_publisher(ReferenceChunk, REFERENCE_TOPIC,
                                            reference_qos(writer=True))
        self.marker_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, slow_qos())
        # The decimated state (100 Hz) is enough for liveness, feedback and the result's metrics
        # (the experiment runner computes them from every recorded sample); the 1 kHz stream
        # would cost this node half a core. Raw: samples are decoded only for the metrics.
        self.state_sub = self.create_subscription(
            RobotState, GROUND_TRUTH_MONITOR_TOPIC, self.on_state,
            monitor_qos(self.get_parameter('use_sim_time').value), callback_group=group,
            raw=True)
        # the controller's status (100 Hz): its readiness, and the tip it estimates
        self.create_subscription(ControllerStatus, CONTROLLER_STATUS_TOPIC, self.on_status,
                                 slow_qos(), callback_group=group, raw=True)
        self.last_status = None
        self.last_status_wall = 0.0
        self.stopped_since: float | None = None     # monotonic s, the status STOPPED since
        self.server = ActionServer(self, FollowPath, FOLLOW_PATH_ACTION, self.execute,
                                   goal_callback=self.on_goal, cancel_callback=self.on_cancel,
                                   callback_group=group)
        self.samples = []             # raw state samples of the active goal
        self.collecting = False
        self.last_state_wall = 0.0
        self.last_state = None
        self.goal_counter = 0
        self.busy = False

    # --- subscriptions ----------------------------------------------------------------------

    def on_state(self, data: bytes) -> None:
        self.last_state_wall = time.monotonic()
        self.last_state = data
        if self.collecting:
            self.samples.append(data)       # list.append is atomic under the GIL

    def on_status(self, data: bytes) -> None:
        self.last_status_wall = time.monotonic()
        self.last_status = data

    def state(self, data: bytes) -> RobotState:
        return deserialize_message(data, RobotState)

    def status(self) -> ControllerStatus | None:
        return None if self.last_status is None \
            else deserialize_message(self.last_status, ControllerStatus)

    def fresh(self, wall: float) -> bool:
        return time.monotonic() - wall <= self.v['state_timeout']

    def current(self):
        """(robot time s, tip x, tip y) of the newest sample: the ground truth when it is
        published, else the tip the controller estimates; None when neither is alive. A
        controller that reports STOPPED is alive: whether its stop ends the goal is
        ``nobody_controls``'s to say (a stale measurement stream it recovers from does not):
        its tip is then NaN (it has no estimate), the robot alive but where unknown."""
        if self.last_state is not None and self.fresh(self.last_state_wall):
            m = self.state(self.last_state)
            return to_seconds(m.header.stamp), m.tip_position.x, m.tip_position.y
        st = self.status()
        if st is not None and self.fresh(self.last_status_wall):
            return to_seconds(st.header.stamp), st.tip_estimate[0], st.tip_estimate[1]
        return None

    def current_after(self, wall: float):
        """``current`` from a sample received after ``wall`` (monotonic s), waited for up to
        ``state_timeout``: a plan computed on a loaded machine can take longer than that
        timeout, and the newest sample from before it says nothing of the robot now. Called
        from the goal's thread (the executor takes the samples meanwhile)."""
        deadline = wall + self.v['state_timeout']
        while max(self.last_state_wall, self.last_status_wall) < wall \
                and time.monotonic() < deadline:
            time.sleep(0.01)
        return self.current()

    def ground_truth_heard(self) -> bool:
        """Whether this node receives the robot's ground truth wherever it is published: its
        reader has matched every publisher in the graph and a sample arrived. A node's
        endpoints match one by one (seconds apart on a loaded machine); a goal started before
        would judge the robot by the controller's status alone, and compute its metrics from
        part of the run."""
        published = self.count_publishers(GROUND_TRUTH_MONITOR_TOPIC)
        return published == 0 or (self.state_sub.get_publisher_count() >= published
                                  and self.last_state is not None
                                  and self.fresh(self.last_state_wall))

    def wait_for_controller(self) -> str:
        """'' once the controller commands from a finished tare and hears the references, and
        this node hears the robot's ground truth where it is published; else why the goal cannot
        start."""
        deadline = time.monotonic() + self.v['controller_ready_timeout']
        ready = (ControllerStatus.MODE_HOLD, ControllerStatus.MODE_TRACK)
        while True:
            st = self.status()
            if st is not None and self.fresh(self.last_status_wall):
                if st.mode in ready and self.references_heard()[0] \
                        and self.ground_truth_heard():
                    return ''
                if st.mode == ControllerStatus.MODE_STOPPED:
                    return f'refused: the controller is stopped ({st.stop_reason})'
            if time.monotonic() > deadline:     # an inactive one may be activated meanwhile
                if st is not None and st.mode == ControllerStatus.MODE_INACTIVE:
                    return ('refused: the controller is inactive (activate it first)'
                            + stop_reason(st))
                if st is not None and st.mode in ready:
                    if not self.ground_truth_heard():
                        return (f'refused: the robot publishes {GROUND_TRUTH_MONITOR_TOPIC} '
                                'but this node does not receive it')
                    return f'refused: {self.references_heard()[1]}'
                return ('refused: the controller is not ready (no /lambda/controller_status, '
                        'or still calibrating)' if st is None or st.mode ==
                        ControllerStatus.MODE_CALIBRATE else 'refused: no controller status')
            time.sleep(0.01)

    def nobody_controls(self) -> str:
        """Why no controller steers the robot through the goal ('' while one does): it was
        deactivated, restarted or stopped commanding, or its status stopped arriving (a dead
        one)."""
        st = self.status()
        if st is None or not self.fresh(self.last_status_wall):
            return (f"no controller status for {self.v['state_timeout']} s: the controller "
                    'died or its stream is lost')
        reason = stop_reason(st)
        if st.mode == ControllerStatus.MODE_INACTIVE:
            return ('the controller was deactivated (it stops the sleds smoothly and holds '
                    f'them){reason}')
        if st.mode == ControllerStatus.MODE_CALIBRATE:      # only at a controller's start
            return 'the controller restarted (it is calibrating): it does not follow the goal'
        if st.mode != ControllerStatus.MODE_STOPPED:
            self.stopped_since = None
            return ''
        # a stale stream the controller recovers from (a stall of the machine) is not the
        # goal's end; a latched stop (the estimator's) is
        now = time.monotonic()
        if self.stopped_since is None:
            self.stopped_since = now
        if now - self.stopped_since < STOPPED_GRACE:
            return ''
        return (f'the controller stopped commanding for {STOPPED_GRACE} s (the robot\'s '
                f'watchdog takes over){reason}')

    def streams_lost(self) -> str:
        """Why a goal ends when neither a robot state nor a controller status came for
        state_timeout: both, what became of the controller (a killed one, whose robot's
        stream stalled meanwhile) named too."""
        return (f"state stream lost: no robot state for {self.v['state_timeout']} s; "
                + self.nobody_controls())

    def references_heard(self) -> tuple[bool, str]:
        """(whether the controller's reference reader, and that of each recorder, is in the
        graph and every reader there has matched this node's writer, what is missing
        otherwise). A node's endpoints are discovered one by one: a (re)started controller can
        command while its reference reader is still unmatched, seconds on a loaded machine,
        and the readers that steer the robot are volatile, so a goal streamed before the match
        would never reach it (the robot would just hold); a recorder that matched late gets
        the references' transient-local history only while this node still runs."""
        readers = self.get_subscriptions_info_by_topic(REFERENCE_TOPIC)
        names = {i.node_name for i in readers}
        controllers = self.v['controller_nodes']
        recorders = [n for n in self.v['recorder_nodes'] if n]
        matched = self.ref_pub.get_subscription_count()
        missing = [n for n in recorders if n not in names]
        steering = bool(names.intersection(controllers))
        heard = steering and not missing and matched >= len(readers)
        if steering and missing:
            return heard, (f"the recorder does not hear the references (no reader of "
                           f"{', '.join(missing)} in the graph)")
        return heard, (f"the controller does not hear the references (no reader of "
                       f"{', '.join(controllers)} in the graph, or {matched} of {len(readers)} "
                       'readers matched)')

    # --- action -----------------------------------------------------------------------------

    def destroy_node(self) -> None:
        # rclpy's destroy_node leaves action servers alive, and with them the DDS participant
        # (see lambda_common.process.end_ros)
        self.server.destroy()
        super().destroy_node()

    def on_goal(self, goal) -> GoalResponse:
        if self.busy:
            self.get_logger().warning('goal rejected: another goal is active')
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def on_cancel(self, _goal) -> CancelResponse:
        return CancelResponse.ACCEPT

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    async def execute(self, goal_handle):
        """Runs the goal in its own thread (it paces the stream with sleeps) and awaits it, so
        the executor stays free for the state and action callbacks: any executor works, also
        the single-threaded EventsExecutor (a MultiThreadedExecutor cost this node ~30 % CPU)."""
        self.busy = True
        done = Future()

        def run():
            try:
                done.set_result(self._execute(goal_handle))
            except Exception as error:  # noqa: BLE001 - reported as the goal's failure
                self.get_logger().error(f'goal failed: {error!r}')
                done.set_result(self._abort(goal_handle, f'internal error: {error!r}'))
            finally:
                self.busy = False
                self.collecting = False

        threading.Thread(target=run, name='goal', daemon=True).start()
        return await done

    def _abort(self, goal_handle, message: str, code: int = FollowPath.Result.ABORTED,
               **fields):
        self.get_logger().error(f'goal aborted: {message}')
        goal_handle.abort()
        fields = {**dict.fromkeys(('path_tolerance_mm', 'goal_tolerance_mm', 'final_error_mm'),
                                  math.nan), **fields}
        return FollowPath.Result(success=False, error_code=code, message=message, **fields)

    def _execute(self, goal_handle):
        """Plan the goal, refuse it if it cannot start, stream it, return its metrics."""
        not_ready = self.wait_for_controller()
        if not_ready:
            return self._abort(goal_handle, not_ready, FollowPath.Result.INVALID_GOAL)
        planned = self._plan(goal_handle.request)
        if isinstance(planned, str):
            return self._abort(goal_handle, planned, FollowPath.Result.INVALID_GOAL)
        path, traj, tolerances = planned
        path_mm, goal_mm = tolerances.in_mm()
        applied = {'path_tolerance_mm': path_mm, 'goal_tolerance_mm': goal_mm}
        self.goal_counter += 1
        goal_id = self.goal_counter
        dt = float(traj.t[1] - traj.t[0])
        latest = self.current()[0]
        # on the sample grid of the robot's time base, so samples meet states exactly
        t_start = latest + dt * math.ceil((self.now() + self.v['start_delay'] - latest) / dt)
        self.samples = []
        self.collecting = True
        advertise_json(self, PATH_PARAMETERS_TOPIC, {'paths': self.path_config, 'goal': {
            'goal_id': goal_id, 'path': path.describe(), 'start_s': t_start,
            'feedforward': traj.meta['method'], **applied}}, self.described)
        self.get_logger().info(f"goal {goal_id}: path '{path.name}', {len(traj)} samples, "
                               f"{traj.meta['method']}")
        ended = self._stream(goal_handle, goal_id, traj, t_start, tolerances)
        if isinstance(ended, FollowPath.Result):       # before the horizon's end
            for key, value in {**applied, 'final_error_mm': math.nan}.items():
                setattr(ended, key, value)
            return ended
        final_error = ended
        self.collecting = False
        if not self.samples:
            metrics = dict.fromkeys(RESULT_METRICS, math.nan)
            message = 'no ground truth published: no tracking metrics'
        else:
            metrics, message = self._metrics(traj, t_start)
        violated = tolerances.violated('goal', final_error)
        fields = {**metrics, **applied, 'final_error_mm': 1e3 * final_error}
        if violated:
            return self._abort(goal_handle, '; '.join(filter(None, (violated, message))),
                               FollowPath.Result.GOAL_TOLERANCE_VIOLATED, **fields)
        goal_handle.succeed()
        self.get_logger().info(f"goal {goal_id} done: rms {metrics['rms_error_mm']:.4f} mm, "
                               f"max {metrics['max_error_mm']:.4f} mm, at the end "
                               f'{1e3 * final_error:.4f} mm')
        return FollowPath.Result(success=True, error_code=FollowPath.Result.SUCCESSFUL,
                                 message=message, **fields)

    def _plan(self, goal):
        """(path, feedforward, tolerances) of a goal, or the reason (str) it is refused."""
        if len(goal.parameter_names) != len(goal.parameter_values):
            return 'parameter_names and parameter_values differ in length'
        overrides = dict(zip(goal.parameter_names, goal.parameter_values))
        try:
            path = make_path(goal.path_name, self.home_tip, overrides, self.path_config,
                             sample_rate=self.params.control_rate)
            tolerances = GoalTolerances.for_goal(goal.path_name, goal.path_tolerance_mm,
                                                 goal.goal_tolerance_mm, self.path_config)
            traj = compute_feedforward(self.reduced, path, self.v['feedforward'],
                                       cache_dir=self.v['cache_dir'] or None)
        except (PathError, InfeasiblePathError, ValueError) as error:
            return f'refused: {error}'
        now = self.current_after(time.monotonic())
        if now is None:
            return 'no state stream from the robot'
        offset = math.hypot(now[1] - traj.tip[0, 0], now[2] - traj.tip[0, 1])
        if not math.isfinite(offset):
            return ('refused: where the tip is, is not known (no ground truth, and the '
                    'controller has no estimate: its measurement stream is stale)')
        if offset > self.v['start_tolerance']:
            # the reference would jump: saturated forces and a violent start
            return (f'refused: the tip is {1e3 * offset:.1f} mm from the start of path '
                    f"'{path.name}' (tolerance {1e3 * self.v['start_tolerance']:.1f} mm); reset "
                    'the robot or choose a path that starts there')
        return path, traj, tolerances

    def _stream(self, goal_handle, goal_id, traj, t_start, tolerances: GoalTolerances):
        """Stream the references ahead of the robot until it reaches the end of the horizon,
        with feedback, the tip error held to the path tolerance; the goal's final result if it
        was cancelled, lost or out of tolerance, else the tip error (m) at the horizon's end."""
        t_end = t_start + traj.t[-1]
        dt = float(traj.t[1] - traj.t[0])
        sent = 0
        chunk = max(1, int(round(self.v['chunk_duration'] / dt)))
        lookahead = self.v['lookahead_simulated_time' if self.get_parameter('use_sim_time').value
                           else 'lookahead']
        feedback = FollowPath.Feedback()
        last_feedback = last_marker = 0.0
        self.stopped_since = None
        while True:
            now = self.now()
            while sent < len(traj) and t_start + traj.t[sent] <= now + lookahead:
                rows = slice(sent, min(len(traj), sent + chunk))
                self.publish_chunk(goal_id, t_start + traj.t[rows], traj.phase[rows],
                                   traj.q_i[rows], traj.qd_i[rows], traj.qdd_i[rows],
                                   traj.beta[rows], traj.force[rows], traj.tip[rows],
                                   traj.tip_velocity[rows])
                sent = rows.stop
            if goal_handle.is_cancel_requested:
                # the references end now, whatever was streamed ahead: no stop to plan first
                message = self._wait_for_rest(self._end_references(goal_id, traj, t_start, now))
                goal_handle.canceled()
                return FollowPath.Result(success=False, error_code=FollowPath.Result.CANCELED,
                                         message=message)
            state = self.current()
            if state is None:
                return self._abort(goal_handle, self.streams_lost())
            t_state, tip_x, tip_y = state
            k = min(len(traj) - 1, max(0, int(round((t_state - t_start) / dt))))
            error = math.hypot(tip_x - traj.tip[k, 0], tip_y - traj.tip[k, 1])
            # (NaN: the controller has no estimate for now, and no ground truth is published)
            violated = tolerances.violated('path', error) if math.isfinite(error) else ''
            if violated:
                self._stop_from_robot(goal_id, traj, t_start, now)
                return self._abort(goal_handle, violated,
                                   FollowPath.Result.PATH_TOLERANCE_VIOLATED)
            if t_state >= t_end:
                return error
            if time.monotonic() - last_marker > 1.0:     # for viewers that join late too
                self.publish_planned_path(traj.tip)
                last_marker = time.monotonic()
            if time.monotonic() - last_feedback > 0.1:
                nobody = self.nobody_controls()
                if nobody:
                    return self._abort(goal_handle, nobody)
                feedback.time_s = max(0.0, t_state - t_start)
                feedback.progress = min(1.0, feedback.time_s / traj.t[-1])
                feedback.tracking_error_mm = 1e3 * error
                goal_handle.publish_feedback(feedback)
                last_feedback = time.monotonic()
            time.sleep(0.005)

    def publish_planned_path(self, tip) -> None:
        """The goal's planned tip path (N, 2) as a marker (namespace planned_path)."""
        mk = Marker(ns='planned_path', id=30, type=Marker.LINE_STRIP, action=Marker.ADD)
        mk.header.frame_id = 'rail'
        mk.header.stamp = self.get_clock().now().to_msg()
        mk.scale.x = 0.002
        mk.color.r, mk.color.g, mk.color.b, mk.color.a = 0.9, 0.9, 0.9, 0.8
        mk.pose.orientation.w = 1.0
        mk.points = [Point(x=float(x), y=float(y)) for x, y in np.asarray(tip)[::20]]
        self.marker_pub.publish(MarkerArray(markers=[mk]))

    def publish_chunk(self, goal_id, times, phase, q, qd, qdd, beta, force, tip,
                      tip_velocity) -> None:
        """One ReferenceChunk of N samples: times (N,) s, phase (N,), q, qd, qdd (N, n),
        beta, force, tip, tip_velocity (N, 2)."""
        msg = ReferenceChunk(goal_id=goal_id, n_coordinates=int(np.shape(q)[1]))
        msg.header.frame_id = 'rail'
        msg.header.stamp = to_stamp(float(times[0]))
        msg.time_offset = (np.asarray(times, dtype=float) - float(times[0])).tolist()
        msg.phase = np.asarray(phase, dtype=np.uint8).tolist()
        for name, rows in (('q', q), ('qd', qd), ('qdd', qdd), ('joint_angle', beta),
                           ('force_ff', force), ('tip_position', tip),
                           ('tip_velocity', tip_velocity)):
            setattr(msg, name, np.asarray(rows, dtype=float).reshape(-1).tolist())
        self.ref_pub.publish(msg)

    def _end_references(self, goal_id, traj, t_start, now) -> float:
        """End the goal's references at ``now`` (s, this node's clock): one chunk of NO_GOAL
        holding the path's sample at or before then (before the horizon: its first), stamped
        with its time; the controller drops every sample after it that it buffered, and where
        they end in motion brings the sleds to rest from the last desired state (SledStop).
        Returns that time (s)."""
        dt = float(traj.t[1] - traj.t[0])
        k = min(len(traj) - 1, max(0, math.floor((now - t_start) / dt + 1e-9)))
        t_end = min(now, t_start + float(traj.t[k]))
        rows = slice(k, k + 1)
        self.publish_chunk(NO_GOAL, [t_end], [PHASE_STOP], traj.q_i[rows], traj.qd_i[rows],
                           traj.qdd_i[rows], traj.beta[rows], traj.force[rows], traj.tip[rows],
                           traj.tip_velocity[rows])
        self.get_logger().info(f'goal {goal_id} cancelled: its references end at '
                               f'{t_end:.3f} s; the controller stops the sleds')
        return t_end

    def _wait_for_rest(self, t_end: float) -> str:
        """Wait, in robot time, until the sleds are at rest after the references ended at
        ``t_end`` (s): slower than REST_SPEED for REST_WINDOW s by the ground truth, or, without
        one (as on hardware), once the controller's stop_time has passed; at the latest
        stop_time + REST_MARGIN s after ``t_end``. The cancelled goal's message."""
        stop_time = self.v['stop_time']
        rest_since = None
        while True:
            state = self.current()
            if state is None:
                return f'cancelled: references ended; not confirmed at rest: {self.streams_lost()}'
            truth = self.sled_speed()
            if truth is None:
                if state[0] >= t_end + stop_time:
                    return 'cancelled: brought to rest'
            else:
                stamp, speed = truth
                rest_since = None if speed >= REST_SPEED else \
                    stamp if rest_since is None else rest_since
                if rest_since is not None and stamp - rest_since >= REST_WINDOW:
                    return 'cancelled: brought to rest'
                if stamp >= t_end + stop_time + REST_MARGIN:
                    return (f'cancelled: brought to rest (the sleds still move at '
                            f'{1e3 * speed:.1f} mm/s {stop_time + REST_MARGIN:.1f} s after: '
                            "the arm's vibration decaying)")
            time.sleep(0.005)

    def sled_speed(self) -> tuple[float, float] | None:
        """(robot time s, faster sled's speed m/s) of the newest ground truth, None when it is
        not fresh."""
        if self.last_state is None or not self.fresh(self.last_state_wall):
            return None
        m = self.state(self.last_state)
        return to_seconds(m.header.stamp), float(np.max(np.abs(m.sled_velocity)))

    def _stop_from_robot(self, goal_id, traj, t_start, now) -> None:
        """Bring the robot to rest from the sleds' measured state (newest ground truth: a robot
        far off its path is not pulled back to it first): a SledStop in stop_time s (or sooner
        near the rail's ends), from the path's first sample on its grid STOP_LEAD s after
        ``now`` (or after the newest state, should this node's clock lag), streamed whole
        under a new goal id, which replaces what the controller buffered (the robot stops even
        if this node dies): first 20 samples (computed in a few ms), then chunks of 100 (about
        10 ms each, well ahead of their time), so that no message blocks the controller for
        long. Without ground truth, from the desired state: the references end."""
        truth = None if self.last_state is None or not self.fresh(self.last_state_wall) \
            else self.state(self.last_state)
        if truth is None:
            self._end_references(goal_id, traj, t_start, now)
            return
        dt = float(traj.t[1] - traj.t[0])
        newest = max(now, to_seconds(truth.header.stamp))     # a clock that lags the robot's
        t0 = t_start + dt * math.ceil((newest + STOP_LEAD - t_start) / dt)
        stop = SledStop.within(self.params.travel, t0, truth.sled_position,
                               truth.sled_velocity, self.v['stop_time'])
        n, n_i = int(math.ceil(stop.duration / dt)) + 1, traj.q_i.shape[1]
        self.goal_counter += 1
        guess = None
        for k in [0, *range(20, n, 100)]:
            times = t0 + dt * np.arange(k, min(n, 20 if k == 0 else k + 100))
            q, qd, qdd = (np.zeros((len(times), n_i)) for _ in range(3))
            beta, tip, tip_velocity = (np.zeros((len(times), 2)) for _ in range(3))
            for j, t in enumerate(times):
                q[j, :2], qd[j, :2], qdd[j, :2] = stop.at(t)        # the arms at rest
                full, full_d = self.reduced.complete(q[j], qd[j], guess)
                guess = beta[j] = full[2:4]
                tip[j] = self.reduced.tip_position(full)
                tip_velocity[j] = self.reduced.tip_velocity(full, full_d)
            self.publish_chunk(self.goal_counter, times, np.full(len(times), PHASE_STOP), q,
                               qd, qdd, beta, np.zeros((len(times), 2)), tip, tip_velocity)
        self.get_logger().info(f'goal {goal_id}: stopping from the measured state in '
                               f'{stop.duration:.2f} s')

    def _metrics(self, traj, t_start) -> tuple[dict, str]:
        """The goal's metrics ({name: value}, RESULT_METRICS) from the decimated states collected
        while it ran, and a note on lost samples ('' if none)."""
        rows = []
        for raw in list(self.samples):
            m = self.state(raw)
            rows.append((to_seconds(m.header.stamp), m.tip_position.x, m.tip_position.y,
                         *m.sled_position, *m.joint_angle, *m.applied_force, m.counter))
        data = np.array(rows)
        inside = (data[:, 0] >= t_start) & (data[:, 0] <= t_start + traj.t[-1] + 1e-9)
        data = data[inside]
        t_rel = data[:, 0] - t_start
        received, expected = monitor_coverage(data[:, -1])
        message = '' if expected == received else (
            f'metrics from {received} of {expected} monitor samples ({expected - received} lost)')

        def desired(values):
            return np.column_stack([np.interp(t_rel, traj.t, v) for v in np.asarray(values).T])

        phase = np.interp(t_rel, traj.t, traj.phase).round()
        m = run_metrics(self.reduced, t_rel, data[:, 1:3], desired(traj.tip), data[:, 3:7],
                        data[:, 7:9], phase)
        if message:
            self.get_logger().warning(message)
        return {k: m[k] for k in RESULT_METRICS}, message


def monitor_coverage(counters) -> tuple[int, int]:
    """(received, published) monitor samples between the first and the last of ``counters``
    (the sample counters of the decimated states received, in order; the monitor publishes
    every n-th sample, n their most common step). A reset of the robot restarts its counter:
    each ascending run is counted on its own."""
    counters = np.asarray(counters, dtype=int)
    if counters.size < 2:
        return int(counters.size), int(counters.size)
    diffs = np.diff(counters)
    ascending = diffs[diffs > 0]
    if ascending.size == 0:
        return int(counters.size), int(counters.size)
    steps, counts = np.unique(ascending, return_counts=True)
    step = max(int(steps[np.argmax(counts)]), 1)
    runs = np.split(counters, np.flatnonzero(diffs <= 0) + 1)
    return int(counters.size), int(sum((r[-1] - r[0]) // step + 1 for r in runs))


def main(argv=None) -> int:
    return run_node(TrajectoryNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
