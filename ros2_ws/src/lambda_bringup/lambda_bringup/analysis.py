"""Metrics and loop statistics of a recorded run, computed from the MCAP file alone."""
from __future__ import annotations

import json
import pathlib

import numpy as np
import yaml
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message

from lambda_controller.metrics import tracking_metrics
from lambda_controller.reference import ReferenceBuffer
from lambda_dynamics.parameters import default_parameters
from lambda_interfaces import (COMMAND_TOPIC, CONTROLLER_STATUS_TOPIC, DIAGNOSTICS_TOPIC,
                               LOOP_STATISTICS_TOPIC, REFERENCE_TOPIC, STATE_TOPIC)
from lambda_msgs.msg import (ActuatorCommand, ControllerStatus, LoopStatistics, ReferenceChunk,
                             RobotState)

TYPES = {STATE_TOPIC: RobotState, COMMAND_TOPIC: ActuatorCommand,
         REFERENCE_TOPIC: ReferenceChunk, CONTROLLER_STATUS_TOPIC: ControllerStatus,
         LOOP_STATISTICS_TOPIC: LoopStatistics}


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def read_topics(path, topics=tuple(TYPES) + (DIAGNOSTICS_TOPIC,)) -> dict:
    """{topic: [(log_time_ns, message)]} for the given topics (deserialized with rclpy)."""
    from diagnostic_msgs.msg import DiagnosticArray
    types = dict(TYPES, **{DIAGNOSTICS_TOPIC: DiagnosticArray})
    out = {t: [] for t in topics}
    with open(path, 'rb') as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(topics)):
            out[channel.topic].append((message.log_time,
                                       deserialize_message(message.data, types[channel.topic])))
    return out


def recorder_statistics(path) -> dict:
    """The recorder's per-topic counts from the rosbag2 metadata record ({} when absent, e.g.
    after the recorder was killed): {'messages_received': {...}, 'messages_lost': {...}}."""
    with open(path, 'rb') as f:
        try:
            records = list(make_reader(f).iter_metadata())
        except Exception:       # noqa: BLE001 - an unindexed (killed) file has no metadata
            return {}
    for record in records:
        if record.name == 'rosbag2':
            custom = yaml.safe_load(record.metadata['serialized_metadata']).get('custom_data')
            return {k: json.loads(v) for k, v in (custom or {}).items()
                    if k in ('messages_received', 'messages_lost')}
    return {}


def loop_statistics(windows, t_start: float = -np.inf, t_end: float = np.inf) -> dict:
    """Loop timing over the LoopStatistics windows that lie in [t_start, t_end] (stamps in s):
    latency_us {p50, p99, p999, max}, steps, deadline_misses (+ fraction), overruns."""
    chosen = [m for m in windows if t_start <= _seconds(m.header.stamp) <= t_end]
    steps = sum(m.last_counter - m.first_counter + 1 for m in chosen)
    misses = sum(m.deadline_misses for m in chosen)
    latency = np.concatenate([np.asarray(m.latency_us, dtype=float) for m in chosen]) \
        if chosen else np.zeros(0)
    step_time = np.concatenate([np.asarray(m.step_time_us, dtype=float) for m in chosen]) \
        if chosen else np.zeros(0)
    return {'windows': len(chosen), 'steps': int(steps), 'latency_us': _percentiles(latency),
            'commands': int(latency.size), 'deadline_misses': int(misses),
            'deadline_miss_fraction': misses / steps if steps else None,
            'overruns': int(sum(m.overruns for m in chosen)),
            'commands_rejected': int(sum(m.commands_rejected for m in chosen)),
            'step_time_us': _percentiles(step_time)}


def _percentiles(values) -> dict:
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {'p50': None, 'p99': None, 'p999': None, 'max': None}
    return {'p50': float(np.percentile(v, 50)), 'p99': float(np.percentile(v, 99)),
            'p999': float(np.percentile(v, 99.9)), 'max': float(v.max())}


