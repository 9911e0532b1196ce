"""`ros2 run lambda_bringup robustness` (also `make robustness`): the Monte Carlo robustness study.

Draws N robots (seeded; the distribution in robustness.yaml: end-effector mass, stiffness,
damping, friction, drive lag, sensor noise, gauge offsets, an extra sample of delay) and runs
every law on both paths against each, offline (lambda_control.closed_loop, the same runs as
`compare`), with the observer. The runs go to Dask distributed: a LocalCluster on this machine
by default (one single-threaded worker process per core), or `--scheduler tcp://HOST:PORT` for
a cluster whose workers have this workspace sourced.

Writes, in --out:
* runs.jsonl: one row per run as it finishes (the drawn parameters, every metric, failed and
  why). An interrupted study resumes: the same command skips the runs already in the file.
* summary.json and a printed table: per law and path the median and 90th percentile of each
  metric and the failure count; robustness.png: their distributions (box per law and path).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
import time
import zlib
from typing import Annotated, Any

import numpy as np
from pydantic import Field, field_validator, model_validator

from lambda_common.progress import Progress
from lambda_dynamics.config import (
    ConfigError,
    Finite,
    Model,
    StrictInt,
    config_file,
    invalid,
    load,
    one_of,
)

DEFAULT_CONFIG = config_file('lambda_bringup', 'robustness.yaml')
SUMMARY_METRICS = ('rms_error_mm', 'max_error_mm', 'max_oscillation_mm', 'residual_vibration_mm',
                   'static_offset_mm', 'settling_time_s', 'peak_force_n', 'rms_force_n')
PLOTTED = (('rms_error_mm', 'RMS tip error in motion (mm)'),
           ('max_oscillation_mm', 'first-mode oscillation (mm)'),
           ('residual_vibration_mm', 'residual vibration (mm)'))


class StudyError(ConfigError):
    """A malformed configuration or results file (the message says which and why)."""


Range = Annotated[list[Finite], Field(min_length=2, max_length=2)]
DISTRIBUTIONS = ('scale', 'uniform', 'integer', 'choice')


class Draw(Model):
    """One draw: robot.yaml keys (dotted) set from one random number of one distribution."""

    keys: Annotated[list[str], Field(min_length=1)]
    scale: Range | None = None
    uniform: Range | None = None
    integer: Annotated[list[StrictInt], Field(min_length=2, max_length=2)] | None = None
    choice: Annotated[list[Any], Field(min_length=1)] | None = None
    p: list[Finite] | None = None

    @model_validator(mode='after')
    def _one_distribution(self):
        kinds = [k for k in DISTRIBUTIONS if getattr(self, k) is not None]
        if len(kinds) != 1:
            raise invalid('', f"needs exactly one of {', '.join(DISTRIBUTIONS)}")
        if (self.p is not None or kinds == ['choice']) and \
                len(self.p or ()) != len(self.choice or ()):
            raise invalid('p', 'one probability per choice')
        return self


class RobustnessFile(Model):
    """robustness.yaml."""

    plant_model: str
    estimator: str
    paths: Annotated[list[str], Field(min_length=1)]
    controllers: Annotated[list[str], Field(min_length=1)]
    samples: Annotated[int, Field(strict=True, ge=1)]
    seed: StrictInt
    max_saturated_fraction: Annotated[float, Field(strict=True, ge=0.0, le=1.0)]
    draws: dict[str, Draw]

    @field_validator('plant_model')
    @classmethod
    def _plant(cls, value):
        from lambda_hardware.driver import PLANT_MODELS
        return one_of(value, PLANT_MODELS)

    @field_validator('estimator')
    @classmethod
    def _estimator(cls, value):
        from lambda_control.estimation import ESTIMATORS
        return one_of(value, ESTIMATORS)

    @model_validator(mode='after')
    def _known_names(self):
        from lambda_control.control_laws import FEEDBACK_LAWS
        from lambda_control.paths import load_path_config
        unknown = [c for c in self.controllers if c not in FEEDBACK_LAWS]
        unknown += [p for p in self.paths if p not in load_path_config()['paths']]
        if unknown:
            raise invalid('', f'unknown controllers or paths: {", ".join(unknown)}')
        return self


def load_config(path: pathlib.Path) -> dict:
    """The study configuration, checked: its keys and types, known laws and paths, and every
    draw names existing robot.yaml keys and one known distribution; StudyError naming the file
    and the key path."""
    from lambda_dynamics.parameters import ParameterError, default_parameters
    cfg, model = load(RobustnessFile, path, StudyError)
    nominal = default_parameters()
    for name, draw in model.draws.items():
        for key in draw.keys:
            try:
                nominal.value(key)
            except ParameterError as error:
                raise StudyError(f'{path}: draws.{name}.keys: {error}') from None
    return cfg


def draw_robot(cfg: dict, sample: int) -> dict:
    """{dotted key: value} of robot ``sample``; each draw from its own generator, seeded
    (seed, sample, CRC-32 of the draw's name): robot i is the same whatever N (a study can grow
    or resume), and whatever the order of the draws or which others there are."""
    from lambda_dynamics.parameters import default_parameters
    nominal = default_parameters()
    values = {}
    for name, draw in cfg['draws'].items():
        rng = np.random.default_rng([int(cfg['seed']), int(sample), zlib.crc32(name.encode())])
        if 'scale' in draw:
            factor = rng.uniform(*draw['scale'])
            for key in draw['keys']:
                values[key] = float(nominal.value(key) * factor)
        elif 'uniform' in draw:
            value = float(rng.uniform(*draw['uniform']))
            values.update(dict.fromkeys(draw['keys'], value))
        elif 'integer' in draw:
            value = int(rng.integers(draw['integer'][0], draw['integer'][1] + 1))
            values.update(dict.fromkeys(draw['keys'], value))
        else:
            value = draw['choice'][int(rng.choice(len(draw['choice']), p=draw['p']))]
            values.update(dict.fromkeys(draw['keys'], value))
    return values


def run_task(task: dict) -> dict:
    """One run of the study on a worker: task = {sample, controller, path, parameters, plant,
    estimator, seed, max_saturated_fraction}; returns its row (never raises: a run that
    cannot finish is a failed row saying why)."""
    from lambda_bringup.studies.compare import run_one
    from lambda_control.paths import load_path_config
    row = {k: task[k] for k in ('seed', 'sample', 'controller', 'path', 'plant', 'estimator')}
    row['parameters'] = task['parameters']
    spec = dict(case=f"robot {task['sample']}", path=task['path'],
                controller=task['controller'], feedforward='stable', plant=task['plant'],
                case_spec={'plant_set': task['parameters'], 'estimator': task['estimator']})
    started = time.perf_counter()
    try:
        result = run_one(spec)
    except Exception as error:     # noqa: BLE001 - any failure of a run is a result
        row.update(failed=True, failure=f'{type(error).__name__}: {error}')
    else:
        metrics = {k: v for k, v in result.items() if k not in row and k not in (
            'case', 'feedforward')}
        row.update(metrics)
        duration = load_path_config()['paths'][task['path']]['duration']
        row['failed'], row['failure'] = judge(metrics, duration, task['max_saturated_fraction'])
    row['wall_time_s'] = time.perf_counter() - started
    row['worker'] = _worker_address()
    return row


def _worker_address() -> str:
    """The Dask worker running this task ('' outside one)."""
    from distributed import get_worker
    try:
        return get_worker().address
    except ValueError:
        return ''


def judge(metrics: dict, motion_s: float, max_saturated_fraction: float) -> tuple[bool, str]:
    """(failed, why) of a finished run: unstable (a metric not finite, or the vibration after
    the path, about its static offset, grew past twice the largest error in motion) or
    saturated too long."""
    values = [metrics[k] for k in ('rms_error_mm', 'max_error_mm', 'residual_vibration_mm',
                                   'peak_force_n')]
    if not all(math.isfinite(v) for v in values):
        return True, 'unstable: a metric is not finite'
    if metrics['residual_vibration_mm'] > 2.0 * metrics['max_error_mm']:
        return True, (f"unstable: the error grew after the path to "
                      f"{metrics['residual_vibration_mm']:.1f} mm")
    if metrics['saturated_s'] > max_saturated_fraction * motion_s:
        return True, f"saturated {metrics['saturated_s']:.3f} s of the {motion_s} s motion"
    return False, ''


def read_rows(path: pathlib.Path, seed: int) -> tuple[list, bool]:
    """(rows, cut) of an earlier (possibly interrupted) study in ``path``: cut is True when its
    last line was left incomplete by the interruption (that line is not a row). StudyError
    when the file is another study's or damaged elsewhere."""
    if not path.exists():
        return [], False
    rows, lines, cut = [], path.read_text().splitlines(), False
    for i, line in enumerate(lines):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                cut = True
                continue
            raise StudyError(f'{path}: line {i + 1} is not JSON') from None
        if not isinstance(row, dict) or row.get('seed') != seed:
            raise StudyError(f'{path}: line {i + 1} is not a row of the study with seed {seed} '
                             '(choose another --out, or that --seed)')
        rows.append(row)
    return rows, cut


