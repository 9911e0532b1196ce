#!/usr/bin/env python3
"""Real-time loop benchmark over ROS 2: prints numbers, writes results/bench/loop.json and
results/bench/lockstep.json. `make bench` runs it (about 12 minutes); `make bench-loop` adds
the variants (--effects, about 20 minutes).

Each run is a whole experiment (`ros2 run lambda_bringup experiment`): simulator, controller,
trajectory and recorder, the path repeated for --duration seconds. The loop figures come from
the recording itself (the simulator's /lambda/loop_statistics windows that lie inside the goals):
state-to-command latency measured in the simulator (publish of sample k to receipt of the
command answering k), deadline misses (steps whose latched command did not answer the previous
sample), overruns; recorder loss per topic from the file's metadata (middleware-reported) plus
the exact counter check on /lambda/sensors; CPU per process over the goals (/proc).
--viewer measures the default deployment (ffrf plant) with and without a Foxglove viewer
attached to the live view (`experiment --live`, a WebSocket client subscribed to every channel).

Deployments: loop (the default: robot, observer and law in one real-time thread,
`experiment --deployment loop`; its per-phase timing comes from its loop statistics), separate
(simulator and controller processes over topics) and composed (those two in one process, one
executor), each on both plants (exact: the default; ffrf: the floating-frame plant, whose step
is cheap, so the figures show what surrounds the numerics); lockstep (sim time) of the loop and
of the separate deployment for the real-time factor. --effects adds shorter runs with other
executor, priority and CPU-affinity settings. --series runs one deployment on one plant
several times (the spread of identical runs; two commits compared run for run). No
assertions: shared VMs are noisy; compare runs of one batch.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import statistics
import subprocess
import sys
import time

import yaml

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from numeric import machine  # noqa: E402

from lambda_bringup import deployments  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
PARAMS = ROOT / 'ros2_ws' / 'src' / 'lambda_bringup' / 'config' / 'lambda.yaml'

SEPARATE = ['--deployment', 'separate']
# variant name -> (experiment flags, parameter changes {node: {key: value}})
EFFECTS = {
    'separate, single-threaded executors': (SEPARATE, {'simulator': {'executor': 'single'},
                                                 'controller': {'executor': 'single'}}),
    'separate, default scheduling (realtime_priority 0)': (
        SEPARATE, {'simulator': {'realtime_priority': 0}, 'controller': {'realtime_priority': 0}}),
    'separate, nice -10 instead of SCHED_FIFO': (
        SEPARATE, {'simulator': {'realtime_priority': 0, 'nice': -10},
             'controller': {'realtime_priority': 0, 'nice': -10}}),
    # pinned with normal scheduling: with SCHED_FIFO, a process's FIFO threads (its Fast DDS
    # threads too) share the one core at one priority and starve each other
    'separate, simulator on CPU 0, controller on CPU 1 (normal scheduling)': (
        SEPARATE, {'simulator': {'cpu_affinity': [0], 'realtime_priority': 0},
             'controller': {'cpu_affinity': [1], 'realtime_priority': 0}}),
    # the loop's subscriptions reliable instead of best effort (loop_reliability auto)
    'separate, reliable loop subscriptions': (
        SEPARATE, {'simulator': {'loop_reliability': 'reliable'},
             'controller': {'loop_reliability': 'reliable'}}),
    'composed, default scheduling (realtime_priority 0)': (
        ['--composed'], {'simulator': {'realtime_priority': 0}}),
    'composed, single-threaded executor': (['--composed'], {'simulator': {'executor': 'single'}}),
    'composed, GC default (no freeze)': (['--composed'], {'simulator': {'gc_mode': 'default'}}),
    'loop, normal scheduling (loop_priority 0)': (
        ['--deployment', 'loop'], {'control_loop': {'loop_priority': 0}}),
}
DEPLOYMENTS = tuple(deployments.DEPLOYMENTS)
# s of wall time a goal may take: a deployment that cannot keep up (the composed one on the exact
# plant: one eight in about 220 s) is recorded as failed instead of holding the batch up
GOAL_TIMEOUT_S = 60
FFRF = {'simulator': {'plant_model': 'ffrf'}, 'control_loop': {'plant_model': 'ffrf'}}


def repeats_for(path: str, duration: float, params: dict) -> int:
    from lambda_control.paths import load_path_config, make_path
    from lambda_dynamics.parameters import default_parameters
    horizon = make_path(path, (0.0, 0.5), None, load_path_config(),
                        sample_rate=default_parameters().control_rate).horizon
    start_delay = params['trajectory']['ros__parameters'].get('start_delay', 0.3)
    return max(1, math.ceil(duration / (horizon + start_delay + 0.2)))


class Viewer:
    """A Foxglove WebSocket client in a thread: connects to ws://127.0.0.1:``port`` (retrying
    until the live view is up), subscribes to every advertised channel and counts messages."""

    def __init__(self, port: int = 8765):
        import threading
        self.port, self.messages, self.channels = port, 0, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        import asyncio
        asyncio.run(self._watch())

    async def _watch(self):
        import asyncio

        import websockets
        while not self._stop.is_set():
            try:
                async with websockets.connect(f'ws://127.0.0.1:{self.port}',
                                              subprotocols=['foxglove.sdk.v1']) as ws:
                    subscribed = set()
                    while not self._stop.is_set():
                        try:
                            data = await asyncio.wait_for(ws.recv(), 0.5)
                        except TimeoutError:
                            continue
                        if isinstance(data, bytes):
                            self.messages += 1
                            continue
                        message = json.loads(data)
                        if message.get('op') == 'advertise':
                            new = [c['id'] for c in message['channels']
                                   if c['id'] not in subscribed]
                            subscribed.update(new)
                            self.channels = len(subscribed)
                            await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                                {'id': c, 'channelId': c} for c in new]}))
            except (OSError, websockets.exceptions.WebSocketException):
                await asyncio.sleep(0.5)

    def stop(self) -> dict:
        self._stop.set()
        self._thread.join(5)
        return {'channels': self.channels, 'messages': self.messages}


def run(name: str, flags: list[str], changes: dict, args, out_dir: pathlib.Path,
        viewer: bool = False) -> dict:
    params = yaml.safe_load(PARAMS.read_text())
    for node, values in changes.items():
        params[node]['ros__parameters'].update(values)
    slug = ''.join(c if c.isalnum() else '_' for c in name).strip('_')
    params_file = out_dir / f'{slug}.params.yaml'
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    record = out_dir / f'{slug}.mcap'
    repeat = repeats_for(args.path, args.duration if '--lockstep' not in flags
                         else args.lockstep_duration, params)
    cmd = ['ros2', 'run', 'lambda_bringup', 'experiment', '--path', args.path, '--controller',
           args.controller, '--repeat', str(repeat), '--record', str(record),
           '--params', str(params_file), '--timeout', str(GOAL_TIMEOUT_S), *flags]
    print(f'[{name}] {" ".join(cmd[3:])}', flush=True)
    t0 = time.monotonic()
    client = Viewer() if viewer else None
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    watched = client.stop() if client else None
    (out_dir / f'{slug}.log').write_text(proc.stdout)
    metrics_file = record.with_suffix('.metrics.json')
    if proc.returncode != 0 or not metrics_file.exists():
        print(f'[{name}] failed (exit {proc.returncode}); log: {out_dir / (slug + ".log")}')
        return {'error': f'experiment exit code {proc.returncode}', 'command': cmd,
                'log_tail': proc.stdout[-600:]}
    m = json.loads(metrics_file.read_text())
    loop, rec = m['loop_statistics'], m['recorder']
    lost = dict(rec.get('messages_lost', {}))
    lost['/lambda/sensors (counter gaps)'] = rec.get('state_counter_gaps')
    result = {
        'latency_us': loop['latency_us'], 'deadline_misses': loop['deadline_misses'],
        'deadline_miss_fraction': loop['deadline_miss_fraction'], 'steps': loop['steps'],
        'overruns': loop['overruns'], 'recorder_loss': lost,
        'recorder_received': rec.get('messages_received', {}),
        'cpu_percent': m['cpu_percent'], 'step_time_us': loop['step_time_us'],
        'commands_rejected': loop['commands_rejected'],
        'goals': repeat, 'goals_wall_s': m['action_result']['goals_wall_s'],
        'goals_robot_s': m['action_result']['goals_robot_s'],
        'realtime_factor': m['action_result']['realtime_factor'],
        'rms_error_mm': m['rms_error_mm'], 'max_error_mm': m['max_error_mm'],
        'phase_us': loop.get('phase_us'), 'records_dropped': loop.get('records_dropped'),
        'thread_cpu_percent': loop.get('thread_cpu_percent'),     # the in-process loop's
        # over topics, the controller node's own phases (from its status samples)
        'controller_phase_us': m['loop'].get('controller_phase_us') or None,
        'run_wall_s': time.monotonic() - t0, 'recording': os.path.relpath(record, ROOT),
        'parameter_changes': changes, 'flags': flags, 'viewer': watched,
    }
    lat = result['latency_us']
    print(f'[{name}] latency p50 {lat["p50"]:.0f} p99 {lat["p99"]:.0f} p99.9 {lat["p999"]:.0f} '
          f'max {lat["max"]:.0f} us; deadline misses {result["deadline_misses"]} of '
          f'{result["steps"]} ({100 * (result["deadline_miss_fraction"] or 0):.2f} %); overruns '
          f'{result["overruns"]}; recorder loss {sum(v or 0 for v in lost.values())}; CPU '
          + ', '.join(f'{k} {v:.0f} %' for k, v in result['cpu_percent'].items())
          + '; real-time factor ' + ('unmeasured' if result['realtime_factor'] is None
                                      else f'{result["realtime_factor"]:.2f}') + '; tip RMS '
          f'{result["rms_error_mm"]:.4f} mm', flush=True)
    if result['phase_us']:
        print(f'[{name}] phases p50 ' + ', '.join(f'{k} {v["p50"]:.0f}'
                                                  for k, v in result['phase_us'].items())
              + ' us' + (f'; loop thread CPU {result["thread_cpu_percent"]:.1f} %'
                         if result['thread_cpu_percent'] is not None else ''), flush=True)
    if result['controller_phase_us']:
        print(f'[{name}] controller phases p50 ' + ', '.join(
            f'{k} {v["p50"]:.0f}' for k, v in result['controller_phase_us'].items()) + ' us',
            flush=True)
    return result


def floor(plant: str, args) -> dict:
    """The floor: the bare loop (``ControlLoop``, no ROS at all) at the same period and
    priority (SCHED_FIFO 80 when permitted, garbage collector frozen) doing the same work
    (plant step, observer, law) on the same path, repeated for --duration s; the same figures
    as a deployment (latency from reading sample k to its command written)."""
    import gc

    import numpy as np

    from lambda_control import assembly
    from lambda_control.control_loop import trajectory_chunks
    from lambda_control.inversion import compute_feedforward
    from lambda_control.paths import make_path
    from lambda_hardware.driver import simulated_robot
    from lambda_hardware.supervisor import WATCHDOG_RAMP_TIME, WATCHDOG_TIMEOUT, CommandSupervisor
    built = assembly.build(law=args.controller)
    params, reduced = built.params, built.reduced
    traj = compute_feedforward(reduced, make_path(args.path, reduced.tip_position(
        reduced.home()[0]), sample_rate=params.control_rate))
    loop = built.control_loop(
        simulated_robot(params, plant),
        CommandSupervisor.for_robot(params, WATCHDOG_TIMEOUT, WATCHDOG_RAMP_TIME),
        clock_mode='realtime', statistics_every=1000, outbox_size=5000, priority=80)
    windows = []

    def drain():
        windows.extend(r.window for r in loop.take_records(0.0) if r.window is not None)
    gc.collect()
    gc.freeze()
    gc.disable()
    t0 = time.monotonic()
    loop.start()
    time.sleep(0.5)                                     # the observer's tare
    start_window = len(windows)
    end = time.monotonic() + args.duration
    while time.monotonic() < end and loop.running:
        start = loop.time_base + loop.ticks * loop.period + 0.3
        for chunk in trajectory_chunks('floor', start, traj):
            loop.post_reference(chunk)
        while time.time() < start + traj.t[-1] + 0.2:      # the robot's clock: the wall's
            time.sleep(0.5)
            drain()
    loop.stop()
    gc.enable()
    drain()
    chosen = [w for w in windows[start_window:] if w.last_counter >= w.first_counter]
    steps = sum(w.last_counter - w.first_counter + 1 for w in chosen)
    misses = sum(w.deadline_misses for w in chosen)
    latency = np.concatenate([w.latency_us for w in chosen]) if chosen else np.zeros(0)
    phases = {name: float(np.median(np.concatenate([w.phase_us[name] for w in chosen])))
              for name in (chosen[0].phase_us if chosen else {})}
    result = {'latency_us': {k: float(np.percentile(latency, q)) if latency.size else None
                             for k, q in (('p50', 50), ('p99', 99), ('p999', 99.9),
                                          ('max', 100))},
              'deadline_misses': int(misses), 'steps': int(steps),
              'deadline_miss_fraction': misses / steps if steps else None,
              'overruns': int(sum(w.overruns for w in chosen)), 'recorder_loss': None,
              'phase_us': phases, 'priority': loop.priority_error or loop.priority,
              'error': repr(loop.error) if loop.error else None,
              'run_wall_s': time.monotonic() - t0}
    lat = result['latency_us']
    print(f'[floor, {plant} plant] latency p50 {lat["p50"]:.0f} p99 {lat["p99"]:.0f} max '
          f'{lat["max"]:.0f} us; deadline misses {misses} of {steps} '
          f'({100 * (result["deadline_miss_fraction"] or 0):.2f} %); phases p50 '
          + ', '.join(f'{k} {v:.0f}' for k, v in phases.items()) + ' us', flush=True)
    return result


def bound(floor_result: dict) -> float | None:
    """The real-time factor the numerical work alone allows: one period over plant step +
    observer + law per period (medians of the floor run)."""
    ph = floor_result.get('phase_us') or {}
    work = sum(ph.get(k, 0.0) for k in ('integrate', 'estimate', 'law'))
    return 1e3 / work if work else None


def lockstep_figures(result: dict, plant: str, floor_result: dict) -> dict:
    return {'realtime_factor': result.get('realtime_factor'), 'plant': plant,
            'bound': bound(floor_result), 'robot_s': result.get('goals_robot_s'),
            'wall_s': result.get('goals_wall_s'), 'rms_error_mm': result.get('rms_error_mm'),
            'cpu_percent': result.get('cpu_percent'), 'phase_us': result.get('phase_us'),
            'thread_cpu_percent': result.get('thread_cpu_percent'),
            'recording': result.get('recording'), 'error': result.get('error')}


def series(args, info: dict, runs_dir: pathlib.Path) -> int:
    """--runs runs of one deployment on one plant (``args.series``: 'DEPLOYMENT,PLANT'), in
    lockstep with --lockstep; writes series.json: every run, and the min / median / max of the
    deadline misses, p99 latency, real-time factor and the loop thread's CPU."""
    deployment, _, plant = args.series.partition(',')
    if deployment not in DEPLOYMENTS or plant not in ('exact', 'ffrf') or args.runs < 1:
        print(f'--series: expected DEPLOYMENT,PLANT (deployment {", ".join(DEPLOYMENTS)}; plant '
              f'exact or ffrf) and --runs >= 1, got {args.series!r} and {args.runs}',
              file=sys.stderr)
        return 2
    flags = ['--deployment', deployment] + (['--lockstep'] if args.lockstep else [])
    kind = 'lockstep, ' if args.lockstep else ''
    runs = [run(f'{kind}{deployment}, {plant} plant, run {i + 1}', flags,
                FFRF if plant == 'ffrf' else {}, args, runs_dir) for i in range(args.runs)]
    ok = [r for r in runs if not r.get('error')]

    def spread(value) -> dict | None:
        v = sorted(x for x in map(value, ok) if x is not None)   # None: not measured there
        return {'min': v[0], 'median': statistics.median(v), 'max': v[-1]} if v else None
    out = {'machine': info, 'path': args.path, 'controller': args.controller,
           'deployment': deployment, 'plant': plant, 'lockstep': args.lockstep,
           'duration_s': args.lockstep_duration if args.lockstep else args.duration,
           'deadline_miss_fraction': spread(lambda r: r['deadline_miss_fraction']),
           'latency_p99_us': spread(lambda r: r['latency_us']['p99']),
           'realtime_factor': spread(lambda r: r['realtime_factor']),
           'thread_cpu_percent': spread(lambda r: r.get('thread_cpu_percent')), 'runs': runs}
    (args.out / 'series.json').write_text(json.dumps(out, indent=1) + '\n')
    for key in ('deadline_miss_fraction', 'latency_p99_us', 'realtime_factor',
                'thread_cpu_percent'):
        if out[key]:
            print(f'[series] {key}: ' + ' / '.join(f'{k} {v:.4g}' for k, v in out[key].items()))
    print(f'wrote {args.out / "series.json"}')
    return 1 if len(ok) < len(runs) else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=30.0, help='s of goals per run')
    parser.add_argument('--lockstep-duration', type=float, default=30.0,
                        help='robot s of goals in the lockstep run')
    parser.add_argument('--path', default='eight')
    parser.add_argument('--controller', default='r-nlc')
    parser.add_argument('--effects', action='store_true',
                        help='also run the executor / priority / affinity variants')
    parser.add_argument('--effects-duration', type=float, default=20.0)
    parser.add_argument('--viewer', action='store_true',
                        help='only this: the ffrf plant with and without a Foxglove viewer '
                             'attached, --effects-duration s each (writes viewer.json)')
    parser.add_argument('--series', metavar='DEPLOYMENT,PLANT',
                        help='only this: --runs runs of one deployment (loop, separate, '
                             'composed) on one plant (exact, ffrf); writes series.json')
    parser.add_argument('--runs', type=int, default=3, help='runs of --series')
    parser.add_argument('--lockstep', action='store_true', help='--series in lockstep')
    parser.add_argument('--out', type=pathlib.Path, default=ROOT / 'results' / 'bench')
    args = parser.parse_args(argv)
    runs_dir = args.out / 'runs'
    runs_dir.mkdir(parents=True, exist_ok=True)
    info = dict(machine(), load_average_before=os.getloadavg())
    if args.series:
        return series(args, info, runs_dir)
    if args.viewer:
        short = argparse.Namespace(**{**vars(args), 'duration': args.effects_duration})
        viewer = {'machine': info, 'path': args.path, 'controller': args.controller,
                  'plant': 'ffrf', 'duration_s': args.effects_duration,
                  'without': run('loop, ffrf plant', [], FFRF, short, runs_dir),
                  'with': run('loop, ffrf plant, Foxglove viewer attached', ['--live'],
                              FFRF, short, runs_dir, viewer=True)}
        (args.out / 'viewer.json').write_text(json.dumps(viewer, indent=1) + '\n')
        print(f'wrote {args.out / "viewer.json"}')
        return 1 if any('error' in viewer[k] for k in ('without', 'with')) else 0
    # the default plant (exact) at the top level, as the separate and composed figures always
    # were; the ffrf plant (cheap steps: what surrounds the numerics) under 'ffrf'
    loop = {'machine': info, 'path': args.path, 'controller': args.controller,
            'duration_s': args.duration, 'plant': 'exact'}
    for plant, changes, out in (('exact', {}, loop), ('ffrf', FFRF, loop.setdefault('ffrf', {}))):
        out['floor'] = floor(plant, args)
        for d in DEPLOYMENTS:
            out[d] = run(f'{d}, {plant} plant', ['--deployment', d], changes, args, runs_dir)
        out['phases_us'] = {d: out[d].get('phase_us') for d in ('floor', *DEPLOYMENTS)}
    if args.effects:
        short = argparse.Namespace(**{**vars(args), 'duration': args.effects_duration})
        loop['effects'] = {name: run(name, flags, changes, short, runs_dir)
                           for name, (flags, changes) in EFFECTS.items()}
    lockstep = {'machine': info, 'path': args.path, 'controller': args.controller}
    for plant, changes, suffix in (('exact', {}, ''), ('ffrf', FFRF, '_ffrf')):
        floor_result = loop['floor'] if plant == 'exact' else loop['ffrf']['floor']
        for d in ('loop', 'separate'):
            lock = run(f'lockstep, {d}, {plant} plant', ['--lockstep', '--deployment', d],
                       changes, args, runs_dir)
            lockstep[d + suffix] = lockstep_figures(lock, plant, floor_result)
    lockstep['realtime_factor'] = lockstep['separate']['realtime_factor']
    (args.out / 'loop.json').write_text(json.dumps(loop, indent=1) + '\n')
    (args.out / 'lockstep.json').write_text(json.dumps(lockstep, indent=1) + '\n')
    print(f'wrote {args.out / "loop.json"} and {args.out / "lockstep.json"}')
    failed = [f'{plant} {d}' for plant, out in (('exact', loop), ('ffrf', loop['ffrf']))
              for d in ('floor', *DEPLOYMENTS) if out[d].get('error')] + [
        k for k, v in lockstep.items() if isinstance(v, dict) and v.get('error')]
    return 1 if failed else 0


if __name__ == '__main__':
    raise SystemExit(main())
