"""`ros2 run lambda_recording analyse RUN.mcap [RUN2.mcap ...]`: the metrics of recorded runs,
their report (one page of figures per run; several runs: one page with them overlaid) and,
with --csv / --parquet, their series as time-aligned tables.

Needs no sourced ROS: the messages are decoded from the schemas the file carries. In a plain
shell, with the venv's Python and the package sources on PYTHONPATH (lambda_recording,
lambda_common, lambda_control, lambda_dynamics, lambda_hardware; from the repository's root):

    PYTHONPATH=$(ls -d $PWD/ros2_ws/src/lambda_* | paste -sd:) \
        .venv/bin/python -m lambda_recording.analyse RUN.mcap

Writes <stem>.analysis.json (the metrics, as the experiment runner's analysis computes them)
and <stem>.report.png beside the recording, or in --out. Exit codes: 0 (written; a figure
whose topics a recording lacks is left out with a note), 1 (a recording that cannot be read
or analysed, or an output that cannot be written; nothing is written for a set of runs with
one that cannot be read), 2 (bad arguments).
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

EXIT_UNREADABLE = 1
MAX_NAMES = 3            # runs named in an overlaid report's file name


def parse_args(argv=None):
    p = argparse.ArgumentParser(
        prog='analyse', description='Metrics, report and tables of recorded runs (MCAP). '
        'Several recordings: one report with them overlaid.')
    p.add_argument('recordings', nargs='+', type=pathlib.Path, metavar='RUN.mcap')
    p.add_argument('--out', type=pathlib.Path, metavar='DIR',
                   help="folder for the report and the metrics (default: the first "
                   "recording's folder)")
    p.add_argument('--csv', type=pathlib.Path, metavar='DIR',
                   help='write the series as CSV tables (<stem>.<table>.csv) to DIR')
    p.add_argument('--parquet', type=pathlib.Path, metavar='DIR',
                   help='write the series as Parquet tables (<stem>.<table>.parquet) to DIR')
    p.add_argument('--no-report', action='store_true', help='no report figure')
    p.add_argument('--robot', type=pathlib.Path, metavar='FILE',
                   help='a robot parameter file (robot.yaml) to analyse with instead of the '
                   'recorded robot (a recording whose robot does not validate here)')
    p.add_argument('--path', default='', metavar='NAME',
                   help="the path's name where the recording does not say it")
    p.add_argument('--controller', default='', metavar='NAME',
                   help="the controller's name where the recording does not say it")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        return _run(args)
    except KeyboardInterrupt:
        return 130


def _run(args) -> int:
    from .run_analysis import RecordedRobotError, analyse, load_recording
    runs, failed = [], 0
    for path in args.recordings:
        try:
            runs.append(analyse(load_recording(path, args.robot), args.path, args.controller))
        except RecordedRobotError as error:
            print(f'analyse: {error} (--robot FILE analyses it with a robot parameter file '
                  'instead)', file=sys.stderr)
            failed += 1
        except ValueError as error:          # RecordingError is one: missing, no MCAP
            print(f'analyse: {error}', file=sys.stderr)
            failed += 1
        except (AttributeError, KeyError, IndexError, TypeError) as error:
            # messages whose definitions lack what the analysis reads (another stack's)
            print(f'analyse: {path}: cannot be analysed: its messages are not what this '
                  f'stack records ({type(error).__name__}: {error})', file=sys.stderr)
            failed += 1
    if failed:
        print(f'analyse: {failed} of {len(args.recordings)} recordings cannot be analysed; '
              'nothing written', file=sys.stderr)
        return EXIT_UNREADABLE
    out_dir = args.out or runs[0].recording.path.parent
    stems = _unique([r.recording.path.stem for r in runs])
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        for run, stem in zip(runs, stems):
            metrics = out_dir / f'{stem}.analysis.json'
            metrics.write_text(json.dumps(run.report, indent=1, default=str) + '\n')
            print(summary(run, metrics))
        if not args.no_report:
            from .report import write_report
            name = '+'.join(stems[:MAX_NAMES]) + (
                f'+{len(stems) - MAX_NAMES}_more' if len(stems) > MAX_NAMES else '')
            report = write_report(runs, out_dir / f'{name}.report.png')
            print(f'report {report.path}: {len(report.made)} of '
                  f'{len(report.made) + len(report.skipped)} figures')
            for title, why in report.skipped.items():
                print(f'  not drawn: {title}: {why}')
            for note in report.notes:
                print(f'  note: {note}')
        for fmt in ('csv', 'parquet'):
            folder = getattr(args, fmt)
            if folder is None:
                continue
            from .export import write_tables
            for run, stem in zip(runs, stems):
                files = write_tables(run, folder, fmt, stem)
                print(f'tables {", ".join(str(f) for f in files) or "none (no series recorded)"}')
    except OSError as error:
        print(f'analyse: cannot write {error.filename or out_dir}: {error.strerror or error}',
              file=sys.stderr)
        return EXIT_UNREADABLE
    return 0


def _unique(stems: list[str]) -> list[str]:
    """The stems, a repeated one numbered (two runs of the same name from two folders)."""
    out = []
    for stem in stems:
        name, k = stem, 2
        while name in out:
            name, k = f'{stem}_{k}', k + 1
        out.append(name)
    return out


def summary(run, metrics_file) -> str:
    """A few lines on one run: what it was, its tracking, estimate and loop figures, what
    could not be computed and why."""
    from .report import label_text
    r = run.report
    lines = [f'analyse: {run.recording.path}: {label_text(run.label)}; robot '
             f"{r['robot']['hash']} ({r['robot']['from']})"]
    if 'rms_error_mm' in r:
        settled = r['settling_time_s']
        lines += [
            f"  tip error (ground truth)  in motion RMS {r['rms_error_mm']:.3f} mm, max "
            f"{r['max_error_mm']:.3f} mm; oscillation {r['max_oscillation_mm']:.3f} mm; "
            f"residual {r['residual_vibration_mm']:.3f} mm about a static offset of "
            f"{r['static_offset_mm']:.3f} mm, settled "
            + ('not within the horizon' if math.isnan(settled) else f'after {settled:.3f} s'),
            f"  force                     peak {r['peak_force_n']:.1f} N, RMS in motion "
            f"{r['rms_force_n']:.1f} N, saturated {r['saturated_s']:.3f} s"]
    est = r.get('estimation') or {}
    if est:
        lines.append(f"  estimate ({est['estimator']})            elastic error RMS "
                     f"{est['elastic_rms_mm']:.3f} mm, max {est['elastic_max_mm']:.3f} mm; "
                     f"unhealthy samples {est['unhealthy_samples']}")
    loop = r.get('loop_statistics') or {}
    if loop.get('deadline_miss_fraction') is not None:
        latency = loop['latency_us']
        lines.append(f"  loop                      deadline misses "
                     f"{100 * loop['deadline_miss_fraction']:.2f} % ({loop['deadline_misses']} "
                     f"of {loop['steps']}), latency p50 {_us(latency['p50'])}, p99 "
                     f"{_us(latency['p99'])}")
    lines += [f'  not analysed              {part}: {why}' for part, why in run.missing.items()]
    lines += [f'  note                      {note}' for note in run.recording.notes]
    lines.append(f'  metrics                   {metrics_file}')
    return '\n'.join(lines)


def _us(value) -> str:
    return f'{value:.0f} us' if value is not None else 'n/a'


if __name__ == '__main__':
    sys.exit(main())
