"""The report of one run, or of several overlaid, from ``run_analysis.analyse``: one page of
figures, each titled with the run(s) it shows (path, controller, deployment, plant, clock) and
its axes labelled with units. A figure that needs topics a recording lacks is left out and
says why in its place; the others are drawn.
"""
from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

import numpy as np

from lambda_common.stamps import to_seconds
from lambda_common.topics import (
    COMMAND_TOPIC,
    CONTROLLER_STATUS_TOPIC,
    GROUND_TRUTH_TOPIC,
    LOOP_STATISTICS_TOPIC,
)
from lambda_control.metrics import OSCILLATION_BAND
from lambda_control.paths import PHASE_MOTION, PHASE_POST, PHASE_PRE

from .run_analysis import SERIES_COLUMNS, RunAnalysis, model_modes, tip_error_spectrum

PHASE_SHADES = ((PHASE_PRE, 'pre-actuation', '0.6'), (PHASE_MOTION, 'motion', 'tab:blue'),
                (PHASE_POST, 'post-actuation', 'tab:green'))


class Skip(Exception):
    """A figure that cannot be drawn: none of the runs has what it needs (the reason)."""


@dataclass
class Report:
    """What ``write_report`` wrote."""

    path: pathlib.Path
    made: list = field(default_factory=list)       # titles of the figures drawn
    skipped: dict = field(default_factory=dict)    # title -> why it was left out
    notes: list = field(default_factory=list)      # runs a drawn figure lacks, and why
    figure: object = None                          # the matplotlib Figure saved


def label_text(label: dict) -> str:
    """One line naming a run (run_analysis.run_label), '?' for what the recording does not
    say, e.g. 'eight, r-nlc (ekf), loop deployment, exact plant, real time'."""
    controller = label['controller'] or 'controller ?'
    if label['estimator']:
        controller += f" ({label['estimator']})"
    parts = [label['path'] or 'path ?', controller,
             f"{label['deployment']} deployment" if label['deployment'] else 'deployment ?',
             f"{label['plant']} plant" if label['plant'] else 'plant ?']
    return ', '.join(parts + ([label['clock']] if label['clock'] else []))


def run_name(run: RunAnalysis) -> str:
    """The run's short name in legends: its file's stem."""
    return run.recording.path.stem


def write_report(runs: list[RunAnalysis], out) -> Report:
    """Draw every figure of FIGURES for ``runs`` (one run, or several overlaid in one colour
    each) on one page and save it as ``out`` (PNG)."""
    from matplotlib.figure import Figure
    out = pathlib.Path(out)
    fig = Figure(figsize=(19, 17), layout='constrained')
    report = Report(out, figure=fig)
    axes = fig.subplots(3, 3).ravel()
    heading = '\n'.join(label_text(r.label) if len(runs) == 1 else
                        f'{run_name(r)}: {label_text(r.label)}' for r in runs)
    for ax, (title, draw) in zip(axes, FIGURES):
        ax.set_title(f'{title}\n{heading}', fontsize=9)
        try:
            lacking = draw(ax, runs)
        except Skip as why:
            report.skipped[title] = str(why)
            ax.cla()
            ax.set_axis_off()
            ax.set_title(f'{title}\n{heading}', fontsize=9)
            ax.text(0.5, 0.5, f'not drawn:\n{why}', ha='center', va='center', wrap=True,
                    fontsize=10, transform=ax.transAxes)
            continue
        report.made.append(title)
        report.notes += [f'{title}: {note}' for note in lacking]
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
    names = ', '.join(r.recording.path.name for r in runs)
    robots = ', '.join(sorted({f'{r.recording.robot.hash} ({r.recording.robot_from})'
                               for r in runs}))
    fig.suptitle(f'{"Run" if len(runs) == 1 else f"{len(runs)} runs overlaid"}: {names}'
                 f'   robot {robots}', fontsize=12)
    notes = [f'{run_name(r)}: {n}' for r in runs for n in r.recording.notes] + report.notes
    if notes:
        fig.supxlabel('\n'.join(notes), fontsize=8, ha='left', x=0.01)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    return report


def _colour(i: int) -> str:
    return f'C{i % 10}'


def _name(run, runs, what: str) -> str:
    """Legend text: ``what`` alone for one run, prefixed with the run's name for several."""
    return what if len(runs) == 1 else f'{run_name(run)} {what}'.strip()


