"""`ros2 run lambda_bringup compare` (also `make compare`): the offline controller comparison.

{nlc, r-nlc, nlc-lqr, r-nlc-lqr, pd} x {line, eight} on the simulated robot (the exact plant by
default, `--plant ffrf` for the floating-frame one; no ROS transport, deterministic), plus two
baselines: pd with the naive rigid feedforward, and the feedforward alone (ff: no feedback at
all, the reduced model's own error), for every robustness case in compare.yaml. The paths are
held post_actuation s (compare.yaml) after their end, longer than a goal's, to see the
vibration decay; the ff run of the oscillation_floor_case (friction off) gives each path's
oscillation floor. Prints a table, writes results/compare.json, a figure like the paper's
Figure 2 and time plots. ROS-free.
"""
from __future__ import annotations

import argparse
import concurrent.futures
import functools
import json
import os
import pathlib
import sys
import time
from typing import Annotated, Any

import numpy as np
from pydantic import Field, field_validator, model_validator

from lambda_common.progress import Progress
from lambda_control import assembly
from lambda_control.closed_loop import run_closed_loop
from lambda_control.control_laws import ControlLaw
from lambda_control.estimation import make_observer
from lambda_control.gain_design import design_gains, stability_along
from lambda_control.inversion import compute_feedforward
from lambda_control.paths import make_path
from lambda_control.settings import load_controller_config
from lambda_dynamics.config import (
    ConfigError,
    Finite,
    Model,
    NonNegative,
    config_file,
    invalid,
    load,
)
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import PLANT_MODELS, simulated_robot

DEFAULT_CONFIG = config_file('lambda_bringup', 'compare.yaml')
FIGURE_LAWS = ('nlc', 'r-nlc', 'nlc-lqr', 'r-nlc-lqr')    # the family (control_laws)
TABLE_KEYS = ('rms_error_mm', 'max_error_mm', 'max_oscillation_mm', 'residual_vibration_mm',
              'static_offset_mm', 'settling_time_s', 'peak_force_n', 'rms_force_n',
              'saturated_s')


def one_of(known, value, what='name'):
    """``value`` if it is in ``known``; else the error a model's validator raises."""
    if value not in known:
        raise invalid('', f"unknown {what} {value!r} (known: {', '.join(known)})")
    return value


class Case(Model):
    """One robustness case: plant parameters scaled or set (dotted robot.yaml keys), estimator."""

    plant_scale: dict[str, Finite] = {}
    plant_set: dict[str, Any] = {}
    estimator: str = 'ekf'

    @field_validator('estimator')
    @classmethod
    def _estimator(cls, value):
        from lambda_control.estimation import ESTIMATORS
        return one_of(ESTIMATORS, value, 'estimator')


class CompareFile(Model):
    """compare.yaml."""

    plant_model: str
    paths: Annotated[list[str], Field(min_length=1)]
    controllers: Annotated[list[str], Field(min_length=1)]
    cases: Annotated[dict[str, Case | None], Field(min_length=1)]
    post_actuation: NonNegative | None = None     # s; None: paths.yaml's (a goal's)
    oscillation_floor_case: str | None = None     # None: no floor reported

    @field_validator('plant_model')
    @classmethod
    def _plant(cls, value):
        return one_of(PLANT_MODELS, value, 'plant model')

    @field_validator('paths')
    @classmethod
    def _paths(cls, names):
        from lambda_control.paths import load_path_config
        known = sorted(load_path_config()['paths'])
        return [one_of(known, name) for name in names]

    @field_validator('controllers')
    @classmethod
    def _controllers(cls, names):
        from lambda_control.control_laws import LAWS
        return [one_of(LAWS, name) for name in names]

    @model_validator(mode='after')
    def _floor_case(self):
        if self.oscillation_floor_case is not None and \
                self.oscillation_floor_case not in self.cases:
            raise invalid('oscillation_floor_case', f'not a case: {self.oscillation_floor_case!r}'
                          f" (cases: {', '.join(self.cases)})")
        return self


def load_config(path: pathlib.Path) -> dict:
    """The comparison's configuration (compare.yaml's layout), checked before anything runs:
    the plant, paths of paths.yaml, laws, and every case's keys, plant parameters and estimator;
    ConfigError naming the file and the key."""
    from lambda_dynamics.parameters import ParameterError
    cfg, model = load(CompareFile, path, ConfigError)
    nominal = default_parameters()
    for name, case in model.cases.items():
        try:
            case_parameters((case or Case()).model_dump(), nominal)
        except (ParameterError, TypeError) as error:
            raise ConfigError(f'{path}: cases.{name}: {error}') from None
    return cfg


