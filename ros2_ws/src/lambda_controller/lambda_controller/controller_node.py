"""`ros2 run lambda_controller controller`: computes a command for every state sample.

The command is computed in the state callback (no timer latency) and echoes the sample counter.
Reference chunks (/lambda/reference) are buffered and interpolated by stamp: desired state at the
state's stamp, feedforward terms at stamp + the robot's feedforward_lead (the middle of the
period the command acts over, one sample later). Without an active reference the controller
holds the sled positions it had when the reference ended. A deadline on the state
subscription detects a stale state stream; the controller then stops commanding until states
return.
"""
from __future__ import annotations

import math
import time

import numpy as np
from rclpy.event_handler import SubscriptionEventCallbacks

from lambda_common.node import LambdaNode, Param, ParameterError
from lambda_common.process import run_node
from lambda_common.stamps import to_seconds
from lambda_common.topics import (
    COMMAND_TOPIC,
    CONTROLLER_STATUS_TOPIC,
    LOOP_RELIABILITY,
    REFERENCE_TOPIC,
    STATE_TOPIC,
    loop_qos,
    reference_qos,
)
from lambda_control.control_laws import LAWS, ControlLaw, Reference
from lambda_control.gain_design import design_gains
from lambda_control.reference import ReferenceBuffer
from lambda_control.settings import load_controller_config
from lambda_dynamics.linear_analysis import modal_projection
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import ModelConfig, load_parameters
from lambda_dynamics.parameters import ParameterError as RobotParameterError
from lambda_msgs.msg import ActuatorCommand, ControllerStatus, ReferenceChunk, RobotState

PARAMS = (
    Param('control_law', 'r-nlc', 'control law: ' + ', '.join(LAWS), choices=LAWS),
    Param('robot_parameters', '', 'robot parameter file (YAML); empty: the default set'),
    Param('controller_settings', '', 'controllers.yaml with gains or LQR weights; empty: '
          'the package default'),
    Param('state_timeout', 0.05, 's without a state sample before the stream counts as stale',
          0.002, 10.0),
    Param('state_queue_depth', 0, 'state subscription depth; 0: automatic (1 in real time, '
          'so a late controller answers the newest state; 10 with use_sim_time, since lockstep '
          'pipelines two states)', 0, 100),
    Param('loop_reliability', 'auto', 'state subscription: reliable, best_effort or auto (best '
          'effort in real time: a repaired sample comes too late and holds back newer ones; '
          'reliable with use_sim_time)', choices=LOOP_RELIABILITY),
    Param('status_decimation', 10, 'publish the status topic every this many commands',
          1, 1000),
    Param('max_reference_ahead', 30.0, 's: references stamped further ahead are rejected',
          0.1, 3600.0),
)