def run_key(row: dict) -> tuple:
    return row['sample'], row['controller'], row['path']


def summarize(rows: list) -> dict:
    """Per 'controller/path': runs, failures, and per metric the median and 90th percentile
    over the runs that did not fail (settling: over those that settled; 'not_settled' counts
    the others)."""
    summary = {}
    for key in sorted({(r['controller'], r['path']) for r in rows}):
        group = [r for r in rows if (r['controller'], r['path']) == key]
        ok = [r for r in group if not r['failed']]
        entry = {'runs': len(group), 'failures': len(group) - len(ok),
                 'failure_reasons': sorted({r['failure'] for r in group if r['failed']})}
        for metric in SUMMARY_METRICS:
            values = np.array([r[metric] for r in ok], dtype=float)
            finite = values[np.isfinite(values)]
            entry[metric] = ({'median': float(np.median(finite)),
                              'p90': float(np.percentile(finite, 90))}
                             if finite.size else None)
            if metric == 'settling_time_s':
                entry['not_settled'] = int(values.size - finite.size)
        summary['/'.join(key)] = entry
    return summary


PAIRS = (('r-nlc', 'nlc'), ('r-nlc-lqr', 'nlc-lqr'), ('r-nlc', 'r-nlc-lqr'))


def paired(rows: list) -> dict:
    """Per 'a vs b/path' and metric: on how many of the robots where neither run failed law
    a's value is below law b's (the same robot, so the robot's own spread cancels)."""
    by = {(r['sample'], r['controller'], r['path']): r for r in rows if not r['failed']}
    out, robots = {}, sorted({r['sample'] for r in rows})
    for a, b in PAIRS:
        for path in sorted({r['path'] for r in rows}):
            both = [(by[(i, a, path)], by[(i, b, path)]) for i in robots
                    if (i, a, path) in by and (i, b, path) in by]
            if both:
                out[f'{a} vs {b}/{path}'] = {'robots': len(both), **{
                    f'{m}_lower': sum(x[m] < y[m] for x, y in both)
                    for m in ('rms_error_mm', 'max_error_mm', 'max_oscillation_mm',
                              'residual_vibration_mm')}}
    return out


