"""Metrics and loop statistics of a recorded run, computed from the MCAP file alone."""
from __future__ import annotations

import json
import math
import pathlib
from dataclasses import dataclass

import numpy as np
import yaml
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from lambda_common.stamps import to_seconds
from lambda_common.topics import (
    COMMAND_TOPIC,
    CONTROLLER_STATUS_TOPIC,
    DIAGNOSTICS_TOPIC,
    ESTIMATE_TOPIC,
    GROUND_TRUTH_TOPIC,
    LOOP_STATISTICS_TOPIC,
    REFERENCE_TOPIC,
    ROBOT_PARAMETERS_TOPIC,
    SENSOR_TOPIC,
)
from lambda_control.estimation import OracleEstimator
from lambda_control.metrics import estimation_metrics, run_metrics
from lambda_control.reference import ReferenceBuffer
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import ParameterError, RobotParameters, default_parameters
from lambda_msgs.msg import (
    ActuatorCommand,
    ControllerStatus,
    LoopStatistics,
    ReferenceChunk,
    RobotState,
    SensorSample,
    StateEstimate,
)

TYPES = {SENSOR_TOPIC: SensorSample, GROUND_TRUTH_TOPIC: RobotState,
         COMMAND_TOPIC: ActuatorCommand, ESTIMATE_TOPIC: StateEstimate,
         REFERENCE_TOPIC: ReferenceChunk, CONTROLLER_STATUS_TOPIC: ControllerStatus,
         LOOP_STATISTICS_TOPIC: LoopStatistics, ROBOT_PARAMETERS_TOPIC: String}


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


def recorded_robot(path, data: dict) -> tuple[RobotParameters, str]:
    """The robot a recording holds (the newest /lambda/robot_parameters of ``data``, as
    ``read_topics`` returns it) and where it came from: 'recording', or 'default' for a
    recording that holds none (made before the robot published it). ValueError when the
    recorded set is malformed."""
    recorded = data.get(ROBOT_PARAMETERS_TOPIC) or []
    if not recorded:
        return default_parameters(), 'default'
    try:
        return RobotParameters.from_json(recorded[-1][1].data,
                                         f'{path}: {ROBOT_PARAMETERS_TOPIC}'), 'recording'
    except ParameterError as error:
        raise ValueError(str(error)) from None


def recorded_run(path) -> dict[str, str]:
    """How the run was made (the recorder's run_description: the MCAP metadata record
    lambda_run), {} for a recording that holds none."""
    from .record import RUN_METADATA
    with open(path, 'rb') as f:
        try:
            records = list(make_reader(f).iter_metadata())
        except Exception:       # noqa: BLE001 - an unindexed (killed) file has no metadata
            return {}
    return next((dict(r.metadata) for r in records if r.name == RUN_METADATA), {})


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
    latency_us {p50, p99, p999, max}, steps, deadline_misses (+ fraction), overruns, records
    dropped, and per loop phase the median of the windows' medians and the largest 99th
    percentile and maximum (us)."""
    chosen = [m for m in windows if t_start <= to_seconds(m.header.stamp) <= t_end]
    steps = sum(m.last_counter - m.first_counter + 1 for m in chosen)
    misses = sum(m.deadline_misses for m in chosen)
    latency = np.concatenate([np.asarray(m.latency_us, dtype=float) for m in chosen]) \
        if chosen else np.zeros(0)
    step_time = np.concatenate([np.asarray(m.step_time_us, dtype=float) for m in chosen]) \
        if chosen else np.zeros(0)
    return {'windows': len(chosen), 'steps': int(steps), 'latency_us': percentiles(latency),
            'commands': int(latency.size), 'deadline_misses': int(misses),
            'deadline_miss_fraction': misses / steps if steps else None,
            'overruns': int(sum(m.overruns for m in chosen)),
            'commands_rejected': int(sum(m.commands_rejected for m in chosen)),
            'records_dropped': int(sum(m.dropped for m in chosen)),
            'step_time_us': percentiles(step_time), 'phase_us': _phases(chosen)}


def loop_thread_cpu(diagnostics, t_start: float = -np.inf, t_end: float = np.inf):
    """Mean CPU of the in-process loop's thread in % of one core over the /diagnostics reports
    (``[(log_time_ns, DiagnosticArray)]``) stamped in [t_start, t_end] (s); None where no
    report carries it (the simulator node does not measure it; a value that is no finite
    number, as a foreign recording may hold, is left out)."""
    values = [_finite(kv.value) for _, m in diagnostics
              if t_start <= to_seconds(m.header.stamp) <= t_end
              for st in m.status for kv in st.values if kv.key == 'loop_thread_cpu_percent']
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def _finite(text: str) -> float | None:
    """A diagnostics value as a finite number, None if it is none."""
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _phases(windows) -> dict:
    rows: dict = {}
    for m in windows:
        for name, p50, p99, top in zip(m.phase_names, m.phase_p50_us, m.phase_p99_us,
                                       m.phase_max_us):
            rows.setdefault(name, []).append((p50, p99, top))
    return {name: {'p50': float(np.median([r[0] for r in v])),
                   'p99_max': float(max(r[1] for r in v)), 'max': float(max(r[2] for r in v))}
            for name, v in rows.items()}


def percentiles(values) -> dict:
    """{p50, p99, p999, max} of ``values`` (None each when there are none)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {'p50': None, 'p99': None, 'p999': None, 'max': None}
    return {'p50': float(np.percentile(v, 50)), 'p99': float(np.percentile(v, 99)),
            'p999': float(np.percentile(v, 99.9)), 'max': float(v.max())}


