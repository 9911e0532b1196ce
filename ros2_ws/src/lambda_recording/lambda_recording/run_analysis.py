"""Metrics and loop statistics of a recorded run, computed from the MCAP file alone.

The messages are decoded from the schemas the file carries (``mcap_reader``: no rclpy
deserialization, no generated message classes), so a recording is analysed without a sourced
ROS (``lambda_recording.analyse``). ``analyse_recording`` is the experiment runner's strict
entry (ValueError when the last goal cannot be measured); ``analyse`` gives whatever the
recording supports and says what it does not (a plain ``record`` of a stack without a goal has
no reference, one without an estimator no estimate).
"""
from __future__ import annotations

import json
import math
import pathlib
from dataclasses import dataclass, field

import numpy as np
import yaml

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
from lambda_control.paths import PHASE_MOTION, PHASE_POST, PHASE_STOP
from lambda_control.reference import ReferenceBuffer
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import (
    ParameterError,
    RobotParameters,
    default_parameters,
    load_parameters,
)

from .mcap_reader import (
    RecordingError,
    definition_constants,
    metadata_records,
    read_messages,
)
from .mcap_writer import RUN_METADATA

# the topics the analysis reads
ANALYSED_TOPICS = (SENSOR_TOPIC, GROUND_TRUTH_TOPIC, COMMAND_TOPIC, ESTIMATE_TOPIC,
                   REFERENCE_TOPIC, CONTROLLER_STATUS_TOPIC, LOOP_STATISTICS_TOPIC,
                   ROBOT_PARAMETERS_TOPIC, DIAGNOSTICS_TOPIC)


def read_topics(path, topics=ANALYSED_TOPICS) -> dict:
    """{topic: [(log_time_ns, message)]} for the given topics, decoded from the file's own
    schemas (``mcap_reader``). RecordingError (a ValueError) when the file is missing, no
    MCAP file or damaged."""
    recorded = read_messages(path, topics)
    if recorded.damage:
        raise RecordingError(f'{path}: damaged ({recorded.damage})')
    return recorded.messages


@dataclass
class Recording:
    """One recording as the analysis reads it."""

    path: pathlib.Path
    data: dict                   # topic -> [(log_time_ns, message)], every ANALYSED_TOPICS key
    constants: dict              # topic -> {NAME: value} its message definition declares
    robot: RobotParameters
    robot_from: str              # 'recording', 'default' (none recorded) or 'file <path>'
    run: dict                    # the lambda_run metadata record ({} without one)
    notes: list = field(default_factory=list)   # what reading found wrong (damage)


def load_recording(path, robot_file=None) -> Recording:
    """The recording at ``path`` with its robot (the recorded one, or ``robot_file``'s
    parameter set when given). RecordingError when the file cannot be read,
    RecordedRobotError when the recorded robot is malformed or does not validate here,
    ValueError when ``robot_file`` does not."""
    path = pathlib.Path(path)
    recorded = read_messages(path, ANALYSED_TOPICS)
    notes = []
    if recorded.damage:
        notes.append(f'the file is damaged ({recorded.damage}): analysed the messages read '
                     'before it')
    for topic, n in recorded.undecodable.items():
        notes.append(f'{n} messages of {topic} did not decode with their schema: left out')
    data = recorded.messages
    if robot_file is not None:
        try:
            robot, robot_from = load_parameters(robot_file), f'file {robot_file}'
        except (ParameterError, OSError) as error:
            raise ValueError(f'--robot {robot_file}: {error}') from None
    else:
        robot, robot_from = recorded_robot(path, data)
    constants = {t: definition_constants(text) for t, (_, text) in recorded.definitions.items()}
    return Recording(path, data, constants, robot, robot_from, recorded_run(path), notes)


class RecordedRobotError(ValueError):
    """A recording whose robot parameter set is malformed or does not validate here."""


