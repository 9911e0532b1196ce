"""`ros2 run lambda_controller trajectory`: the follow-path action server.

On a goal it computes (or loads from the cache) the feedforward of the path, refuses an
infeasible path before anything moves, then streams the reference samples on /lambda/reference
ahead of time in chunks (each sample with the time it applies to), sends feedback, and returns the run's
tracking metrics (from the decimated state monitor). Cancelling brings the robot to rest smoothly (a stop profile of the sleds and
the elastic coordinate). The action aborts when the state stream is lost.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
from lambda_interfaces import FOLLOW_PATH_ACTION, REFERENCE_TOPIC, STATE_MONITOR_TOPIC, \
    reference_qos, slow_qos
from lambda_interfaces.node_tools import COMMON_PARAMS, Param, ParameterError, declare_all, \
    run_node
from lambda_msgs.action import FollowPath
from lambda_msgs.msg import ReferenceChunk, RobotState
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from rclpy.time import Time

from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import ParameterError as RobotParameterError, load_parameters

from .inversion import InfeasiblePathError, compute_feedforward
from .metrics import tracking_metrics
from .paths import PathError, blend, blend_integral, load_path_config, make_path

PARAMS = COMMON_PARAMS + (
    Param('robot_parameters', '', 'robot parameter file (YAML); empty: the default set'),
    Param('paths_file', '', 'paths.yaml with the path definitions; empty: the package default'),
    Param('feedforward', 'stable', "'stable' inversion or the naive 'rigid' feedforward",
          choices=('stable', 'rigid')),
    Param('cache_dir', '', 'feedforward cache directory; empty: ~/.cache/lambda_robot'),
    Param('lookahead', 0.3, 's of references streamed ahead of the current time', 0.01, 10.0),
    Param('lookahead_simulated_time', 10.0, 's of references streamed ahead on simulated time '
          '(lockstep): the simulator waits for the controller, not for this node, so a long '
          'lead keeps a slow trajectory node from falling behind the robot', 0.01, 20.0),
    Param('chunk_duration', 0.02, 's of samples per reference message (fewer, larger messages '
          'cost far less CPU in every node than one message per sample)', 0.001, 1.0),
    Param('start_delay', 0.3, 's between accepting a goal and the start of its horizon',
          0.0, 10.0),
    Param('start_tolerance', 0.005, 'm: a goal is refused when the tip is further than this '
          'from the start of its path', 1e-5, 1.0),
    Param('stop_time', 0.5, 's of the smooth stop after a cancel', 0.05, 10.0),
    Param('state_timeout', 2.0, 'wall s without a state sample before the goal aborts (the '
          'robot itself is safe sooner: controller deadline, simulator watchdog); long enough '
          'for lockstep pauses',
          0.01, 60.0),
)


def _time_msg(t: float):
    return Time(nanoseconds=int(round(t * 1e9))).to_msg()


class TrajectoryNode(Node):
    def __init__(self, **kwargs):
        super().__init__('trajectory', **kwargs)
        v = declare_all(self, PARAMS)
        self.process_options = v
        try:
            self.params = load_parameters(v['robot_parameters'] or None)
            self.path_config = load_path_config(v['paths_file'] or None)
        except (RobotParameterError, PathError) as error:
            raise ParameterError(f'trajectory: {error}') from None
        self.v = v
        self.reduced = LambdaModel(self.params, 'reduced')
        self.home_tip = self.reduced.tip_position(self.reduced.home()[0])
        group = ReentrantCallbackGroup()
        self.ref_pub = self.create_publisher(ReferenceChunk, REFERENCE_TOPIC, reference_qos())
        # The decimated state (100 Hz) is enough for liveness, feedback and the result's metrics
        # (the experiment runner computes them from every recorded sample); the 1 kHz stream
        # would cost this node half a core. Raw: samples are decoded only for the metrics.
        self.create_subscription(RobotState, STATE_MONITOR_TOPIC, self.on_state, slow_qos(),
                                 callback_group=group, raw=True)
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

    def state(self, data: bytes) -> RobotState:
        return deserialize_message(data, RobotState)

    def last_state_time(self):
        if self.last_state is None:
            return None
        st = self.state(self.last_state).header.stamp
        return st.sec + st.nanosec * 1e-9

    # --- action -----------------------------------------------------------------------------

    def destroy_node(self) -> None:
        # rclpy's destroy_node leaves action servers alive, and with them the DDS participant
        # (see lambda_interfaces.node_tools.end_ros)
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

    def _abort(self, goal_handle, message: str):
        self.get_logger().error(f'goal aborted: {message}')
        goal_handle.abort()
        return FollowPath.Result(success=False, message=message)

    def _execute(self, goal_handle):
        goal = goal_handle.request
        if len(goal.parameter_names) != len(goal.parameter_values):
            return self._abort(goal_handle, 'parameter_names and parameter_values differ in '
                                            'length')
        overrides = dict(zip(goal.parameter_names, goal.parameter_values))
        try:
            path = make_path(goal.path_name, self.home_tip, overrides, self.path_config)
            traj = compute_feedforward(self.reduced, path, self.v['feedforward'],
                                       cache_dir=self.v['cache_dir'] or None)
        except (PathError, InfeasiblePathError, ValueError) as error:
            return self._abort(goal_handle, f'refused: {error}')
        latest = self.last_state_time()
        if latest is None or time.monotonic() - self.last_state_wall > self.v['state_timeout']:
            return self._abort(goal_handle, 'no state stream from the robot')
        tip = self.state(self.last_state).tip_position
        offset = math.hypot(tip.x - traj.tip[0, 0], tip.y - traj.tip[0, 1])
        if offset > self.v['start_tolerance']:
            # the reference would jump: saturated forces and a violent start
            return self._abort(goal_handle, f'refused: the tip is {1e3 * offset:.1f} mm from '
                                            f"the start of path '{path.name}' (tolerance "
                                            f"{1e3 * self.v['start_tolerance']:.1f} mm); reset "
                                            'the robot or choose a path that starts there')
        self.goal_counter += 1
        goal_id = self.goal_counter
        dt = float(traj.t[1] - traj.t[0])
        # on the sample grid of the robot's time base, so samples meet states exactly
        t_start = latest + dt * math.ceil((self.now() + self.v['start_delay'] - latest) / dt)
        t_end = t_start + traj.t[-1]
        self.samples = []
        self.collecting = True
        sent = 0
        chunk = max(1, int(round(self.v['chunk_duration'] / dt)))
        lookahead = self.v['lookahead_simulated_time' if self.get_parameter('use_sim_time').value
                           else 'lookahead']
        feedback = FollowPath.Feedback()
        last_feedback = 0.0
        self.get_logger().info(f"goal {goal_id}: path '{path.name}', {len(traj)} samples, "
                               f"{traj.meta['method']}")
        while True:
            now = self.now()
            while sent < len(traj) and t_start + traj.t[sent] <= now + lookahead:
                end = min(len(traj), sent + chunk)
                rows = slice(sent, end)
                self.publish_chunk(goal_id, t_start + traj.t[rows], traj.phase[rows],
                                   traj.q_i[rows], traj.qd_i[rows], traj.qdd_i[rows],
                                   traj.beta[rows], traj.force[rows], traj.tip[rows],
                                   traj.tip_velocity[rows])
                sent = end
            if goal_handle.is_cancel_requested:
                # a new goal id: the controller drops the references already streamed ahead
                self.goal_counter += 1
                self._stream_stop(self.goal_counter, traj, max(0.0, now - t_start), now)
                goal_handle.canceled()
                return FollowPath.Result(success=False, message='cancelled: brought to rest')
            if time.monotonic() - self.last_state_wall > self.v['state_timeout']:
                return self._abort(goal_handle, 'state stream lost: no robot state for '
                                                f"{self.v['state_timeout']} s")
            if time.monotonic() - last_feedback > 0.1:
                state = self.state(self.last_state)
                t_state = state.header.stamp.sec + state.header.stamp.nanosec * 1e-9
                if t_state >= t_end:
                    break
                feedback.time_s = max(0.0, t_state - t_start)
                feedback.progress = min(1.0, feedback.time_s / traj.t[-1])
                k = min(len(traj) - 1, int(round(feedback.time_s / dt)))
                feedback.tracking_error_mm = 1e3 * math.hypot(
                    state.tip_position.x - traj.tip[k, 0], state.tip_position.y - traj.tip[k, 1])
                goal_handle.publish_feedback(feedback)
                last_feedback = time.monotonic()
            time.sleep(0.005)
        self.collecting = False
        result = self._metrics(traj, t_start)
        goal_handle.succeed()
        self.get_logger().info(f'goal {goal_id} done: rms {result.rms_error_mm:.4f} mm, '
                               f'max {result.max_error_mm:.4f} mm')
        return result

    def publish_chunk(self, goal_id, times, phase, q, qd, qdd, beta, force, tip,
                      tip_velocity) -> None:
        """One ReferenceChunk of N samples: times (N,) s, phase (N,), q, qd, qdd (N, n),
        beta, force, tip, tip_velocity (N, 2)."""
        msg = ReferenceChunk(goal_id=goal_id, n_coordinates=int(np.shape(q)[1]))
        msg.header.frame_id = 'rail'
        msg.header.stamp = _time_msg(float(times[0]))
        msg.time_offset = (np.asarray(times, dtype=float) - float(times[0])).tolist()
        msg.phase = np.asarray(phase, dtype=np.uint8).tolist()
        for name, rows in (('q', q), ('qd', qd), ('qdd', qdd), ('joint_angle', beta),
                           ('force_ff', force), ('tip_position', tip),
                           ('tip_velocity', tip_velocity)):
            setattr(msg, name, np.asarray(rows, dtype=float).reshape(-1).tolist())
        self.ref_pub.publish(msg)

    def _stream_stop(self, goal_id, traj, t_rel, t0):
        """Decelerate from the desired state at t_rel to rest (C^4 velocity profile), starting at
        t0. The stop lasts stop_time, longer if its feedforward would need more than 80 % of
        the force limit (stopping from full speed in 0.5 s can need more than the motors have).
        """
        dt = traj.t[1] - traj.t[0]
        k = min(int(round(t_rel / dt)), len(traj) - 1)
        q0, v0 = traj.q_i[k].copy(), traj.qd_i[k].copy()
        T = self.v['stop_time']
        for _ in range(8):
            samples = self._stop_profile(q0, v0, T, dt)
            if max(abs(f) for *_, force, _, _ in samples for f in force) \
                    <= 0.8 * self.params.force_limit:
                break
            T *= 1.5
        columns = [np.array(c) for c in zip(*samples)]
        times = t0 + columns[0] * T
        # the whole stop at once (the robot must stop even if this node dies), in chunks of
        # at most 100 samples so that no single message blocks the controller for long
        for k in range(0, len(times), 100):
            rows = slice(k, k + 100)
            self.publish_chunk(goal_id, times[rows],
                               np.full(len(times[rows]), ReferenceChunk.PHASE_STOP),
                               *(c[rows] for c in columns[1:]))
        self.get_logger().info(f'cancelled: stopping in {T:.2f} s')

    def _stop_profile(self, q0, v0, T, dt, settle: float = 1.5):
        """Samples (tau, q, qd, qdd, beta, u_ff, tip, tip velocity) of the stop, tau = time / T.

        Sleds: velocity v0 (1 - sigma(t / T)), i.e. position q0 + v0 T (tau - int sigma), then at
        rest for ``settle`` s. The elastic coordinates are not prescribed freely (they are the
        internal dynamics): they follow the reduced model's elastic rows driven by that sled
        motion, integrated from the desired state at the cancel (semi-implicit Euler at dt), so
        the feedforward of the sled rows is consistent with them.
        """
        n_stop = int(round(T / dt))
        n = n_stop + int(round(settle / dt))
        e, ed = q0[2:].copy(), v0[2:].copy()
        out = []
        for j in range(1, n + 1):
            x = min(j / n_stop, 1.0)
            q, qd, qdd = q0.copy(), v0.copy(), np.zeros_like(q0)
            q[:2] = q0[:2] + v0[:2] * T * (x - blend_integral(np.array([x]))[0])
            qd[:2] = v0[:2] * (1 - blend(np.array([x]))[0])
            qdd[:2] = -v0[:2] * blend(np.array([x]), 1)[0] / T
            q[2:], qd[2:] = e, ed
            full, full_d = self.reduced.complete(q, qd)
            d = self.reduced.loop_free(q, qd, full[2:4])
            # elastic rows: Mbar_es s'' + Mbar_ee e'' = fbar_e
            qdd[2:] = np.linalg.solve(d.mass[2:, 2:], d.force[2:] - d.mass[2:, :2] @ qdd[:2])
            force = (d.mass @ qdd - d.force)[:2]
            out.append((j / n_stop, q, qd, qdd, full[2:4], force,
                        self.reduced.tip_position(full), self.reduced.tip_velocity(full, full_d)))
            ed = ed + dt * qdd[2:]
            e = e + dt * ed
        return out

    def _metrics(self, traj, t_start) -> FollowPath.Result:
        rows = []
        for raw in list(self.samples):
            m = self.state(raw)
            rows.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.tip_position.x,
                         m.tip_position.y, m.sled_position[0], m.joint_angle[0],
                         m.applied_force[0], m.applied_force[1]))
        data = np.array(rows)
        inside = (data[:, 0] >= t_start) & (data[:, 0] <= t_start + traj.t[-1] + 1e-9)
        data = data[inside]
        t_rel = data[:, 0] - t_start
        tip_d = np.column_stack([np.interp(t_rel, traj.t, traj.tip[:, i]) for i in range(2)])
        L = self.params.arm1_length
        beta_d = np.interp(t_rel, traj.t, traj.beta[:, 0])
        s_d = np.interp(t_rel, traj.t, traj.q_i[:, 0])
        rigid_d = np.column_stack([s_d + L * np.cos(beta_d), L * np.sin(beta_d)])
        tip = data[:, 1:3]
        rigid = np.column_stack([data[:, 3] + L * np.cos(data[:, 4]), L * np.sin(data[:, 4])])
        force = data[:, 5:7]
        saturated = np.any(np.abs(force) >= self.params.force_limit * (1 - 1e-9), axis=1)
        phase = np.interp(t_rel, traj.t, traj.phase).round()
        m = tracking_metrics(t_rel, tip, tip_d, tip - rigid, tip_d - rigid_d, force, saturated,
                             phase)
        return FollowPath.Result(success=True, message='', **{
            k: m[k] for k in ('rms_error_mm', 'max_error_mm', 'max_oscillation_mm',
                              'residual_vibration_mm', 'peak_force_n', 'saturated_s')})


def main(argv=None) -> int:
    return run_node(TrajectoryNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
