"""lambda_msgs builds, imports, and every interface round-trips through rclpy.serialization."""
import math

import pytest
from rclpy.serialization import deserialize_message, serialize_message

from lambda_msgs.action import FollowPath
from lambda_msgs.msg import ActuatorCommand, ControllerStatus, ReferenceChunk, RobotState
from lambda_msgs.srv import ResetSimulator


def filled_state():
    m = RobotState()
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 345
    m.header.frame_id = 'rail'
    m.counter = 2 ** 40 + 7
    m.sled_position = [0.01, 0.36]
    m.sled_velocity = [-0.2, 0.3]
    m.joint_angle = [math.pi / 3, 2 * math.pi / 3]
    m.joint_rate = [0.5, -0.25]
    m.elastic_position = [1e-3, 2e-5, -3e-6, 4e-7, 5e-5, -6e-6]
    m.elastic_velocity = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    m.elastic_arm = [1, 1, 1, 1, 2, 2]
    m.tip_position.x, m.tip_position.y = 0.35, 0.606
    m.tip_velocity.x = 0.01
    m.applied_force = [12.5, -60.0]
    m.status = RobotState.STATUS_WATCHDOG
    return m


def filled_reference():
    m = ReferenceChunk()
    m.goal_id = 3
    m.time_offset = [0.0, 0.001]
    m.phase = [ReferenceChunk.PHASE_MOTION, ReferenceChunk.PHASE_POST]
    m.n_coordinates = 3
    m.q, m.qd = [0.0, 0.35, 1e-3, 0.0, 0.35, 2e-3], [0.1, 0.2, 0.3] * 2
    m.qdd = [1.0, -2.0, 3.0] * 2
    m.joint_angle = [1.0, 2.0] * 2
    m.force_ff = [4.0, -5.0, 4.5, -5.5]
    m.tip_position = [0.3, 0.4] * 2
    m.tip_velocity = [0.0, -0.1] * 2
    return m


def filled_status():
    m = ControllerStatus()
    m.state_counter = 99
    m.control_law = 'r-nlc'
    m.mode = ControllerStatus.MODE_TRACK
    m.tip_error = 1e-4
    m.coordinate_error = [1e-5, -2e-5, 3e-6]
    m.force = [1.0, 2.0]
    m.force_ff = [0.5, 1.5]
    m.saturated = True
    m.fallback_reason = 'non-finite output'
    m.compute_time = 4.2e-5
    return m


def filled_command():
    m = ActuatorCommand()
    m.state_counter = 41
    m.force = [59.5, -0.25]
    return m


@pytest.mark.parametrize('make', [filled_state, filled_reference, filled_status, filled_command])
def test_messages_round_trip(make):
    msg = make()
    again = deserialize_message(serialize_message(msg), type(msg))
    assert again == msg


def test_service_and_action_types_round_trip():
    req = ResetSimulator.Request(use_home=False, sled_position=[0.05, 0.4])
    res = ResetSimulator.Response(success=False, message='outside rail travel')
    goal = FollowPath.Goal(path_name='eight', parameter_names=['duration'],
                           parameter_values=[2.5])
    result = FollowPath.Result(success=True, rms_error_mm=0.4, max_error_mm=1.2,
                               max_oscillation_mm=0.8, residual_vibration_mm=0.1,
                               settling_time_s=0.35, raw_peak_deflection_mm=60.0,
                               peak_force_n=22.0, rms_force_n=8.0, saturated_s=0.0)
    feedback = FollowPath.Feedback(progress=0.5, tracking_error_mm=0.3, time_s=1.2)
    for msg in (req, res, goal, result, feedback):
        assert deserialize_message(serialize_message(msg), type(msg)) == msg


def test_reset_defaults_to_home():
    assert ResetSimulator.Request().use_home is True


def test_loop_subscriptions_best_effort_in_real_time_reliable_on_simulated_time():
    from rclpy.qos import ReliabilityPolicy

    from lambda_common.topics import loop_qos
    assert loop_qos().reliability == ReliabilityPolicy.RELIABLE          # publishers
    assert loop_qos(reliability='auto').reliability == ReliabilityPolicy.BEST_EFFORT
    assert (loop_qos(reliability='auto', simulated_time=True).reliability
            == ReliabilityPolicy.RELIABLE)
    assert (loop_qos(reliability='best_effort', simulated_time=True).reliability
            == ReliabilityPolicy.BEST_EFFORT)
    with pytest.raises(ValueError, match='reliability must be one of'):
        loop_qos(reliability='sometimes')


def test_the_monitor_is_read_deep_on_simulated_time_only():
    from rclpy.qos import ReliabilityPolicy

    from lambda_common.topics import monitor_qos, slow_qos
    assert monitor_qos(simulated_time=True).depth == 1000        # lockstep: lose no sample
    assert monitor_qos().depth == slow_qos().depth == 10         # real time: never held back
    assert {monitor_qos(True).reliability, monitor_qos().reliability} == {
        ReliabilityPolicy.RELIABLE}
