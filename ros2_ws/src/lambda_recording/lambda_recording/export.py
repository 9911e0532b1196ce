"""A run's recorded series as time-aligned tables (pandas), for CSV or Parquet files.

Every table has ``t_s``: robot time (s, from the message's stamp) from the run's time origin
(``RunAnalysis.time_origin``: the last goal's first reference sample, else the first recorded
state), so that the tables line up with each other and with the report's figures. The
columns are the message definition's fields, flattened: nested messages by ``_`` (the tip's
``tip_position_x``), arrays one column per element counted from 1 (``sled_position_1``),
stamps as integer nanoseconds (``stamp_ns``; ``log_time_ns``: when the recorder took it).

* states: one row per /lambda/ground_truth message (RobotState);
* commands: one row per /lambda/command message (ActuatorCommand);
* estimates: one row per /lambda/estimate message (StateEstimate);
* references: one row per reference sample of /lambda/reference (ReferenceChunk: its per-sample
  arrays split per sample, ``t_s`` the sample's own time);
* tracking: one row per state inside the last goal's horizon: the measured and desired tip,
  pose, applied force, the path's phase and the tip error (m), as the metrics take them.
"""
from __future__ import annotations

import pathlib

from lambda_common.topics import COMMAND_TOPIC, ESTIMATE_TOPIC, GROUND_TRUTH_TOPIC, REFERENCE_TOPIC

from .run_analysis import SERIES_COLUMNS, RunAnalysis, stamp_ns

MESSAGE_TABLES = {'states': GROUND_TRUTH_TOPIC, 'commands': COMMAND_TOPIC,
                  'estimates': ESTIMATE_TOPIC}
FORMATS = ('csv', 'parquet')
TRACKING_COLUMNS = ['t_s', 'tip_position_x', 'tip_position_y', 'tip_desired_x',
                    'tip_desired_y', 'sled_position_1', 'sled_position_2', 'joint_angle_1',
                    'joint_angle_2', 'applied_force_1', 'applied_force_2', 'phase', 'counter',
                    'tip_error']
# ReferenceChunk fields that are not per-sample arrays
_CHUNK_FIELDS = {'header', 'goal_id', 'time_offset', 'phase', 'n_coordinates'}


def fields(message) -> list[str]:
    """The field names of a decoded message, in the definition's order."""
    return list(type(message).__slots__)


def flatten(message, prefix: str = '') -> dict:
    """{column: value} of a decoded message (see the module docstring); header.frame_id is
    left out (one frame per topic)."""
    row = {}
    for name in fields(message):
        value = getattr(message, name)
        key = prefix + name
        if name == 'header' and hasattr(value, 'stamp'):
            row[prefix + 'stamp_ns'] = stamp_ns(value.stamp)
        elif hasattr(value, 'sec') and hasattr(value, 'nanosec'):
            row[key + '_ns'] = stamp_ns(value)
        elif hasattr(type(value), '__slots__') and not isinstance(value, (str, bytes)):
            row.update(flatten(value, key + '_'))
        elif isinstance(value, (list, tuple, bytes)):
            row.update({f'{key}_{k + 1}': v for k, v in enumerate(value)
                        if isinstance(v, (int, float, bool, str))})
        else:
            row[key] = value
    return row


def tables(run: RunAnalysis) -> dict:
    """{name: pandas.DataFrame} of the tables the recording has data for (see the module
    docstring); a topic that was not recorded gives no table."""
    import pandas as pd
    data, origin = run.recording.data, run.time_origin_ns
    out = {}
    for name, topic in MESSAGE_TABLES.items():
        if data[topic]:
            out[name] = pd.DataFrame([
                {'t_s': (stamp_ns(m.header.stamp) - origin) * 1e-9, 'log_time_ns': t,
                 **flatten(m)} for t, m in data[topic]])
    if data[REFERENCE_TOPIC]:
        out['references'] = pd.DataFrame(
            [row for _, m in data[REFERENCE_TOPIC] for row in _reference_rows(m, origin)])
    if run.tracking is not None:
        c, a = SERIES_COLUMNS, run.tracking
        frame = pd.DataFrame(a, columns=TRACKING_COLUMNS[:-1])
        # t_s from the states' integer stamps (the series' float seconds resolve 0.2 us)
        stamps = {m.counter: stamp_ns(m.header.stamp) for _, m in data[GROUND_TRUTH_TOPIC]}
        frame['t_s'] = [(stamps[int(k)] - origin) * 1e-9 for k in a[:, c['counter']]]
        frame['phase'] = frame['phase'].astype(int)
        frame['counter'] = frame['counter'].astype('uint64')
        frame['tip_error'] = ((a[:, c['tip']] - a[:, c['tip_desired']]) ** 2).sum(axis=1) ** 0.5
        out['tracking'] = frame
    return out


def _reference_rows(chunk, origin_ns: int) -> list[dict]:
    """One row per sample of a ReferenceChunk: t_s, goal_id, phase and each per-sample array's
    share (q_1 .. q_n of n_coordinates, joint_angle_1, _2, ...)."""
    n = len(chunk.time_offset)
    start = (stamp_ns(chunk.header.stamp) - origin_ns) * 1e-9
    arrays = [(name, list(getattr(chunk, name))) for name in fields(chunk)
              if name not in _CHUNK_FIELDS]
    rows = []
    for k in range(n):
        row = {'t_s': start + chunk.time_offset[k], 'goal_id': chunk.goal_id,
               'phase': chunk.phase[k] if k < len(chunk.phase) else None}
        for name, values in arrays:
            width = len(values) // n if n else 0
            row.update({f'{name}_{j + 1}': values[k * width + j] for j in range(width)})
        rows.append(row)
    return rows


def write_tables(run: RunAnalysis, out_dir, fmt: str, stem: str | None = None) -> list:
    """Write ``tables(run)`` to ``out_dir`` as <stem>.<table>.<fmt> (fmt 'csv' or
    'parquet', stem: the recording's); the paths written."""
    if fmt not in FORMATS:
        raise ValueError(f'format {fmt!r}: one of {FORMATS}')
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = stem or run.recording.path.stem
    written = []
    for name, frame in tables(run).items():
        path = out_dir / f'{stem}.{name}.{fmt}'
        if fmt == 'csv':
            frame.to_csv(path, index=False)
        else:
            frame.to_parquet(path, index=False)
        written.append(path)
    return written