def recorded_robot(path, data: dict) -> tuple[RobotParameters, str]:
    """The robot a recording holds (the newest /lambda/robot_parameters of ``data``, as
    ``read_topics`` returns it) and where it came from: 'recording', or 'default' for a
    recording that holds none (made before the robot published it). RecordedRobotError (a
    ValueError) when the recorded set is malformed."""
    recorded = data.get(ROBOT_PARAMETERS_TOPIC) or []
    if not recorded:
        return default_parameters(), 'default'
    try:
        return RobotParameters.from_json(recorded[-1][1].data,
                                         f'{path}: {ROBOT_PARAMETERS_TOPIC}'), 'recording'
    except ParameterError as error:
        raise RecordedRobotError(str(error)) from None


def recorded_run(path) -> dict[str, str]:
    """How the run was made (the recorder's run_description: the MCAP metadata record
    lambda_run), {} for a recording that holds none."""
    return metadata_records(path).get(RUN_METADATA, {})


def recorder_statistics(path) -> dict:
    """The recorder's per-topic counts from the rosbag2 metadata record ({} when absent, e.g.
    after the recorder was killed): {'messages_received': {...}, 'messages_lost': {...}}."""
    record = metadata_records(path).get('rosbag2')
    if record is None:
        return {}
    custom = yaml.safe_load(record['serialized_metadata']).get('custom_data')
    return {k: json.loads(v) for k, v in (custom or {}).items()
            if k in ('messages_received', 'messages_lost')}


def loop_statistics(windows, t_start: float = -np.inf, t_end: float = np.inf) -> dict:
    """Loop timing over the LoopStatistics windows that lie in [t_start, t_end] (stamps in s):
    latency_us {p50, p99, p999, max}, steps, deadline_misses (+ fraction), overruns, records
    dropped, and per loop phase the median of the windows' medians and the largest 99th
    percentile and maximum (us)."""
    chosen = windows_within(windows, t_start, t_end)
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


def windows_within(windows, t_start: float = -np.inf, t_end: float = np.inf) -> list:
    """The LoopStatistics windows stamped in [t_start, t_end] (s)."""
    return [m for m in windows if t_start <= to_seconds(m.header.stamp) <= t_end]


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
    loop statistics and recorder counts of a recording; with ``plot`` also the report figure
    beside it (<name>.png, ``report.write_report``). ValueError when the file holds no usable
    reference or no ground truth inside the reference's horizon."""
    path = pathlib.Path(path)
    run = analyse(load_recording(path), path_name, controller)
    if 'tracking' in run.missing:
        raise ValueError(run.missing['tracking'])
    if plot:
        from .report import write_report
        run.report['plots'] = [str(write_report([run], path.with_suffix('.png')).path)]
    return run.report


@dataclass
class RunAnalysis:
    """One run analysed as far as its recording allows."""

    recording: Recording
    label: dict                  # run_label: path, controller, estimator, deployment, plant, clock
    report: dict                 # analyse_recording's report (tracking metrics only with tracking)
    time_origin_ns: int          # robot time the series are told from (see analyse), ns
    reference: _GoalReference | None
    tracking: np.ndarray | None  # (N, 13) rows inside the last goal's horizon (SERIES_COLUMNS)
    elastic: np.ndarray | None   # (M, 3) rows [t s, true e1 m, estimated e1 m]
    windows: list                # the LoopStatistics windows the loop statistics are over
    missing: dict                # part -> why it was not computed ('tracking', 'estimation')

    @property
    def time_origin(self) -> float:
        """The time origin in s (robot time)."""
        return self.time_origin_ns * 1e-9