def analyse_recording(path, path_name: str = '', controller: str = '', plot: bool = True) -> dict:
    """Tracking metrics (of the last goal, from the ground truth), the estimator's errors,
    loop statistics and recorder counts of a recording; with ``plot`` also a figure beside it
    (<name>.png). ValueError when the file holds no usable reference or no ground truth inside
    the reference's horizon."""
    path = pathlib.Path(path)
    data = read_topics(path)
    robot, robot_from = recorded_robot(path, data)
    reduced = LambdaModel(robot, 'reduced')
    reference = _last_goal_reference(path, [m for _, m in data[REFERENCE_TOPIC]])
    truth = [m for _, m in data[GROUND_TRUTH_TOPIC]]
    if ReferenceChunk.PHASE_MOTION not in reference.phases:
        raise ValueError(f'{path}: the recorded references of the last goal hold no sample of '
                         f'its motion ({len(reference.times)} samples recorded, '
                         f'{reference.samples_missing} missing between them: its motion\'s '
                         'chunks never reached the recorder)')
    series = _tracking_series(path, truth, reference)
    c = SERIES_COLUMNS
    metrics = run_metrics(reduced, series[:, c['t']] - series[0, c['t']], series[:, c['tip']],
                          series[:, c['tip_desired']], series[:, c['pose']],
                          series[:, c['force']], series[:, c['phase']])
    estimation, elastic = _estimation_report(reduced, truth,
                                             [m for _, m in data[ESTIMATE_TOPIC]], reference)
    report = {
        'path': path_name, 'controller': controller, **metrics,
        'robot': {'hash': robot.hash, 'from': robot_from},
        'run': recorded_run(path),
        'estimation': estimation,
        'goals_time_s': list(reference.goals_time),     # robot time, first to last reference
        **_loop_report(path, data, reference),
        'topics': {t: len(v) for t, v in data.items()},
        'recording': str(path),
    }
    if plot:
        report['plots'] = [str(_plot(path, series, elastic))]
    return report


@dataclass
class _GoalReference:
    buffer: ReferenceBuffer
    times: np.ndarray           # (M,) s, robot time
    phases: np.ndarray          # (M,) phase codes
    goals_time: tuple           # (first, last) reference time of all goals, s

    @property
    def samples_missing(self) -> int:
        """Samples missing between the recorded chunks (chunks the recorder lost)."""
        return missing_samples(self.times)

    @property
    def ends_at_rest(self) -> bool:
        """The last recorded sample is post-actuation (the goal's end was not cut off)."""
        return bool(self.phases[-1] == ReferenceChunk.PHASE_POST)


