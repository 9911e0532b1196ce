"""A synthetic recording of a run, written as the recorder writes one (rclpy's CDR bytes,
McapRecordingWriter's schemas), with values whose metrics are known: the tip off its
reference by ``offset_mm`` in x plus a sine of ``wobble`` (Hz, mm) in x, arm 1's true elastic
coordinate a 1.8 Hz sine and its estimate ``bias_mm`` above it."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

PERIOD = 0.001          # s
T0 = 100.0              # s, robot time of the first sample
PRE, MOTION, POST = 0.5, 1.5, 1.0     # s of each phase
CHUNK = 20              # reference samples per chunk
ESTIMATE_EVERY = 10     # samples per estimate and per controller status


def _stamp(msg, t):
    from lambda_common.stamps import to_stamp
    msg.header.stamp = to_stamp(t)
    return msg


def write_run(path, *, offset_mm=1.0, wobble=(28.0, 0.5), bias_mm=0.2, reference=True,
              estimate=True, loop_statistics=True, robot=None, run=None, control_law='r-nlc'):
    """Write the recording to ``path``; returns {topic: messages written}. ``robot``: the
    RobotParameters published (None: the default robot); ``run``: the lambda_run metadata."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from lambda_common.topics import (
        COMMAND_TOPIC,
        CONTROLLER_STATUS_TOPIC,
        DIAGNOSTICS_TOPIC,
        ESTIMATE_TOPIC,
        GROUND_TRUTH_TOPIC,
        LOOP_STATISTICS_TOPIC,
        REFERENCE_TOPIC,
        ROBOT_PARAMETERS_TOPIC,
    )
    from lambda_dynamics.model import LambdaModel
    from lambda_dynamics.parameters import default_parameters
    from lambda_msgs.msg import (
        ActuatorCommand,
        ControllerStatus,
        LoopStatistics,
        ReferenceChunk,
        RobotState,
        StateEstimate,
    )
    from lambda_recording.mcap_writer import RUN_METADATA, McapRecordingWriter

    robot = robot or default_parameters()
    reduced = LambdaModel(robot, 'reduced')
    n = round((PRE + MOTION + POST) / PERIOD)
    t = T0 + PERIOD * np.arange(n)
    tau = np.clip((t - T0 - PRE) / MOTION, 0.0, 1.0)
    d = 0.05 * tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)     # m, rest to rest
    phase = np.where(t - T0 < PRE, ReferenceChunk.PHASE_PRE,
                     np.where(tau < 1.0, ReferenceChunk.PHASE_MOTION, ReferenceChunk.PHASE_POST))
    e1 = 0.01 * np.sin(2 * math.pi * 1.8 * (t - T0)) * (tau > 0)
    out = McapRecordingWriter(path)
    types = {GROUND_TRUTH_TOPIC: 'lambda_msgs/msg/RobotState',
             COMMAND_TOPIC: 'lambda_msgs/msg/ActuatorCommand',
             CONTROLLER_STATUS_TOPIC: 'lambda_msgs/msg/ControllerStatus',
             DIAGNOSTICS_TOPIC: 'diagnostic_msgs/msg/DiagnosticArray',
             ROBOT_PARAMETERS_TOPIC: 'std_msgs/msg/String'}
    if reference:
        types[REFERENCE_TOPIC] = 'lambda_msgs/msg/ReferenceChunk'
    if estimate:
        types[ESTIMATE_TOPIC] = 'lambda_msgs/msg/StateEstimate'
    if loop_statistics:
        types[LOOP_STATISTICS_TOPIC] = 'lambda_msgs/msg/LoopStatistics'
    for topic, type_name in types.items():
        out.add_topic(topic, type_name)
    if run:
        out.add_metadata(RUN_METADATA, run)
    counts = dict.fromkeys(types, 0)

    def write(topic, msg, k):
        out.write(topic, serialize_message(msg), round(1e9 * (t[min(k, n - 1)] + 2e-4)))
        counts[topic] += 1

    write(ROBOT_PARAMETERS_TOPIC, String(data=robot.to_json()), 0)
    beta = None
    desired, poses = [], []
    for k in range(n):
        q_d, _ = reduced.complete(np.array([-d[k], 0.35 + d[k], 0.0]), np.zeros(3), beta)
        q, _ = reduced.complete(np.array([-d[k], 0.35 + d[k], e1[k]]), np.zeros(3), q_d[2:4])
        beta = q_d[2:4]
        desired.append(reduced.tip_position(q_d))
        poses.append(q)
    desired = np.array(desired)
    error_x = 1e-3 * (offset_mm + wobble[1] * np.sin(2 * math.pi * wobble[0] * (t - T0)))
    if reference:
        for k0 in range(0, n, CHUNK):
            ks = range(k0, min(n, k0 + CHUNK))
            chunk = ReferenceChunk(goal_id=1, time_offset=[PERIOD * (k - k0) for k in ks],
                                   phase=[int(phase[k]) for k in ks], n_coordinates=3)
            chunk.q = [v for k in ks for v in (-d[k], 0.35 + d[k], 0.0)]
            chunk.qd = chunk.qdd = [0.0] * (3 * len(ks))
            chunk.joint_angle = [v for k in ks for v in poses[k][2:4]]
            chunk.force_ff = [0.0] * (2 * len(ks))
            chunk.tip_position = [v for k in ks for v in desired[k]]
            chunk.tip_velocity = [0.0] * (2 * len(ks))
            write(REFERENCE_TOPIC, _stamp(chunk, t[k0]), max(0, k0 - 300))
    for k in range(n):
        s = RobotState(counter=k, sled_position=list(poses[k][:2]),
                       joint_angle=list(poses[k][2:4]), elastic_position=[e1[k]],
                       elastic_velocity=[0.0], elastic_arm=[1],
                       applied_force=[10.0 * math.sin(3 * (t[k] - T0)), -5.0])
        s.tip_position.x = desired[k][0] + error_x[k]
        s.tip_position.y = desired[k][1]
        write(GROUND_TRUTH_TOPIC, _stamp(s, t[k]), k)
        write(COMMAND_TOPIC, _stamp(ActuatorCommand(state_counter=k, force=list(
            s.applied_force)), t[k]), k)
        if k % ESTIMATE_EVERY == 0:
            if estimate:
                q = [*poses[k][:2], e1[k] + 1e-3 * bias_mm]
                write(ESTIMATE_TOPIC, _stamp(StateEstimate(
                    counter=k, estimator='ekf', q=q, qd=[0.0] * 3, variance=[0.0] * 6,
                    ready=True, healthy=True), t[k]), k)
            mode = ControllerStatus.MODE_TRACK if phase[k] != ReferenceChunk.PHASE_PRE or \
                k > 200 else ControllerStatus.MODE_HOLD
            write(CONTROLLER_STATUS_TOPIC, _stamp(ControllerStatus(
                state_counter=k, control_law=control_law, estimator='ekf', mode=mode),
                t[k]), k)
        if (k + 1) % 1000 == 0:
            if loop_statistics:
                w = LoopStatistics(clock_mode='lockstep', first_counter=k - 999, last_counter=k,
                                   deadline_misses=(k + 1) // 1000, latency_us=list(
                                       200.0 + 100.0 * np.random.default_rng(k).random(1000)),
                                   step_time_us=[150.0] * 1000)
                write(LOOP_STATISTICS_TOPIC, _stamp(w, t[k]), k)
            diag = DiagnosticArray(status=[DiagnosticStatus(
                name='lambda_control_loop: loop', values=[KeyValue(key='fault', value='')])])
            write(DIAGNOSTICS_TOPIC, _stamp(diag, t[k]), k)
    out.close()
    return counts