def case_parameters(case: dict, params=None):
    params = params or default_parameters()
    overrides = {dotted: params.value(dotted) * factor
                 for dotted, factor in case.get('plant_scale', {}).items()}
    overrides.update(case.get('plant_set', {}))
    return params.with_overrides(overrides) if overrides else params


@functools.cache
def _setup(paths: tuple = ('line', 'eight'), post_actuation: float | None = None):
    """Models, gains and feedforward of ``paths``, held ``post_actuation`` s after the path
    (None: paths.yaml's), once per process (workers rebuild them)."""
    cfg = load_controller_config()
    reduced = LambdaModel(default_parameters(), 'reduced')
    gains = design_gains(reduced, cfg)
    tip = reduced.tip_position(reduced.home()[0])
    overrides = {} if post_actuation is None else {'post_actuation': post_actuation}
    ff = {}
    for name in paths:
        path = make_path(name, tip, overrides, sample_rate=reduced.params.control_rate)
        ff[name] = {m: compute_feedforward(reduced, path, m) for m in ('stable', 'rigid')}
    return cfg, reduced, gains, ff


def run_one(spec: dict) -> dict:
    """One closed-loop run: spec = {case, case_spec, path, controller, feedforward, plant},
    optionally paths (those _setup prepares) and post_actuation (s, None: paths.yaml's)."""
    cfg, reduced, gains, ff = _setup(spec.get('paths', ('line', 'eight')),
                                     spec.get('post_actuation'))
    robot = simulated_robot(case_parameters(spec['case_spec']), spec['plant'])
    estimator = spec['case_spec'].get('estimator', 'ekf')
    controller = assembly.build(reduced.params, spec['controller'], estimator, cfg, reduced=reduced,
                             gains=gains, shadow_observer=True)
    try:
        run = run_closed_loop(robot, controller, ff[spec['path']][spec['feedforward']],
                              path_name=spec['path'])
    finally:
        robot.close()
    result = {'case': spec['case'], 'plant': spec['plant'], 'controller': spec['controller'],
              'path': spec['path'], 'estimator': estimator,
              'feedforward': spec['feedforward'], **run.metrics, 'fallbacks': run.fallbacks,
              'controller_step_us_p50': float(np.median(run.compute_time_us))}
    if spec.get('keep_series'):
        result['series'] = {k: getattr(run, k).tolist() for k in
                            ('t', 'tip', 'tip_desired', 'force', 'elastic', 'elastic_desired')}
    return result


def run_specs(cfg: dict, cases: list, plant_model: str) -> list:
    """The specs of run_one for ``cases`` (names of compare.yaml's, ``cfg``) on ``plant_model``:
    every law, pd with the rigid feedforward and ff on every path; and the ff runs of the
    oscillation_floor_case when ``cases`` leave it out (the floor is always reported)."""
    paths, floor_case = tuple(cfg['paths']), cfg.get('oscillation_floor_case')

    def spec(case, path, controller, feedforward='stable', keep_series=False):
        return dict(case=case, case_spec=cfg['cases'][case] or {}, path=path,
                    controller=controller, feedforward=feedforward, keep_series=keep_series,
                    plant=plant_model, paths=paths, post_actuation=cfg.get('post_actuation'))
    specs = []
    for case in cases:
        for path in paths:
            specs += [spec(case, path, ctrl, keep_series=case == 'nominal')
                      for ctrl in cfg['controllers']]
            specs += [spec(case, path, 'pd', 'rigid'), spec(case, path, 'ff')]
    if floor_case and floor_case not in cases:
        specs += [spec(floor_case, path, 'ff') for path in paths]
    return specs


def stability_report(plant, reduced, law, traj, observer, every_s: float = 0.1) -> dict:
    """stability_along the poses of ``traj`` every ``every_s`` (the arm deformed as the
    feedforward plans it) with the law reading ``observer``'s estimate, with the time of the
    least damped first mode; ``true_state``: the same with the law reading the true state."""
    step = max(1, round(every_s / float(traj.t[1] - traj.t[0])))
    picks = range(0, len(traj), step)
    poses = [traj.q_i[k] for k in picks]
    result = {}
    for key, estimator in (('observer', observer), ('true_state', None)):
        r = stability_along(plant, reduced, law, poses, observer=estimator)
        r['worst_first_mode_t_s'] = float(traj.t[picks[r.pop('worst_first_mode_pose')]])
        result[key] = r
    return {**result.pop('observer'), **result}