def _last_goal_reference(path, chunks) -> _GoalReference:
    """The reference samples of the last goal (stop profiles excluded)."""
    if not chunks:
        raise ValueError(f'{path}: no reference samples recorded')
    starts = [to_seconds(m.header.stamp) for m in chunks]
    goals_time = (min(starts),
                  max(t + m.time_offset[-1] for t, m in zip(starts, chunks) if m.time_offset))
    goal = chunks[-1].goal_id
    buf = ReferenceBuffer(chunks[-1].n_coordinates,
                          capacity=sum(len(m.time_offset) for m in chunks) + 1)
    phases, times = [], []
    for t0, m in zip(starts, chunks):
        if m.goal_id != goal or ReferenceChunk.PHASE_STOP in m.phase:
            continue
        chunk_times = t0 + np.asarray(m.time_offset)
        if buf.extend(chunk_times, m.q, m.qd, m.qdd, m.force_ff, m.tip_position):
            phases.extend(m.phase)
            times.extend(chunk_times)
    if not times:
        raise ValueError(f'{path}: no usable reference chunk of the last goal')
    return _GoalReference(buf, np.array(times), np.array(phases), goals_time)


def missing_samples(times) -> int:
    """Samples missing from ``times`` (N,) s, increasing, a series that is contiguous at one
    step (its median step): each larger step counts the samples that would fill it."""
    steps = np.diff(np.asarray(times, dtype=float))
    if steps.size == 0:
        return 0
    step = float(np.median(steps))
    return int(np.sum(np.round(steps[steps > 1.5 * step] / step) - 1)) if step > 0 else 0


# columns of _tracking_series' rows
SERIES_COLUMNS = {'t': 0, 'tip': slice(1, 3), 'tip_desired': slice(3, 5), 'pose': slice(5, 9),
                  'force': slice(9, 11), 'phase': 11}


def _tracking_series(path, states, ref: _GoalReference) -> np.ndarray:
    """Rows per state inside the reference (SERIES_COLUMNS): t, tip (2), desired tip (2),
    pose [s1, s2, beta1, beta2], applied force (2), phase."""
    rows = []
    for m in states:
        t = to_seconds(m.header.stamp)
        if not ref.buffer.covers(t):
            continue
        _, tip_d = ref.buffer.at(t)
        k = int(np.clip(np.searchsorted(ref.times, t), 0, len(ref.phases) - 1))
        rows.append([t, m.tip_position.x, m.tip_position.y, tip_d[0], tip_d[1],
                     *m.sled_position, *m.joint_angle, *m.applied_force, ref.phases[k]])
    if not rows:
        raise ValueError(f'{path}: no state sample inside the reference horizon')
    return np.array(rows)


def _estimation_report(reduced: LambdaModel, truth, estimates, ref: _GoalReference):
    """The recorded estimate against the ground truth of the same samples inside the
    reference horizon: (lambda_control.metrics.estimation_metrics plus the estimator's name,
    rows [t, true e1, estimated e1]); ({}, None) without estimates."""
    by_counter = {m.counter: m for m in estimates if ref.buffer.covers(to_seconds(m.header.stamp))}
    pairs = [(m, by_counter[m.counter]) for m in truth if m.counter in by_counter]
    if not pairs:
        return {}, None
    oracle = OracleEstimator(reduced)
    true_e, est_e, tip, tip_est = [], [], [], []
    beta = None
    for m, e in pairs:
        exact = oracle.step(0.0, m.sled_position, m.sled_velocity, m.elastic_position,
                            m.elastic_velocity, m.elastic_arm)
        true_e.append(exact.q[2:])
        est_e.append(e.q[2:])
        q, _ = reduced.complete(np.asarray(e.q), np.asarray(e.qd), beta)
        beta = q[2:4]
        tip.append((m.tip_position.x, m.tip_position.y))
        tip_est.append(reduced.tip_position(q))
    report = {'estimator': pairs[0][1].estimator, 'samples': len(pairs),
              **estimation_metrics(np.array(true_e), np.array(est_e), np.array(tip),
                                   np.array(tip_est)),
              'nis_mean_max': float(max(e.nis_mean for _, e in pairs)),
              'unhealthy_samples': int(sum(not e.healthy for _, e in pairs))}
    rows = np.column_stack([[to_seconds(m.header.stamp) for m, _ in pairs],
                            np.array(true_e)[:, 0], np.array(est_e)[:, 0]])
    return report, rows


