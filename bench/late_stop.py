#!/usr/bin/env python3
"""Late-stop windows: how many sampling instants the bare in-process loop misses per window.

Runs ``ControlLoop`` in real time (no ROS, late stop off) on the line, repeated for --duration
s, on each plant and beside each load, and prints the share of instants without a fresh
command: overall, and the largest and p99 over every sliding window of 0.2, 1 and 2 s. The
figures that robot.yaml's ``control.late_stop`` is chosen between: the largest share a loop
that keeps up shows under load, and the share of one that cannot keep the period. Loads: none;
spawn (a Python process importing numpy and rclpy every 0.5 s, as the ros2 verbs and the test
stack's processes do); hog (a busy process). No assertions: shared VMs are noisy.
"""
from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys
import threading
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from numeric import machine  # noqa: E402

LOADS = {'none': None,
         'spawn': ([sys.executable, '-c', 'import numpy, rclpy'], 0.5),
         'hog': ([sys.executable, '-c', 'while True: pass'], None)}


def run(plant: str, load: str, duration: float, priority: int) -> tuple[np.ndarray, float]:
    """(per sampling instant after the tare: 1 missed (no fresh command), 0 met; the period s)."""
    from lambda_control import assembly
    from lambda_control.control_loop import ControlLoop, trajectory_chunks
    from lambda_control.inversion import compute_feedforward
    from lambda_control.paths import make_path
    from lambda_hardware.driver import simulated_robot
    from lambda_hardware.supervisor import WATCHDOG_RAMP_TIME, WATCHDOG_TIMEOUT, CommandSupervisor
    built = assembly.build(law='r-nlc')
    params, reduced = built.params, built.reduced
    traj = compute_feedforward(reduced, make_path('line', reduced.tip_position(
        reduced.home()[0]), sample_rate=params.control_rate))
    flags: list[int] = []

    class Counting(ControlLoop):
        def _count_instants(self, missed, instants):
            flags.extend([1] * missed + [0] * (instants - missed))
            super()._count_instants(missed, instants)
    loop = built.control_loop(simulated_robot(params, plant),
                              CommandSupervisor.for_robot(params, WATCHDOG_TIMEOUT,
                                                          WATCHDOG_RAMP_TIME),
                              clock_mode='realtime', outbox_size=5000, priority=priority,
                              late_stop=None)
    loop.__class__ = Counting
    done = threading.Event()

    def drain():                                        # the publisher's part: empty the outbox
        while not done.is_set():
            loop.take_records(0.1)
    threading.Thread(target=drain, daemon=True).start()
    command, every = LOADS[load] or (None, None)
    hog = subprocess.Popen(command) if command and every is None else None

    def spawn():
        while not done.is_set():
            subprocess.run(command, check=False)
            time.sleep(every)
    if command and every is not None:
        threading.Thread(target=spawn, daemon=True).start()
    loop.start()
    time.sleep(0.5)                                     # the observer's tare
    start_flag = len(flags)
    end = time.monotonic() + duration
    try:
        while time.monotonic() < end and loop.running:
            start = loop.time_base + loop.ticks * loop.period + 0.3
            for chunk in trajectory_chunks('late', start, traj):
                loop.post_reference(chunk)
            while time.time() < start + traj.t[-1] + 0.2:
                time.sleep(0.2)
    finally:
        done.set()
        loop.stop()
        if hog is not None:
            hog.kill()
    return np.array(flags[start_flag:], dtype=float), loop.period


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--plants', nargs='+', default=['ffrf', 'exact'])
    parser.add_argument('--loads', nargs='+', default=list(LOADS), choices=list(LOADS))
    parser.add_argument('--duration', type=float, default=20.0, help='s per run')
    parser.add_argument('--priority', type=int, default=0,
                        help='SCHED_FIFO priority of the loop thread (0: normal scheduling)')
    args = parser.parse_args(argv)
    info = machine()
    print(f"{info['cpu']}, {info['cores']} cores; loop priority {args.priority}", flush=True)
    for plant in args.plants:
        for load in args.loads:
            f, period = run(plant, load, args.duration, args.priority)
            line = [f'[{plant} plant, load {load}] {f.size} instants, '
                    f'{100 * f.mean():.1f} % missed; per window: largest (p99)']
            for seconds in (0.2, 1.0, 2.0):
                w = int(round(seconds / period))
                if f.size >= w:
                    c = np.convolve(f, np.ones(w), 'valid') / w
                    line.append(f'{seconds:g} s {100 * c.max():.1f} % '
                                f'({100 * np.percentile(c, 99):.1f} %)')
            print(' '.join(line[:1]) + ' ' + ', '.join(line[1:]), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