def analyse_recording(path, path_name: str = '', controller: str = '', plot: bool = True) -> dict:
    path = pathlib.Path(path)
    data = read_topics(path)
    params = default_parameters()
    L, limit = params.arm1_length, params.force_limit
    chunks = [m for _, m in data[REFERENCE_TOPIC]]
    if not chunks:
        raise ValueError(f'{path}: no reference samples recorded')
    starts = [_seconds(m.header.stamp) for m in chunks]
    goals_start = min(starts)
    goals_end = max(t + m.time_offset[-1] for t, m in zip(starts, chunks) if m.time_offset)
    goal = chunks[-1].goal_id
    n = chunks[-1].n_coordinates
    buf = ReferenceBuffer(n, capacity=sum(len(m.time_offset) for m in chunks) + 1)
    beta_d, phases, ref_t = [], [], []
    for t0, m in zip(starts, chunks):
        if m.goal_id != goal or ReferenceChunk.PHASE_STOP in m.phase:
            continue
        times = t0 + np.asarray(m.time_offset)
        if buf.extend(times, m.q, m.qd, m.qdd, m.force_ff, m.tip_position):
            beta_d.extend(np.asarray(m.joint_angle)[0::2])
            phases.extend(m.phase)
            ref_t.extend(times)
    if not ref_t:
        raise ValueError(f'{path}: no usable reference chunk of the last goal')
    ref_t = np.array(ref_t)
    states = [m for _, m in data[STATE_TOPIC]]
    rows = []
    for m in states:
        t = _seconds(m.header.stamp)
        if not buf.covers(t):
            continue
        ref, tip_d = buf.at(t)
        b_d = float(np.interp(t, ref_t, beta_d))
        ph = phases[int(np.clip(np.searchsorted(ref_t, t), 0, len(phases) - 1))]
        rows.append([t, m.tip_position.x, m.tip_position.y, tip_d[0], tip_d[1],
                     m.sled_position[0] + L * np.cos(m.joint_angle[0]), L * np.sin(m.joint_angle[0]),
                     ref.q[0] + L * np.cos(b_d), L * np.sin(b_d),
                     m.applied_force[0], m.applied_force[1], ph])
    if not rows:
        raise ValueError(f'{path}: no state sample inside the reference horizon')
    a = np.array(rows)
    tip, tip_d = a[:, 1:3], a[:, 3:5]
    force = a[:, 9:11]
    metrics = tracking_metrics(a[:, 0] - a[0, 0], tip, tip_d, tip - a[:, 5:7], tip_d - a[:, 7:9],
                               force, np.any(np.abs(force) >= limit * (1 - 1e-9), axis=1),
                               a[:, 11])
    # loop statistics as seen by the recorder (receive times of state k and its command)
    state_time = {m.counter: t for t, m in data[STATE_TOPIC]}
    latency = [(t - state_time[m.state_counter]) / 1e3 for t, m in data[COMMAND_TOPIC]
               if m.state_counter in state_time]
    answered = {m.state_counter for _, m in data[COMMAND_TOPIC]}
    counters = sorted(state_time)
    missing = sum(1 for c in counters[:-1] if c not in answered)
    windows = [m for _, m in data[LOOP_STATISTICS_TOPIC]]
    # full windows inside the goals (a window reports the second before its stamp)
    loop = loop_statistics(windows, goals_start + 1.0, goals_end)
    recorder = recorder_statistics(path)
    # exact loss check on the one topic with a contiguous sequence: the sample counter
    recorder['state_counter_gaps'] = int(sum(b - a - 1 for a, b in zip(counters, counters[1:])
                                             if b > a))
    compute = [1e6 * m.compute_time for _, m in data[CONTROLLER_STATUS_TOPIC]]
    diag = {}
    for _, m in data[DIAGNOSTICS_TOPIC]:
        for st in m.status:
            if st.name.startswith('lambda_robot_sim'):
                diag = {kv.key: kv.value for kv in st.values}
    report = {
        'path': path_name, 'controller': controller, **metrics,
        'goals_time_s': [goals_start, goals_end],       # robot time, first to last reference
        'loop': {
            'steps': len(counters),
            'state_to_command_latency_us_at_recorder': _percentiles(latency),
            'states_without_command': missing,
            'states_without_command_fraction': missing / max(1, len(counters)),
            'controller_compute_us': _percentiles(compute),
            'simulator': diag,
        },
        'loop_statistics': loop,
        'recorder': recorder,
        'topics': {t: len(v) for t, v in data.items()},
        'recording': str(path),
    }
    if plot:
        report['plots'] = [str(_plot(path, a))]
    return report


def _plot(path: pathlib.Path, a: np.ndarray) -> pathlib.Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    t = a[:, 0] - a[0, 0]
    axes[0].plot(a[:, 3], a[:, 4], 'k--', label='desired')
    axes[0].plot(a[:, 1], a[:, 2], label='measured')
    axes[0].set_aspect('equal')
    axes[0].set_title('tip path (m)')
    axes[0].legend()
    axes[1].plot(t, 1e3 * np.hypot(a[:, 1] - a[:, 3], a[:, 2] - a[:, 4]))
    axes[1].set_title('tip error (mm)')
    axes[2].plot(t, a[:, 9], label='F1')
    axes[2].plot(t, a[:, 10], label='F2')
    axes[2].set_title('applied forces (N)')
    axes[2].legend()
    for ax in axes[1:]:
        ax.set_xlabel('time in horizon (s)')
    fig.tight_layout()
    out = path.with_suffix('.png')
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