def analyse(rec: Recording, path_name: str = '', controller: str = '') -> RunAnalysis:
    """Everything ``rec`` supports: the last goal's tracking metrics (with a reference and the
    ground truth), the estimator's errors (with estimates and the ground truth), the loop's
    timing and the recorder's counts; ``missing`` says what could not be computed and why.
    Time origin: the last goal's first reference sample, else the first recorded state."""
    data, path = rec.data, rec.path
    reduced = LambdaModel(rec.robot, 'reduced')
    truth = [m for _, m in data[GROUND_TRUTH_TOPIC]]
    label = run_label(rec, path_name, controller)
    missing, metrics = {}, {}
    reference = tracking = None
    try:
        reference = _last_goal_reference(path, [m for _, m in data[REFERENCE_TOPIC]])
        if PHASE_MOTION not in reference.phases:
            raise ValueError(f'{path}: the recorded references of the last goal hold no sample '
                             f'of its motion ({len(reference.times)} samples recorded, '
                             f'{reference.samples_missing} missing between them: its motion\'s '
                             'chunks never reached the recorder)')
        if not truth:
            raise ValueError(f'{path}: no {GROUND_TRUTH_TOPIC} recorded (the robot publishes '
                             'it with publish_ground_truth:=true): no tracking error')
        tracking = _tracking_series(path, truth, reference)
        c = SERIES_COLUMNS
        metrics = run_metrics(reduced, tracking[:, c['t']] - tracking[0, c['t']],
                              tracking[:, c['tip']], tracking[:, c['tip_desired']],
                              tracking[:, c['pose']], tracking[:, c['force']],
                              tracking[:, c['phase']])
    except ValueError as error:
        missing['tracking'] = str(error)
        tracking = None
    covers = reference.buffer.covers if reference is not None else (lambda _t: True)
    estimation, elastic = _estimation_report(reduced, truth,
                                             [m for _, m in data[ESTIMATE_TOPIC]], covers)
    if not estimation:
        missing['estimation'] = (
            f'no {ESTIMATE_TOPIC} recorded' if not data[ESTIMATE_TOPIC] else
            f'no {GROUND_TRUTH_TOPIC} recorded' if not truth else
            'no estimate of a recorded ground-truth sample')
    if reference is not None:
        origin = reference.start_ns
    else:
        stamps = [stamp_ns(m.header.stamp) for topic in (GROUND_TRUTH_TOPIC, SENSOR_TOPIC)
                  for _, m in data[topic][:1]]
        origin = min(stamps) if stamps else 0
    loop, windows = _loop_report(rec, reference)
    report = {
        'path': label['path'], 'controller': label['controller'], **metrics,
        'robot': {'hash': rec.robot.hash, 'from': rec.robot_from},
        'run': rec.run,
        'label': label,
        'estimation': estimation,
        # robot time, first to last reference
        'goals_time_s': list(reference.goals_time) if reference is not None else None,
        'time_origin_s': origin * 1e-9,
        **loop,
        'topics': {t: len(v) for t, v in data.items()},
        'recording': str(path),
        'not_analysed': missing,
        'notes': list(rec.notes),
    }
    return RunAnalysis(rec, label, report, origin, reference, tracking, elastic, windows,
                       missing)


def run_label(rec: Recording, path_name: str = '', controller: str = '') -> dict:
    """What the run was: {path, controller, estimator, deployment, plant, clock}, from the
    arguments given, else the recording's lambda_run metadata (the experiment runner's
    arguments and parameter file), else what its messages say; '' where nothing tells."""
    try:
        args = json.loads(rec.run.get('arguments') or '{}')
    except ValueError:
        args = {}
    args = args if isinstance(args, dict) else {}
    statuses = rec.data[CONTROLLER_STATUS_TOPIC]
    status = statuses[-1][1] if statuses else None
    deployment = args.get('deployment') or _deployment(rec.data[DIAGNOSTICS_TOPIC])
    windows = rec.data[LOOP_STATISTICS_TOPIC]
    if 'lockstep' in args:
        clock = 'lockstep' if args['lockstep'] else 'real time'
    else:
        clock = windows[-1][1].clock_mode if windows else ''
        clock = 'real time' if clock == 'realtime' else clock
    return {'path': path_name or str(args.get('path') or ''),
            'controller': controller or str(args.get('controller') or '')
            or (status.control_law if status else ''),
            'estimator': str(args.get('estimator') or '') or (status.estimator if status else ''),
            'deployment': deployment,
            'plant': _plant(rec.run.get('parameter_file_text', ''), deployment),
            'clock': clock}


