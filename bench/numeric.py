#!/usr/bin/env python3
"""Numerical-core benchmark: prints numbers and writes results/bench/numeric.json.

Measures (each call timed on its own; median and p99 in microseconds unless stated):
plant right-hand side (q_i'' of the plant), reduced model (Mbar, fbar, Bbar), one plant step
(one 1 ms control period at the default integration step; the exact robot's, sample and sensor
reading included, near home and under the eight's feedforward), the real-time factor of simulating
10 s of the plant, every control law's step, the feedforward solve for both paths (s) and the
load of a cached feedforward (ms). No assertions: shared VMs are noisy; compare runs.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import sys
import tempfile
import time

import numpy as np


def stats(samples_s) -> dict:
    us = np.asarray(samples_s) * 1e6
    return {'p50': float(np.median(us)), 'p99': float(np.percentile(us, 99)), 'n': int(us.size)}


def timed(fn, n: int, *args, warmup: int = 50, **kwargs) -> list:
    """Seconds of each of ``n`` calls fn(*args, **kwargs), after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn(*args, **kwargs)
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn(*args, **kwargs)
        out.append(time.perf_counter() - t0)
    return out


def machine() -> dict:
    """The CPU (model name, family and model: the same name covers VMs 2x apart), cores and
    Python of this run."""
    info = {'model name': platform.processor(), 'cpu family': None, 'model': None}
    try:
        for line in open('/proc/cpuinfo'):
            key, _, value = line.partition(':')
            key = key.strip()
            if key in info and (info[key] is None or key == 'model name'):
                info[key] = value.strip()
            if key == 'model name':
                break
    except OSError:
        pass
    return {'cores': os.cpu_count(), 'cpu': info['model name'], 'cpu_family': info['cpu family'],
            'cpu_model': info['model'], 'python': platform.python_version()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=pathlib.Path, default=pathlib.Path('results/bench'))
    parser.add_argument('-n', type=int, default=5000, help='timed calls per item')
    args = parser.parse_args(argv)
    from lambda_control.control_laws import LAWS, ControlLaw, Reference
    from lambda_control.gain_design import design_gains
    from lambda_control.inversion import compute_feedforward, stable_inversion
    from lambda_control.paths import make_path
    from lambda_control.settings import load_controller_config
    from lambda_dynamics.model import LambdaModel
    from lambda_dynamics.parameters import default_parameters
    from lambda_dynamics.simulation import FixedStepIntegrator

    p = default_parameters()
    plant, reduced = LambdaModel(p, 'plant'), LambdaModel(p, 'reduced')
    rng = np.random.default_rng(0)
    qp, _ = plant.home()
    qi_p = qp[plant.independent] + np.r_[0.01, 0.0, rng.normal(scale=1e-3, size=6)]
    qdi_p = rng.normal(scale=0.1, size=plant.n_independent)
    beta = plant.complete(qi_p, qdi_p)[0][2:4]
    res = {'machine': machine()}
    res['plant_rhs_us'] = stats(timed(lambda: plant.accelerations(qi_p, qdi_p, (1.0, 2.0), beta),
                                      args.n))
    qr, _ = reduced.home()
    qi_r = qr[reduced.independent] + np.r_[0.01, 0.0, 1e-3]
    qdi_r = np.array([0.1, -0.1, 0.01])
    beta_r = reduced.complete(qi_r, qdi_r)[0][2:4]
    res['reduced_model_us'] = stats(timed(lambda: reduced.loop_free(qi_r, qdi_r, beta_r), args.n))
    sim = FixedStepIntegrator(plant)
    step_count = [0]

    def plant_step():            # a zero-mean input keeps the robot near home
        step_count[0] += 1
        f = 3.0 * np.cos(0.01 * step_count[0])
        sim.advance((f, -0.5 * f), p.control_period)

    res['plant_step_us'] = stats(timed(plant_step, args.n // 2))
    res['plant_step_us']['integration_step_s'] = sim.step
    # the exact plant: one period = advance (drives, friction, implicit steps) + its sample and
    # sensor reading; 'exact' near home (the input above), 'exact_eight' under the eight's
    # feedforward forces (open loop: large, fast motion, the Jacobian updated more often)
    from lambda_hardware.driver import ExactRobot
    eight = stable_inversion(reduced, make_path('eight', reduced.tip_position(reduced.home()[0]),
                                                sample_rate=p.control_rate))
    for key in ('exact', 'exact_eight'):
        exact = ExactRobot(p)
        if key == 'exact_eight':
            exact.reset(eight.q_i[0, :2])

        def exact_step(robot=exact, key=key):
            step_count[0] += 1
            if key == 'exact':
                f = 3.0 * np.cos(0.01 * step_count[0])
                robot.step((f, -0.5 * f), p.control_period)
            else:
                robot.step(eight.force[step_count[0] % len(eight)], p.control_period)

        step_count[0] = 0
        res['plant_step_us'][key] = stats(timed(exact_step, min(args.n // 2, len(eight) - 300),
                                                warmup=200))
        res['plant_step_us'][key]['elements'] = [exact.plant.n1, exact.plant.n2]
        res['plant_step_us'][key]['integration_step_s'] = exact.plant.step
        res['plant_step_us'][key]['jacobian_updates_per_period'] = \
            exact.plant.jacobian_updates / step_count[0]
        exact.close()
    sim = FixedStepIntegrator(plant)
    t0 = time.perf_counter()
    for k in range(10000):
        f = 0.5 * np.cos(0.003 * k)            # bounded motion around home
        sim.advance((f, -f), p.control_period)
    res['plant_realtime_factor_10s'] = 10.0 / (time.perf_counter() - t0)
    gains = design_gains(reduced, load_controller_config())
    traj = stable_inversion(reduced, make_path('eight', reduced.tip_position(qr),
                                              sample_rate=p.control_rate))
    k = len(traj) // 2
    ref = Reference(q=traj.q_i[k], qd=traj.qd_i[k], qdd=traj.qdd_i[k], force_ff=traj.force[k])
    meas_q, meas_qd = traj.q_i[k] + 1e-4, traj.qd_i[k]
    res['controller_step_us'] = {
        name: stats(timed(ControlLaw(name, reduced, gains, p.force_limit).compute, args.n,
                          meas_q, meas_qd, ref)) for name in LAWS}
    # the observer: one period (predict + update) on readings of the robot following the eight
    # (ffrf plant, feedforward forces), after its tare at rest; every call a new reading
    from lambda_control.estimation import make_observer
    from lambda_hardware.driver import SimulatedRobot
    robot, observer = SimulatedRobot(p), make_observer(reduced)
    robot.reset(traj.q_i[0, :2])
    observer.reset(traj.q_i[0, :2])
    while not observer.ready:
        observer.step(robot.measure(), (0.0, 0.0))
        robot.step((0.0, 0.0), p.control_period)
    readings = []
    for force in traj.force:
        robot.step(force, p.control_period)
        readings.append((robot.measure(), tuple(force)))
    replay = iter(readings)

    def observer_step():
        observer.step(*next(replay))

    res['observer_step_us'] = stats(timed(observer_step, len(readings) - 100, warmup=100))
    res['observer_step_us']['healthy'] = observer.healthy
    res['feedforward_solve_s'] = {}
    res['feedforward_load_ms'] = {}
    with tempfile.TemporaryDirectory() as cache:
        for name in ('line', 'eight'):
            path = make_path(name, reduced.tip_position(qr), sample_rate=p.control_rate)
            t0 = time.perf_counter()
            compute_feedforward(reduced, path, cache_dir=cache)
            res['feedforward_solve_s'][name] = time.perf_counter() - t0
            loads = timed(compute_feedforward, 20, reduced, path, cache_dir=cache, warmup=2)
            res['feedforward_load_ms'][name] = {k: v / 1e3 if k != 'n' else v
                                               for k, v in stats(loads).items()}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'numeric.json').write_text(json.dumps(res, indent=1) + '\n')
    print(f"machine: {res['machine']}")
    for key in ('plant_rhs_us', 'reduced_model_us', 'plant_step_us'):
        print(f'{key:<28} p50 {res[key]["p50"]:8.1f} us   p99 {res[key]["p99"]:8.1f} us')
    for key in ('exact', 'exact_eight'):
        s = res['plant_step_us'][key]
        print(f'{f"plant_step_us ({key})":<28} p50 {s["p50"]:8.1f} us   p99 {s["p99"]:8.1f} us')
    print(f"{'plant real-time factor':<28} {res['plant_realtime_factor_10s']:.2f}x "
          '(10 s simulated)')
    s = res['observer_step_us']
    print(f'{"observer_step_us (ekf)":<28} p50 {s["p50"]:8.1f} us   p99 {s["p99"]:8.1f} us')
    for law, s in res['controller_step_us'].items():
        print(f'controller step {law:<12} p50 {s["p50"]:8.1f} us   p99 {s["p99"]:8.1f} us')
    for name in ('line', 'eight'):
        print(f'feedforward {name:<6} solve {res["feedforward_solve_s"][name]:.3f} s   '
              f'cached load p50 {res["feedforward_load_ms"][name]["p50"]:.2f} ms')
    print(f'wrote {args.out / "numeric.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