def _time_label(runs) -> str:
    with_goal = [r.reference is not None for r in runs]
    if all(with_goal):
        return "time from the goal's start (s)"
    if not any(with_goal):
        return 'time from the first recorded state (s)'
    return "time from the goal's start, or the first state without one (s)"


def _with(runs, has, why) -> tuple[list, list]:
    """(the runs for which ``has(run)``, notes on the others: ``why(run)``); Skip if none."""
    chosen = [(i, r) for i, r in enumerate(runs) if has(r)]
    lacking = [f'{run_name(r)}: {why(r)}' for r in runs if not has(r)]
    if not chosen:
        raise Skip('; '.join(why(r) for r in runs) if len(runs) == 1 else '; '.join(lacking))
    return chosen, lacking if len(runs) > 1 else []


def _no_tracking(run) -> str:
    return run.missing.get('tracking', 'no tracking series')


def _tip_path(ax, runs):
    chosen, lacking = _with(runs, lambda r: r.tracking is not None, _no_tracking)
    c = SERIES_COLUMNS
    for i, run in chosen:
        a = 1e3 * run.tracking
        ax.plot(a[:, c['tip_desired']][:, 0], a[:, c['tip_desired']][:, 1], '--', lw=1,
                color='k' if len(runs) == 1 else _colour(i), label=_name(run, runs, 'reference'))
        ax.plot(a[:, c['tip']][:, 0], a[:, c['tip']][:, 1], color=_colour(i),
                label=_name(run, runs, 'tip (ground truth)'))
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x along the rail (mm)')
    ax.set_ylabel('y (mm)')
    return lacking


def _tip_error(ax, runs):
    chosen, lacking = _with(runs, lambda r: r.tracking is not None, _no_tracking)
    c = SERIES_COLUMNS
    first = chosen[0][1]
    t = first.tracking[:, c['t']] - first.time_origin
    phase = first.tracking[:, c['phase']]
    for code, name, colour in PHASE_SHADES:
        inside = phase == code
        if not inside.any():
            continue
        # one span per run of equal phase codes
        edges = np.flatnonzero(np.diff(np.r_[0, inside.astype(int), 0]))
        for k, (a, b) in enumerate(zip(edges[::2], edges[1::2] - 1)):
            ax.axvspan(t[a], t[b], color=colour, alpha=0.15, lw=0,
                       label=(name if len(runs) == 1 else f'{name} ({run_name(first)})')
                       if k == 0 else None)
    for i, run in chosen:
        a = run.tracking
        err = 1e3 * np.hypot(*(a[:, c['tip']] - a[:, c['tip_desired']]).T)
        rms = run.report.get('rms_error_mm')
        ax.plot(a[:, c['t']] - run.time_origin, err, color=_colour(i),
                label=_name(run, runs, f'RMS in motion {rms:.2f} mm' if rms is not None else ''))
    ax.set_xlabel(_time_label(runs))
    ax.set_ylabel('tip error |y - y_d| (mm)')
    return lacking


def _forces(ax, runs):
    def has(r):
        return bool(r.recording.data[GROUND_TRUTH_TOPIC] or r.recording.data[COMMAND_TOPIC])
    chosen, lacking = _with(runs, has, lambda r: f'neither {GROUND_TRUTH_TOPIC} nor '
                            f'{COMMAND_TOPIC} recorded')
    for i, run in chosen:
        data = run.recording.data
        applied = bool(data[GROUND_TRUTH_TOPIC])
        rows = [(to_seconds(m.header.stamp), *(m.applied_force if applied else m.force)[:2])
                for _, m in data[GROUND_TRUTH_TOPIC if applied else COMMAND_TOPIC]
                if len(m.applied_force if applied else m.force) >= 2]
        if not rows:
            lacking.append(f'{run_name(run)}: no force recorded')
            continue
        a = np.array(rows)
        if run.tracking is not None:        # the goal's horizon, as the other figures
            t = run.tracking[:, SERIES_COLUMNS['t']]
            a = a[(a[:, 0] >= t[0]) & (a[:, 0] <= t[-1])]
        what = 'applied' if applied else 'commanded'
        single = len(runs) == 1
        for k, style in ((1, '-'), (2, '--')):
            ax.plot(a[:, 0] - run.time_origin, a[:, k], style, lw=1,
                    color=_colour(k - 1) if single else _colour(i),
                    label=_name(run, runs, f'F{k} {what}'))
    for limit in sorted({r.recording.robot.force_limit for _, r in chosen}):
        ax.axhline(limit, color='r', ls=':', label=f'force limit +-{limit:g} N')
        ax.axhline(-limit, color='r', ls=':')
    ax.set_xlabel(_time_label(runs))
    ax.set_ylabel('sled force (N)')
    return lacking