def _deployment(diagnostics) -> str:
    """The deployment the robot's /diagnostics reports name: the in-process loop's, or the
    simulator's (separate and composed look alike there)."""
    names = {st.name.split(':')[0] for _, m in diagnostics for st in m.status}
    if 'lambda_control_loop' in names:
        return 'loop'
    return 'separate or composed' if 'lambda_robot_sim' in names else ''


def _plant(parameter_file_text: str, deployment: str) -> str:
    """plant_model of the robot's node in the recorded parameter file ('' if not there)."""
    try:
        doc = yaml.safe_load(parameter_file_text) or {}
        node = 'control_loop' if deployment == 'loop' else 'simulator'
        return str(doc[node]['ros__parameters']['plant_model'])
    except (yaml.YAMLError, KeyError, TypeError):
        return ''


def model_modes(robot: RobotParameters) -> np.ndarray:
    """Natural frequencies (Hz, ascending) of ``robot``'s plant model at home, sleds held:
    the modes a tip error's spectrum is read against."""
    from lambda_dynamics.linear_analysis import natural_frequencies
    return natural_frequencies(LambdaModel(robot, 'plant'))


def tip_error_spectrum(tracking: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum of the tip error vector over the motion and after it (the
    oscillation metric's samples) of ``tracking`` (SERIES_COLUMNS rows): (frequencies (K,) Hz,
    amplitude (K,) m, sqrt(|X|^2 + |Y|^2) of the Hann-windowed, amplitude-corrected
    components). The rows are resampled onto their median step first (a lost sample would
    shift the phase of every later one)."""
    c = SERIES_COLUMNS
    rows = tracking[np.isin(tracking[:, c['phase']], (PHASE_MOTION, PHASE_POST))]
    t = rows[:, c['t']]
    if t.size < 16:
        return np.zeros(0), np.zeros(0)
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1], dt)
    error = rows[:, c['tip']] - rows[:, c['tip_desired']]
    window = np.hanning(grid.size)
    spectra = [np.fft.rfft(window * np.interp(grid, t, error[:, k])) for k in range(2)]
    amplitude = 2.0 * np.sqrt(sum(np.abs(s) ** 2 for s in spectra)) / window.sum()
    return np.fft.rfftfreq(grid.size, dt), amplitude


@dataclass
class _GoalReference:
    buffer: ReferenceBuffer
    times: np.ndarray           # (M,) s, robot time
    phases: np.ndarray          # (M,) phase codes
    goals_time: tuple           # (first, last) reference time of all goals, s
    start_ns: int               # robot time of the first sample, integer ns (exact)

    @property
    def samples_missing(self) -> int:
        """Samples missing between the recorded chunks (chunks the recorder lost)."""
        return missing_samples(self.times)

    @property
    def ends_at_rest(self) -> bool:
        """The last recorded sample is post-actuation (the goal's end was not cut off)."""
        return bool(self.phases[-1] == PHASE_POST)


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
    phases, times, start_ns = [], [], None
    for t0, m in zip(starts, chunks):
        if m.goal_id != goal or PHASE_STOP in m.phase:
            continue
        chunk_times = t0 + np.asarray(m.time_offset)
        if buf.extend(chunk_times, m.q, m.qd, m.qdd, m.force_ff, m.tip_position):
            if start_ns is None:
                start_ns = stamp_ns(m.header.stamp) + round(1e9 * m.time_offset[0])
            phases.extend(m.phase)
            times.extend(chunk_times)
    if not times:
        raise ValueError(f'{path}: no usable reference chunk of the last goal')
    return _GoalReference(buf, np.array(times), np.array(phases), goals_time, start_ns)


def stamp_ns(stamp) -> int:
    """A builtin_interfaces/Time as integer nanoseconds (exact, where float seconds of the
    wall clock resolve 0.2 us)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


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
                  'force': slice(9, 11), 'phase': 11, 'counter': 12}


def _tracking_series(path, states, ref: _GoalReference) -> np.ndarray:
    """Rows per state inside the reference (SERIES_COLUMNS): t, tip (2), desired tip (2),
    pose [s1, s2, beta1, beta2], applied force (2), phase, the state's sample counter."""
    rows = []
    for m in states:
        t = to_seconds(m.header.stamp)
        if not ref.buffer.covers(t):
            continue
        _, tip_d = ref.buffer.at(t)
        k = int(np.clip(np.searchsorted(ref.times, t), 0, len(ref.phases) - 1))
        rows.append([t, m.tip_position.x, m.tip_position.y, tip_d[0], tip_d[1],
                     *m.sled_position, *m.joint_angle, *m.applied_force, ref.phases[k],
                     m.counter])
    if not rows:
        raise ValueError(f'{path}: no state sample inside the reference horizon')
    return np.array(rows)


def _estimation_report(reduced: LambdaModel, truth, estimates, covers):
    """The recorded estimate against the ground truth of the same samples stamped where
    ``covers(t)`` (the reference horizon, or the whole recording without one):
    (lambda_control.metrics.estimation_metrics plus the estimator's name, rows [t, true e1,
    estimated e1]); ({}, None) without estimates."""
    by_counter = {m.counter: m for m in estimates if covers(to_seconds(m.header.stamp))}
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


def _loop_report(rec: Recording, reference: _GoalReference | None) -> tuple[dict, list]:
    """({'robot_fault', 'loop' (as the recorder saw it), 'loop_statistics' (the robot's
    windows inside the goals, every window without a reference) and 'recorder' (its counts,
    the exact loss of state samples and the completeness of the last goal's references)},
    the windows the loop statistics are over)."""
    data = rec.data
    goals_time = reference.goals_time if reference is not None else None
    # receive times of sample k (the loop's input: the sensors, or the ground truth when the
    # controller used the oracle and no sensors were recorded) and of its command
    loop_input = SENSOR_TOPIC if data[SENSOR_TOPIC] else GROUND_TRUTH_TOPIC
    state_time = {m.counter: t for t, m in data[loop_input]}
    latency = [(t - state_time[m.state_counter]) / 1e3 for t, m in data[COMMAND_TOPIC]
               if m.state_counter in state_time]
    answered = {m.state_counter for _, m in data[COMMAND_TOPIC]}
    counters = sorted(state_time)
    missing = sum(1 for c in counters[:-1] if c not in answered)
    # full windows inside the goals (a window reports the second before its stamp)
    window_range = (goals_time[0] + 1.0, goals_time[1]) if goals_time else (-np.inf, np.inf)
    windows = windows_within([m for _, m in data[LOOP_STATISTICS_TOPIC]], *window_range)
    recorder = recorder_statistics(rec.path)
    # exact loss check on the one topic with a contiguous sequence: the sample counter
    recorder['state_counter_gaps'] = int(sum(b - a - 1 for a, b in zip(counters, counters[1:])
                                             if b > a))
    recorder['reference_samples'] = len(reference.times) if reference is not None else 0
    recorder['reference_samples_missing'] = \
        reference.samples_missing if reference is not None else None
    recorder['reference_ends_at_rest'] = \
        reference.ends_at_rest if reference is not None else None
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
    fault_code = rec.constants.get(GROUND_TRUTH_TOPIC, {}).get('STATUS_FAULT')
    faulted = [to_seconds(m.header.stamp) for _, m in data[GROUND_TRUTH_TOPIC]
               if m.status == fault_code]
    start = goals_time[0] if goals_time else None
    return {
        # the plant stopped (limit switch, numerical failure): when (s after the goals' first
        # reference), and why if diagnosed
        'robot_fault': {'samples': len(faulted),
                        'after_goal_start_s': faulted[0] - start
                        if faulted and start is not None else None,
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
        'loop_statistics': {
            **loop_statistics(windows),
            'thread_cpu_percent': loop_thread_cpu(data[DIAGNOSTICS_TOPIC], *window_range)},
        'recorder': recorder,
    }, windows