def _loop_report(path, data, reference: _GoalReference) -> dict:
    """'robot_fault', 'loop' (as the recorder saw it), 'loop_statistics' (the simulator's
    windows inside the goals) and 'recorder' (its counts, the exact loss of state samples and
    the completeness of the last goal's references)."""
    goals_time = reference.goals_time
    # receive times of sample k (the loop's input: the sensors, or the ground truth when the
    # controller used the oracle and no sensors were recorded) and of its command
    loop_input = SENSOR_TOPIC if data[SENSOR_TOPIC] else GROUND_TRUTH_TOPIC
    state_time = {m.counter: t for t, m in data[loop_input]}
    latency = [(t - state_time[m.state_counter]) / 1e3 for t, m in data[COMMAND_TOPIC]
               if m.state_counter in state_time]
    answered = {m.state_counter for _, m in data[COMMAND_TOPIC]}
    counters = sorted(state_time)
    missing = sum(1 for c in counters[:-1] if c not in answered)
    windows = [m for _, m in data[LOOP_STATISTICS_TOPIC]]
    recorder = recorder_statistics(path)
    # exact loss check on the one topic with a contiguous sequence: the sample counter
    recorder['state_counter_gaps'] = int(sum(b - a - 1 for a, b in zip(counters, counters[1:])
                                             if b > a))
    recorder['reference_samples'] = len(reference.times)
    recorder['reference_samples_missing'] = reference.samples_missing
    recorder['reference_ends_at_rest'] = reference.ends_at_rest
    compute = [1e6 * m.compute_time for _, m in data[CONTROLLER_STATUS_TOPIC]]
    phases: dict = {}
    for _, m in data[CONTROLLER_STATUS_TOPIC]:
        for name, us in zip(m.phase_names, m.phase_us):
            phases.setdefault(name, []).append(us)
    diag = {}
    for _, m in data[DIAGNOSTICS_TOPIC]:
        for st in m.status:
            if st.name.startswith(('lambda_robot_sim', 'lambda_control_loop')):
                diag = {kv.key: kv.value for kv in st.values}
    faulted = [to_seconds(m.header.stamp) for _, m in data[GROUND_TRUTH_TOPIC]
               if m.status == RobotState.STATUS_FAULT]
    return {
        # the plant stopped (limit switch, numerical failure): when (s after the goals' first
        # reference), and why if diagnosed
        'robot_fault': {'samples': len(faulted),
                        'after_goal_start_s': faulted[0] - goals_time[0] if faulted else None,
                        'reason': diag.get('fault', '')},
        'loop': {
            'steps': len(counters),
            'state_to_command_latency_us_at_recorder': percentiles(latency),
            'states_without_command': missing,
            'states_without_command_fraction': missing / max(1, len(counters)),
            'controller_compute_us': percentiles(compute),
            # the controller node's phases (separate, composed; every status sample)
            'controller_phase_us': {k: percentiles(v) for k, v in phases.items()},
            'simulator': diag,
        },
        # full windows inside the goals (a window reports the second before its stamp)
        'loop_statistics': {
            **loop_statistics(windows, goals_time[0] + 1.0, goals_time[1]),
            'thread_cpu_percent': loop_thread_cpu(data[DIAGNOSTICS_TOPIC], goals_time[0] + 1.0,
                                                  goals_time[1])},
        'recorder': recorder,
    }


def _plot(path: pathlib.Path, a: np.ndarray, elastic=None) -> pathlib.Path:
    """Tip path, tip error, forces and (with an estimate recorded) arm 1's elastic coordinate,
    true and estimated."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 4 if elastic is not None else 3,
                             figsize=(18 if elastic is not None else 14, 4))
    t = a[:, 0] - a[0, 0]
    axes[0].plot(a[:, 3], a[:, 4], 'k--', label='desired')
    axes[0].plot(a[:, 1], a[:, 2], label='measured')
    axes[0].set_aspect('equal')
    axes[0].set_title('tip path (m)')
    axes[0].legend()
    axes[1].plot(t, 1e3 * np.hypot(a[:, 1] - a[:, 3], a[:, 2] - a[:, 4]))
    axes[1].set_title('tip error (mm)')
    force = a[:, SERIES_COLUMNS['force']]
    axes[2].plot(t, force[:, 0], label='F1')
    axes[2].plot(t, force[:, 1], label='F2')
    axes[2].set_title('applied forces (N)')
    axes[2].legend()
    if elastic is not None:
        te = elastic[:, 0] - a[0, 0]
        axes[3].plot(te, 1e3 * elastic[:, 1], label='true (ground truth)')
        axes[3].plot(te, 1e3 * elastic[:, 2], '--', label='estimated')
        axes[3].set_title('arm 1 elastic coordinate e1 (mm)')
        axes[3].legend()
    for ax in axes[1:]:
        ax.set_xlabel('time in horizon (s)')
    fig.tight_layout()
    out = path.with_suffix('.png')
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