def format_summary(summary: dict) -> str:
    head = f'{"law/path":<18}{"runs":>5}{"failed":>7}' + ''.join(
        f'{m + " p50/p90":>34}' for m in SUMMARY_METRICS[:4])
    lines = [head]
    for key, e in summary.items():
        cells = ''.join(f'{_pair(e[m]):>34}' for m in SUMMARY_METRICS[:4])
        lines.append(f'{key:<18}{e["runs"]:>5}{e["failures"]:>7}' + cells)
    return '\n'.join(lines)


def _pair(stat) -> str:
    return 'n/a' if stat is None else f'{stat["median"]:.3f} / {stat["p90"]:.3f}'


def plot(rows: list, cfg: dict, out: pathlib.Path) -> pathlib.Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(PLOTTED), len(cfg['paths']), figsize=(5.5 * len(cfg['paths']),
                                                                      3.2 * len(PLOTTED)),
                             squeeze=False)
    laws = cfg['controllers']
    for j, path in enumerate(cfg['paths']):
        for i, (metric, label) in enumerate(PLOTTED):
            ax = axes[i, j]
            data = [[r[metric] for r in rows if r['controller'] == law and r['path'] == path
                     and not r['failed']] for law in laws]
            ax.boxplot([d if d else [np.nan] for d in data], tick_labels=laws)
            ax.set_yscale('log')
            ax.set_title(f'{path}: {label}', fontsize=9)
    n = len({r['sample'] for r in rows})
    fig.suptitle(f"{n} drawn robot{'s' * (n != 1)}, {cfg['plant_model']} plant, "
                 f"{cfg['estimator']} (failed runs left out)")
    fig.tight_layout()
    file = out / 'robustness.png'
    fig.savefig(file, dpi=100)
    plt.close(fig)
    return file


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog='robustness', description=__doc__.splitlines()[2])
    parser.add_argument('--samples', type=int, default=None,
                        help='robots to draw (default: samples in the configuration)')
    parser.add_argument('--seed', type=int, default=None, help='default: seed in the configuration')
    parser.add_argument('--config', type=pathlib.Path, default=DEFAULT_CONFIG)
    parser.add_argument('--out', type=pathlib.Path, default=pathlib.Path('results/robustness'))
    parser.add_argument('--scheduler', default=None,
                        help='address of a Dask scheduler (tcp://HOST:PORT); default: a '
                             'LocalCluster here')
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                        help='LocalCluster worker processes (default: all cores)')
    parser.add_argument('--controllers', nargs='*', help='only these laws')
    parser.add_argument('--paths', nargs='*', help='only these paths')
    args = parser.parse_args(argv)
    if args.samples is not None and args.samples < 1:
        parser.error('--samples must be at least 1')
    if args.workers < 1:
        parser.error('--workers must be at least 1')
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        cfg = load_config(args.config)
        for key in ('controllers', 'paths'):
            chosen = getattr(args, key)
            if chosen:
                unknown = sorted(set(chosen) - set(cfg[key]))
                if unknown:
                    raise StudyError(f'--{key}: not in the study: {", ".join(unknown)}')
                cfg[key] = chosen
        if args.seed is not None:
            cfg['seed'] = args.seed
        samples = args.samples or int(cfg['samples'])
        args.out.mkdir(parents=True, exist_ok=True)
        runs_file = args.out / 'runs.jsonl'
        done, cut = read_rows(runs_file, cfg['seed'])
        if cut:                 # rewrite without the interrupted line, then append to it
            print(f'robustness: {runs_file}: dropped its incomplete last line', file=sys.stderr)
            runs_file.write_text(''.join(json.dumps(r) + '\n' for r in done))
    except (StudyError, OSError) as error:
        print(f'robustness: {error}', file=sys.stderr)
        return 2
    finished = {run_key(r) for r in done}
    tasks = [dict(sample=i, controller=law, path=path, parameters=draw_robot(cfg, i),
                  plant=cfg['plant_model'], estimator=cfg['estimator'], seed=cfg['seed'],
                  max_saturated_fraction=cfg['max_saturated_fraction'])
             for i in range(samples) for path in cfg['paths'] for law in cfg['controllers']
             if (i, law, path) not in finished]
    print(f'robustness: {samples} robots x {len(cfg["controllers"])} laws x '
          f'{len(cfg["paths"])} paths; {len(finished)} runs already in {runs_file}, '
          f'{len(tasks)} to run', flush=True)
    started = time.perf_counter()
    if tasks:
        interrupted = _run_on_dask(tasks, args, runs_file, done)
        if interrupted:
            print(f'robustness: interrupted; {len(done)} runs are in {runs_file}: the same '
                  'command resumes', file=sys.stderr)
            return 130
    wanted = {(i, law, path) for i in range(samples) for law in cfg['controllers']
              for path in cfg['paths']}
    wall = time.perf_counter() - started
    rows = [r for r in done if run_key(r) in wanted]
    summary = summarize(rows)
    (args.out / 'summary.json').write_text(json.dumps(
        {'samples': samples, 'seed': cfg['seed'], 'plant': cfg['plant_model'],
         'estimator': cfg['estimator'], 'draws': cfg['draws'], 'summary': summary,
         'paired': paired(rows),
         'wall_time_s': wall, 'runs_this_call': len(tasks),
         'runs_per_s': len(tasks) / wall if tasks else None}, indent=1) + '\n')
    figure = plot(rows, cfg, args.out)
    print(format_summary(summary))
    rate = f', {len(tasks) / wall:.2f} runs/s' if tasks else ''
    print(f'wrote {runs_file}, {args.out / "summary.json"}, {figure}; {len(tasks)} runs in '
          f'{wall:.0f} s{rate}')
    return 0


