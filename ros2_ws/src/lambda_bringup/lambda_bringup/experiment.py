"""`ros2 run lambda_bringup experiment`: one whole run, the launch file of this stack.

Starts simulator, controller, trajectory and recorder as separate processes (`ros2 run`, one
parameter file), waits until they are connected, sends the follow-path goal, waits for the
result, stops everything cleanly (also on Ctrl-C or when a child dies), then computes the
metrics from the recording and writes <name>.metrics.json and plots next to the MCAP.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

DEFAULT_PARAMS = pathlib.Path(__file__).resolve().parent.parent / 'config' / 'lambda.yaml'


def default_params_file() -> pathlib.Path:
    try:
        from ament_index_python.packages import get_package_share_directory
        return pathlib.Path(get_package_share_directory('lambda_bringup')) / 'config' / \
            'lambda.yaml'
    except (LookupError, ValueError):
        return DEFAULT_PARAMS


class Processes:
    """Child processes in their own process groups; stopped with SIGINT, then harder."""

    def __init__(self, log_dir: pathlib.Path):
        self.log_dir = log_dir
        self.children: dict[str, subprocess.Popen] = {}

    def start(self, name: str, package: str, executable: str, ros_args: list[str]):
        log = open(self.log_dir / f'{name}.log', 'wb')    # noqa: SIM115 - closed by the child
        cmd = ['ros2', 'run', package, executable, '--ros-args', *ros_args]
        self.children[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                               start_new_session=True)
        log.close()

    def dead(self) -> list[str]:
        return [f'{n} (exit code {p.returncode})' for n, p in self.children.items()
                if p.poll() is not None]

    def stop(self, names=None, timeout: float = 10.0) -> dict:
        codes = {}
        for name in (names or list(self.children)):
            proc = self.children[name]
            for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0),
                              (signal.SIGKILL, 3.0)):
                if proc.poll() is not None:
                    break
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    proc.wait(wait)
                except subprocess.TimeoutExpired:
                    continue
            codes[name] = proc.poll()
        return codes


def run_goal(path: str, controller_law: str, timeout: float, procs: Processes,
             recorder_needed: bool = True) -> dict:
    """Wait for the graph, send the goal, return the result as a dict (raises on failure)."""
    import rclpy
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor

    from lambda_interfaces import FOLLOW_PATH_ACTION, STATE_MONITOR_TOPIC, STATE_TOPIC
    from lambda_msgs.action import FollowPath

    rclpy.init(args=[])
    node = rclpy.create_node('experiment')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        client = ActionClient(node, FollowPath, FOLLOW_PATH_ACTION)
        end = time.monotonic() + 60
        needed = 2 if recorder_needed else 1      # controller (+ recorder)
        while time.monotonic() < end:
            if procs.dead():
                raise RuntimeError('a node died during start-up: ' + ', '.join(procs.dead()))
            if (node.count_publishers(STATE_TOPIC) >= 1
                    and node.count_subscribers(STATE_TOPIC) >= needed
                    and node.count_subscribers(STATE_MONITOR_TOPIC) >= 1   # trajectory
                    and client.server_is_ready()):
                break
            time.sleep(0.1)
        else:
            raise RuntimeError('nodes did not connect within 60 s')
        time.sleep(1.0)     # let the recorder subscribe to every topic
        print(f'experiment: connected; sending goal {path} ({controller_law})', flush=True)
        goal_future = client.send_goal_async(FollowPath.Goal(path_name=path), feedback_callback=(
            lambda fb: print(f'  progress {fb.feedback.progress * 100:5.1f} %  tip error '
                             f'{fb.feedback.tracking_error_mm:8.4f} mm', flush=True)))
        handle = _wait(goal_future, 60, procs)
        if not handle.accepted:
            raise RuntimeError('goal rejected by the trajectory node')
        result = _wait(handle.get_result_async(), timeout, procs).result
        return {k: getattr(result, k) for k in ('success', 'message', 'rms_error_mm',
                                               'max_error_mm', 'max_oscillation_mm',
                                               'residual_vibration_mm', 'peak_force_n',
                                               'saturated_s')}
    finally:
        stop.set()
        thread.join(2)
        node.destroy_node()
        rclpy.try_shutdown()


def _wait(future, timeout, procs):
    end = time.monotonic() + timeout
    while not future.done():
        if procs.dead():
            raise RuntimeError('a node died: ' + ', '.join(procs.dead()))
        if time.monotonic() > end:
            raise RuntimeError(f'no answer within {timeout} s')
        time.sleep(0.05)
    return future.result()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='experiment', description=__doc__.splitlines()[0])
    parser.add_argument('--path', default='eight', help='path name (line, eight)')
    parser.add_argument('--controller', default='r-nlc',
                        help='control law: r-nlc, r-nlc-lqr, nlc, pd')
    parser.add_argument('--record', type=pathlib.Path, help='MCAP output path')
    parser.add_argument('--lockstep', action='store_true', help='simulation time, lockstep')
    parser.add_argument('--params', type=pathlib.Path, default=None, help='parameter file')
    parser.add_argument('--timeout', type=float, default=300.0, help='s to wait for the result')
    args = parser.parse_args(argv)
    params = args.params or default_params_file()
    if not params.exists():
        print(f'experiment: parameter file {params} not found', file=sys.stderr)
        return 2
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    record = args.record or pathlib.Path('results/runs') / f'{args.path}_{args.controller}_{stamp}.mcap'
    record = record.resolve()
    record.parent.mkdir(parents=True, exist_ok=True)
    log_dir = record.with_suffix('.logs')
    log_dir.mkdir(parents=True, exist_ok=True)
    common = ['--params-file', str(params)]
    sim_time = ['-p', 'use_sim_time:=true'] if args.lockstep else []
    procs = Processes(log_dir)
    interrupted = []
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.append(True))
    result, error = None, ''
    try:
        procs.start('recorder', 'lambda_bringup', 'record',
                    common + ['-r', '__node:=recorder', '-p', f'output:={record}'] + sim_time)
        procs.start('simulator', 'lambda_robot_sim', 'simulator', common + [
            '-p', f"clock_mode:={'lockstep' if args.lockstep else 'realtime'}"])
        # lockstep: the stream pauses whenever a process is slow (the simulator waits for the
        # command), so the controller's wall-clock stale-state deadline must be much longer
        lockstep_ctl = ['-p', 'state_timeout:=1.0'] if args.lockstep else []
        procs.start('controller', 'lambda_controller', 'controller',
                    common + ['-p', f'control_law:={args.controller}'] + sim_time + lockstep_ctl)
        procs.start('trajectory', 'lambda_controller', 'trajectory', common + sim_time)
        signal.signal(signal.SIGINT, previous)
        result = run_goal(args.path, args.controller, args.timeout, procs)
    except KeyboardInterrupt:
        error = 'interrupted'
    except RuntimeError as exc:
        error = str(exc)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        codes = procs.stop(['trajectory', 'controller', 'simulator'])
        codes.update(procs.stop(['recorder']))
        signal.signal(signal.SIGINT, previous)
    print(f'experiment: stopped all nodes (exit codes {codes}); logs in {log_dir}')
    if error or interrupted:
        print(f'experiment failed: {error or "interrupted"}', file=sys.stderr)
        return 1
    if not record.exists():
        print(f'experiment: no recording at {record}', file=sys.stderr)
        return 1
    from .analysis import analyse_recording
    report = analyse_recording(record, args.path, args.controller)
    report['action_result'] = result
    report['lockstep'] = args.lockstep
    metrics_file = record.with_suffix('.metrics.json')
    metrics_file.write_text(json.dumps(report, indent=1) + '\n')
    print(json.dumps({k: report[k] for k in report if k not in ('topics',)}, indent=1))
    print(f'experiment: recording {record}\n            metrics {metrics_file}\n'
          f'            plots {", ".join(report.get("plots", []))}')
    return 0 if result and result['success'] else 1


if __name__ == '__main__':
    sys.exit(main())