def oscillation_floors(rows: list, case: str) -> dict:
    """{path: max_oscillation_mm} of the feedforward alone (controller 'ff', no feedback) in
    ``case`` of ``rows`` (the friction-off case): what the oscillation measure reads with
    nothing to damp or excite the arm but the path and the reduced model's error."""
    return {r['path']: r['max_oscillation_mm'] for r in rows
            if r['case'] == case and r['controller'] == 'ff'}


def format_table(rows: list) -> str:
    head = f'{"case":<24}{"path":<7}{"controller":<16}' + ''.join(f'{k:>24}' for k in TABLE_KEYS)
    lines = [head]
    for r in rows:
        name = r['controller'] + (' (rigid ff)' if r['feedforward'] == 'rigid' else '')
        lines.append(f'{r["case"]:<24}{r["path"]:<7}{name:<16}'
                     + ''.join(f'{r[k]:>24.4f}' for k in TABLE_KEYS))
    return '\n'.join(lines)


def plot(rows: list, out_dir: pathlib.Path) -> list:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    files = []
    nominal = [r for r in rows if r['case'] == 'nominal' and r['feedforward'] == 'stable'
               and r['controller'] != 'ff']
    metrics = [('rms_error_mm', 'RMS tip error in motion (mm)'),
               ('max_error_mm', 'max tip error in motion (mm)'),
               ('max_oscillation_mm', 'first-mode oscillation (mm)')]
    paths = list(dict.fromkeys(r['path'] for r in rows))
    panels = [('nominal', f"{rows[0]['plant']} plant, observer (ekf): the nominal case")]
    if any(r['case'] == 'oracle' for r in rows):
        panels.append(('oracle', f"{rows[0]['plant']} plant, true state (oracle): research case"))
    fig, axes = plt.subplots(len(panels), 3, figsize=(12, 3.4 * len(panels)), squeeze=False)
    for row_axes, (case, title) in zip(axes, panels):
        chosen = [r for r in rows if r['case'] == case and r['feedforward'] == 'stable']
        for ax, (key, label) in zip(row_axes, metrics):
            laws = [c for c in FIGURE_LAWS if any(r['controller'] == c for r in chosen)]
            if not laws:       # a configuration without the family: nothing to compare
                ax.set_visible(False)
                continue
            width = 0.8 / len(laws)
            for i, ctrl in enumerate(laws):
                vals = [next((r[key] for r in chosen if r['path'] == p
                              and r['controller'] == ctrl), np.nan) for p in paths]
                ax.bar(np.arange(len(paths)) + (i - (len(laws) - 1) / 2) * width, vals, width,
                       label=ctrl)
            ax.set_xticks(range(len(paths)), paths)
            ax.set_title(label, fontsize=9)
        row_axes[0].set_ylabel(title, fontsize=8)
        row_axes[0].legend(fontsize=7)
    fig.suptitle("nlc vs r-nlc (and each with active damping), cf. the paper's Figure 2")
    fig.tight_layout()
    files.append(out_dir / 'compare_figure2.png')
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    for path in paths:
        series = [r for r in nominal if r['path'] == path and 'series' in r]
        if not series:
            continue
        fig, axes = plt.subplots(2, 2, figsize=(12, 7))
        s0 = series[0]['series']
        tipd = np.array(s0['tip_desired'])
        axes[0, 0].plot(tipd[:, 0], tipd[:, 1], 'k--', label='desired')
        for r in series:
            s = r['series']
            t, tip = np.array(s['t']), np.array(s['tip'])
            axes[0, 0].plot(tip[:, 0], tip[:, 1], label=r['controller'])
            axes[0, 1].semilogy(t, 1e3 * np.linalg.norm(tip - np.array(s['tip_desired']), axis=1)
                                + 1e-9, label=r['controller'])
            axes[1, 0].plot(t, np.array(s['force'])[:, 0], label=f'{r["controller"]} F1')
            axes[1, 1].plot(t, 1e3 * np.array(s['elastic'])[:, 0], label=r['controller'])
        axes[1, 1].plot(np.array(s0['t']), 1e3 * np.array(s0['elastic_desired'])[:, 0], 'k--',
                        label='desired')
        for ax, title in zip(axes.flat, ('tip path (m)', 'tip error (mm)', 'sled 1 force (N)',
                                         'elastic coordinate e1 (mm)')):
            ax.set_title(title)
            ax.legend(fontsize=7)
        axes[0, 0].set_aspect('equal')
        fig.tight_layout()
        files.append(out_dir / f'compare_{path}_timeseries.png')
        fig.savefig(files[-1], dpi=100)
        plt.close(fig)
    return files


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='compare', description=__doc__.splitlines()[2])
    parser.add_argument('--config', type=pathlib.Path, default=DEFAULT_CONFIG)
    parser.add_argument('--out', type=pathlib.Path, default=pathlib.Path('results'))
    parser.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument('--cases', nargs='*', help='run only these robustness cases')
    parser.add_argument('--plant', choices=PLANT_MODELS, default=None,
                        help='simulated plant (default: plant_model of the configuration)')
    args = parser.parse_args(argv)
    try:
        cfg = load_config(args.config)
    except ConfigError as error:
        print(f'compare: {error}', file=sys.stderr)
        return 2
    unknown = sorted(set(args.cases or ()) - set(cfg['cases']))
    if unknown:
        print(f"compare: --cases: not in {args.config}: {', '.join(unknown)}", file=sys.stderr)
        return 2
    plant_model = args.plant or cfg['plant_model']
    cases = [name for name in cfg['cases'] if not args.cases or name in args.cases]
    floor_case = cfg.get('oscillation_floor_case')
    started = time.perf_counter()
    paths = tuple(cfg['paths'])
    # also fills the feedforward cache for workers
    _, reduced, gains, ff = _setup(paths, cfg.get('post_actuation'))
    specs = run_specs(cfg, cases, plant_model)
    rows = []
    bar = Progress(len(specs), f'compare ({plant_model} plant)', unit='run')
    runs_started = time.perf_counter()
    with concurrent.futures.ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for i, row in enumerate(pool.map(run_one, specs), 1):
            rows.append(row)
            bar.update(i, last=f"{row['case']} {row['path']} {row['controller']} "
                               f"{row['rms_error_mm']:.3f} mm")
    bar.close()
    runs_wall = time.perf_counter() - runs_started
    plant = LambdaModel(default_parameters(), 'plant')
    observer = make_observer(reduced)
    stability = {law: {path: stability_report(plant, reduced, ControlLaw(
        law, reduced, gains, plant.params.force_limit), ff[path]['stable'], observer)
        for path in cfg['paths']} for law in cfg['controllers']}
    args.out.mkdir(parents=True, exist_ok=True)
    results = [{k: v for k, v in r.items() if k != 'series'} for r in rows]   # series: plots

    def baseline(r):
        return r['feedforward'] == 'rigid' or r['controller'] == 'ff'
    nominal = [dict(r, gains=gains.as_dict()) for r in results
               if r['case'] == 'nominal' and not baseline(r)]
    report = {
        'plant': plant_model,
        'estimator': 'ekf',          # every case but 'oracle'
        'runs': nominal,
        'baselines': [r for r in results if r['case'] == 'nominal' and baseline(r)],
        'robustness': [r for r in results if r['case'] != 'nominal'],
        'gains': gains.as_dict(), 'gain_design': gains.meta,
        'stability': stability,
        'oscillation_floor_case': floor_case,
        'oscillation_floor_mm': oscillation_floors(results, floor_case) if floor_case else {},
        'feedforward': {p: {'method': v['stable'].meta['method'],
                            'internal_eigenvalues': v['stable'].meta['internal_eigenvalues'],
                            'post_actuation_s': v['stable'].meta['path']['post_actuation']}
                        for p, v in ff.items()},
        'wall_time_s': time.perf_counter() - started,
        'runs_per_s': len(results) / runs_wall,   # the closed-loop runs (every case, law, path)
    }
    (args.out / 'compare.json').write_text(json.dumps(report, indent=1) + '\n')
    print(format_table(results))
    if floor_case:
        print(f'oscillation floor (ff alone, case {floor_case}): ' + ', '.join(
            f'{path} {mm:.4f} mm' for path, mm in report['oscillation_floor_mm'].items()))
    files = plot(rows, args.out)    # last: the results are written whatever a figure does
    print('stability along the paths (ffrf plant linearized at every 0.1 s of the path, arm '
          'deformed as planned; 1 kHz, one sample delay; the law reading the observer, and in '
          'brackets the true state):')
    for law, by_path in stability.items():
        for path, s in by_path.items():
            t = s['true_state']
            print(f'  {law:<10} {path:<6} stable {s["stable"]} ({t["stable"]})  worst damping '
                  f'{s["worst_damping"]:.4f} ({t["worst_damping"]:.4f})  first mode '
                  f'{s["worst_first_mode_damping"]:.4f} ({t["worst_first_mode_damping"]:.4f}) '
                  f'at t = {s["worst_first_mode_t_s"]:.1f} s')
    print(f'wrote {args.out / "compare.json"} and ' + ', '.join(map(str, files)))
    print(f'finished in {time.perf_counter() - started:.1f} s ({len(results)} closed-loop runs '
          f'in {runs_wall:.1f} s, {len(results) / runs_wall:.2f} runs/s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