def experiment_metadata(path='line', controller='r-nlc', plant='ffrf') -> dict:
    """The lambda_run record the experiment runner writes (the parts the analysis reads)."""
    return {'arguments': json.dumps({'path': path, 'controller': controller,
                                     'deployment': 'loop', 'estimator': 'ekf',
                                     'lockstep': True}),
            'parameter_file_text': f'control_loop:\n  ros__parameters:\n    plant_model: {plant}\n',
            'command_line': 'ros2 run lambda_bringup experiment --lockstep'}


@pytest.fixture(scope='session')
def recordings(tmp_path_factory):
    """{name: path} of the synthetic recordings the tests share: 'full' (an experiment's,
    the robot's force limit 45 N), 'plain' (no metadata, no estimate, no loop statistics,
    nlc), 'no_goal' (no reference)."""
    from lambda_dynamics.parameters import default_parameters
    folder = tmp_path_factory.mktemp('recordings')
    paths = {name: folder / f'{name}.mcap' for name in ('full', 'plain', 'no_goal')}
    write_run(paths['full'], robot=default_parameters().with_overrides(
        {'sleds.force_limit': 45.0}), run=experiment_metadata())
    write_run(paths['plain'], estimate=False, loop_statistics=False, control_law='nlc',
              offset_mm=2.0)
    write_run(paths['no_goal'], reference=False)
    return paths