def _no_estimate(run) -> str:
    return run.missing.get('estimation', 'no estimate')


def _elastic(ax, runs):
    chosen, lacking = _with(runs, lambda r: r.elastic is not None, _no_estimate)
    for i, run in chosen:
        e = run.elastic
        t = e[:, 0] - run.time_origin
        estimator = run.report['estimation']['estimator']
        ax.plot(t, 1e3 * e[:, 1], color=_colour(i), label=_name(run, runs, 'true (ground truth)'))
        ax.plot(t, 1e3 * e[:, 2], '--', color='k' if len(runs) == 1 else _colour(i),
                lw=1, label=_name(run, runs, f'estimated ({estimator})'))
    ax.set_xlabel(_time_label(runs))
    ax.set_ylabel('arm 1 elastic coordinate e1 (mm)')
    return lacking


def _estimate_error(ax, runs):
    chosen, lacking = _with(runs, lambda r: r.elastic is not None, _no_estimate)
    for i, run in chosen:
        e = run.elastic
        rms = run.report['estimation']['elastic_rms_mm']
        ax.plot(e[:, 0] - run.time_origin, 1e3 * (e[:, 2] - e[:, 1]), color=_colour(i),
                label=_name(run, runs, f'RMS {rms:.3f} mm'))
    ax.axhline(0.0, color='k', lw=0.5)
    ax.set_xlabel(_time_label(runs))
    ax.set_ylabel('e1 estimated - true (mm)')
    return lacking


def _spectrum(ax, runs):
    chosen, lacking = _with(runs, lambda r: r.tracking is not None, _no_tracking)
    top = 0.0
    for i, run in chosen:
        f, amplitude = tip_error_spectrum(run.tracking)
        if f.size < 2:
            lacking.append(f'{run_name(run)}: too few samples in and after the motion')
            continue
        ax.loglog(f[1:], 1e3 * amplitude[1:], color=_colour(i), lw=1,
                  label=_name(run, runs, 'tip error, motion and after'))
        top = max(top, f[-1])
    if top == 0.0:
        raise Skip('too few samples in and after the motion')
    robots = {r.recording.robot.hash: r.recording.robot for _, r in chosen}
    for k, robot in enumerate(robots.values()):
        modes = model_modes(robot)
        f1 = modes[0]
        ax.axvspan(f1 * OSCILLATION_BAND[0], f1 * OSCILLATION_BAND[1], color='orange',
                   alpha=0.15 / len(robots), lw=0,
                   label='oscillation metric band' if k == 0 else None)
        for j, group in enumerate(_close_groups([m for m in modes if m < top])):
            for fm in group:
                ax.axvline(fm, color='k' if len(robots) == 1 else _colour(k), ls=':', lw=1,
                           label=f'plant model modes, robot {robot.hash[:8]}'
                           if j == 0 and fm == group[0] else None)
            ax.text(group[0], 1.0, ' ' + ', '.join(f'{fm:.1f}' for fm in group) + ' Hz',
                    rotation=90, va='top', ha='right', fontsize=7,
                    transform=ax.get_xaxis_transform())
    ax.set_xlabel('frequency (Hz)')
    ax.set_ylabel('tip error amplitude (mm)')
    return lacking


def _close_groups(frequencies, ratio: float = 1.05) -> list[list]:
    """Ascending frequencies grouped where each is within ``ratio`` of the previous one (one
    label for two modes that a log axis draws on top of each other)."""
    groups = []
    for f in sorted(frequencies):
        if groups and f <= groups[-1][-1] * ratio:
            groups[-1].append(f)
        else:
            groups.append([f])
    return groups


def _goal_span(ax, runs) -> None:
    """The first run's goal horizon shaded (timelines that cover the whole recording)."""
    for run in runs:
        if run.tracking is not None:
            t = run.tracking[:, SERIES_COLUMNS['t']] - run.time_origin
            ax.axvspan(t[0], t[-1], color='0.5', alpha=0.1, lw=0,
                       label="the goal's horizon" if len(runs) == 1 else
                       f"the goal's horizon ({run_name(run)})")
            return


def _latencies(run) -> np.ndarray:
    return np.concatenate([np.asarray(m.latency_us, dtype=float) for m in run.windows]) \
        if run.windows else np.zeros(0)