class ControllerNode(LambdaNode):
    def __init__(self, **kwargs):
        super().__init__('controller', PARAMS, **kwargs)
        v = self.parameters
        try:
            params = load_parameters(v['robot_parameters'] or None)
            settings = load_controller_config(v['controller_settings'] or None)
        except (RobotParameterError, ValueError) as error:
            raise ParameterError(f'controller: {error}') from None
        self.params = params
        self.reduced = LambdaModel(params, 'reduced')
        gains = design_gains(self.reduced, settings)
        self.law = ControlLaw(v['control_law'], self.reduced, gains, params.force_limit)
        self.lead = params.feedforward_lead      # s: the middle of the period a command acts over
        self.state_timeout = v['state_timeout']
        self.max_ahead = v['max_reference_ahead']
        self.n = self.reduced.n_independent
        self.refs = ReferenceBuffer(self.n)
        self.projections = {}          # (n1, n2) of the measured plant -> projection matrix
        self.hold = None               # sled positions held while no reference is active
        self.stale = True
        self.last_state_wall = 0.0
        self.rejected_references = 0
        self.late_references = 0       # chunks whose first sample the robot had already passed
        self.last_state_time = -math.inf
        self.goal_id = None
        self.last_counter = -1
        self.rejected_states = 0
        self.command_pub = self.create_publisher(ActuatorCommand, COMMAND_TOPIC, loop_qos())
        self.status_pub = self.create_publisher(ControllerStatus, CONTROLLER_STATUS_TOPIC,
                                                loop_qos())
        sim_time = self.get_parameter('use_sim_time').value
        state_qos = loop_qos(deadline_s=self.state_timeout, reliability=v['loop_reliability'],
                             simulated_time=sim_time)
        state_qos.depth = v['state_queue_depth'] or (10 if sim_time else 1)
        self.status_every = v['status_decimation']
        self.create_subscription(
            RobotState, STATE_TOPIC, self.on_state, state_qos,
            event_callbacks=SubscriptionEventCallbacks(deadline=self.on_state_deadline))
        self.create_subscription(ReferenceChunk, REFERENCE_TOPIC, self.on_reference,
                                 reference_qos())
        self.create_timer(self.state_timeout, self.check_stale)   # backs up the QoS deadline
        self.command = ActuatorCommand()
        self.status = ControllerStatus(control_law=self.law.name)
        self.get_logger().info(f'controller: {self.law.name}, gains {gains.as_dict()}')

    # --- measurement ------------------------------------------------------------------------

    def measured(self, msg: RobotState):
        """Reduced-model state (q_i, qd_i) from a state sample via the modal projection."""
        arms = list(msg.elastic_arm)
        key = (arms.count(1), arms.count(2))
        if key not in self.projections:
            plant = LambdaModel(self.params, ModelConfig('measured', key[0], key[1], False,
                                                         False))
            self.projections[key] = modal_projection(plant, self.reduced)
        P = self.projections[key]
        e = P @ np.asarray(msg.elastic_position) if P.shape[1] else np.zeros(self.n - 2)
        ed = P @ np.asarray(msg.elastic_velocity) if P.shape[1] else np.zeros(self.n - 2)
        q = np.concatenate([msg.sled_position, e])
        qd = np.concatenate([msg.sled_velocity, ed])
        return q, qd

    # --- callbacks --------------------------------------------------------------------------

    def on_state(self, msg: RobotState) -> None:
        started = time.perf_counter()
        self.last_state_wall = time.monotonic()
        if self.stale:
            self.stale = False
            self.get_logger().info('state stream active')
        t = to_seconds(msg.header.stamp)
        if msg.counter < self.last_counter:       # the robot was reset: forget hold and goal
            self.hold = None
            self.refs.clear()
            self.get_logger().info('robot reset detected (sample counter went back)')
        self.last_counter = msg.counter
        try:
            q, qd = self.measured(msg)
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and math.isfinite(t)):
                raise ValueError('non-finite values')
        except (ValueError, np.linalg.LinAlgError) as error:
            # not answered: a single bad sample is skipped, a stream of them lets the robot's
            # watchdog ramp the forces to zero
            self.rejected_states += 1
            self.warn(f'state sample rejected: {error}; {self.rejected_states} so far')
            return
        self.last_state_time = t
        tracking = self.refs.covers(t)
        if tracking:
            ref, tip_d = self.refs.at(t, self.lead)
            self.hold = None
            tip_error = math.hypot(msg.tip_position.x - tip_d[0], msg.tip_position.y - tip_d[1])
        else:
            if self.hold is None:       # entering hold: keep the sleds where they are
                self.hold = np.array(msg.sled_position)
            hold_q = np.concatenate([self.hold, np.zeros(self.n - 2)])
            zero = np.zeros(self.n)
            ref = Reference(q=hold_q, qd=zero, qdd=zero, force_ff=np.zeros(2))
            tip_error = 0.0
        out = self.law.compute(q, qd, ref)
        cmd = self.command
        cmd.header.stamp = msg.header.stamp
        cmd.state_counter = msg.counter
        cmd.force = list(out.force)
        self.command_pub.publish(cmd)
        if out.fallback_reason:
            self.warn(f'fallback command: {out.fallback_reason}')
        if msg.counter % self.status_every:
            return
        st = self.status
        st.header.stamp = msg.header.stamp
        st.state_counter = msg.counter
        st.mode = ControllerStatus.MODE_TRACK if tracking else ControllerStatus.MODE_HOLD
        st.tip_error = tip_error
        st.coordinate_error = (q - ref.q).tolist()
        st.force = out.force
        st.force_ff = ref.force_ff.tolist()
        st.saturated = out.saturated
        st.fallback_reason = out.fallback_reason
        st.compute_time = time.perf_counter() - started
        self.status_pub.publish(st)

    def on_reference(self, msg: ReferenceChunk) -> None:
        t0 = to_seconds(msg.header.stamp)
        N, n = len(msg.time_offset), self.n
        newest = self.refs.end_time if msg.goal_id == self.goal_id else -math.inf
        ok = (N > 0 and msg.n_coordinates == n and len(msg.phase) == N
              and len(msg.q) == len(msg.qd) == len(msg.qdd) == N * n
              and len(msg.force_ff) == len(msg.tip_position) == 2 * N)
        if ok and newest > -math.inf and t0 > newest + self.max_ahead:
            ok = False
        if ok and msg.goal_id != self.goal_id:      # a new goal replaces what is buffered
            self.refs.clear()
            self.goal_id = msg.goal_id
        if ok:
            ok = self.refs.extend(t0 + np.asarray(msg.time_offset), msg.q, msg.qd, msg.qdd,
                                  msg.force_ff, msg.tip_position)
        if not ok:
            self.rejected_references += 1
            self.warn(f'reference chunk rejected (lengths, non-finite values or stamps); '
                      f'{self.rejected_references} so far')
        elif t0 < self.last_state_time:
            # references are streamed ahead: a late one means the trajectory node fell behind
            # the robot's clock (in lockstep the simulator waits for the controller, not for it)
            self.late_references += 1
            self.warn(f'reference chunk late: its first sample is '
                      f'{1e3 * (self.last_state_time - t0):.0f} ms behind the robot (the '
                      f'trajectory node is behind); {self.late_references} so far')

    def on_state_deadline(self, _event) -> None:
        self.mark_stale()

    def check_stale(self) -> None:
        if not self.stale and time.monotonic() - self.last_state_wall > self.state_timeout:
            self.mark_stale()

    def mark_stale(self) -> None:
        if self.stale:
            return
        self.stale = True
        self.hold = None
        st = ControllerStatus(control_law=self.law.name, mode=ControllerStatus.MODE_STOPPED)
        st.header.stamp = self.get_clock().now().to_msg()
        self.status_pub.publish(st)
        self.get_logger().warning('state stream stale: no commands until it returns')

    def warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=1.0)


def main(argv=None) -> int:
    return run_node(ControllerNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