def _run_on_dask(tasks: list, args, runs_file: pathlib.Path, done: list) -> bool:
    """Run ``tasks`` on the cluster, appending each row to ``runs_file`` (and ``done``) as it
    arrives; True when interrupted (Ctrl-C)."""
    from dask.distributed import Client, LocalCluster, as_completed
    cluster = None
    if args.scheduler:
        client = Client(args.scheduler, timeout=30)
    else:
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    bar = Progress(len(tasks), 'robustness', unit='run')
    failed = 0
    try:
        futures = {client.submit(run_task, t, pure=False): t for t in tasks}
        with open(runs_file, 'a') as out:
            for i, future in enumerate(as_completed(futures), 1):
                try:
                    row = future.result()
                except Exception as error:   # noqa: BLE001 - a worker died under the run
                    task = futures[future]
                    row = {k: task[k] for k in ('seed', 'sample', 'controller', 'path', 'plant',
                                                'estimator', 'parameters')}
                    row.update(failed=True, failure=f'worker lost: {error}')
                out.write(json.dumps(row) + '\n')
                out.flush()
                done.append(row)
                failed += row['failed']
                bar.update(i, failed=failed)
    except KeyboardInterrupt:
        return True
    finally:
        bar.close()
        client.close()
        if cluster is not None:
            cluster.close()
    return False


if __name__ == '__main__':
    sys.exit(main())