def _latency(ax, runs):
    chosen, lacking = _with(runs, lambda r: _latencies(r).size > 0, lambda r: (
        'no /lambda/loop_statistics window with latencies' if not r.windows else
        'its loop statistics windows hold no latency (no command in them)'))
    period_us = {1e6 * r.recording.robot.control_period for _, r in chosen}
    values = [_latencies(r) for _, r in chosen]
    top = max(max(period_us) * 1.5, max(float(np.percentile(v, 99.9)) for v in values))
    bins = np.linspace(0.0, top, 80)
    for (i, run), v in zip(chosen, values):
        p = run.report['loop_statistics']['latency_us']
        ax.hist(np.minimum(v, top), bins=bins, histtype='step', log=True, color=_colour(i),
                label=_name(run, runs, f"p50 {p['p50']:.0f} us, p99 {p['p99']:.0f} us"))
    for period in sorted(period_us):
        ax.axvline(period, color='r', ls=':', label=f'control period {period:.0f} us')
    ax.set_xlabel('latency: sample read to command written (us; the last bin: beyond)')
    ax.set_ylabel('periods (count)')
    return lacking


def _misses(ax, runs):
    """Every window of the recording, a bar over the periods it reports (the second before
    its stamp); the legend counts those inside the goal, as the metrics do."""
    def windows(r):
        return [m for _, m in r.recording.data[LOOP_STATISTICS_TOPIC]]
    chosen, lacking = _with(runs, lambda r: bool(windows(r)),
                            lambda r: f'no {LOOP_STATISTICS_TOPIC} window recorded')
    _goal_span(ax, runs)
    for i, run in chosen:
        w = windows(run)
        period = run.recording.robot.control_period
        end = np.array([to_seconds(m.header.stamp) for m in w]) - run.time_origin
        length = np.array([(m.last_counter - m.first_counter + 1) * period for m in w])
        s = run.report['loop_statistics']
        share = s['deadline_miss_fraction']
        where = 'in the goal' if run.reference is not None else 'in all'
        ax.bar(end - length, [m.deadline_misses for m in w], width=length, align='edge',
               color=_colour(i), alpha=0.6 if len(runs) > 1 else 0.9, edgecolor=_colour(i),
               label=_name(run, runs, f"{where}: {s['deadline_misses']} of {s['steps']} periods"
                           + (f' ({100 * share:.2f} %)' if share is not None else '')))
    ax.set_ylim(0.0, max(1.0, 1.1 * ax.get_ylim()[1]))
    ax.set_xlabel(_time_label(runs))
    ax.set_ylabel('deadline misses per window (count)')
    return lacking


def _modes(ax, runs):
    chosen, lacking = _with(runs, lambda r: bool(r.recording.data[CONTROLLER_STATUS_TOPIC]),
                            lambda r: f'no {CONTROLLER_STATUS_TOPIC} recorded')
    names = {}
    _goal_span(ax, runs)
    for i, run in chosen:
        statuses = run.recording.data[CONTROLLER_STATUS_TOPIC]
        t = np.array([to_seconds(m.header.stamp) for _, m in statuses]) - run.time_origin
        mode = np.array([m.mode for _, m in statuses], dtype=float)
        # a small offset per run, so that overlaid timelines stay visible
        ax.step(t, mode + 0.06 * i, where='post', color=_colour(i), label=_name(run, runs, ''))
        constants = run.recording.constants.get(CONTROLLER_STATUS_TOPIC, {})
        names.update({v: k.removeprefix('MODE_') for k, v in constants.items()
                      if k.startswith('MODE_')})
    if names:
        ax.set_yticks(sorted(names), [names[v] for v in sorted(names)])
    ax.set_xlabel(_time_label(runs))
    ax.set_ylabel('controller mode (ControllerStatus.mode)')
    return lacking


# (title, draw(ax, runs) -> notes on runs it lacks; Skip when none has what it needs)
FIGURES = (
    ('tip path vs reference', _tip_path),
    ('tip error over time, phases of the path shaded', _tip_error),
    ('sled forces and the force limit', _forces),
    ('elastic coordinate e1: true vs estimated', _elastic),
    ("elastic coordinate e1: the estimate's error", _estimate_error),
    ("tip error spectrum, the plant model's modes marked", _spectrum),
    ('loop latency', _latency),
    ('deadline misses over time', _misses),
    ('controller mode over time', _modes),
)
