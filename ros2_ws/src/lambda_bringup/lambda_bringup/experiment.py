"""`ros2 run lambda_bringup experiment`: one whole run, the launch file of this stack.

Starts simulator, controller, trajectory and recorder as separate processes (`ros2 run`, one
parameter file; with --composed simulator and controller share one process and one executor),
waits until they are connected, sends the follow-path goal (--repeat times), waits for the
results, stops everything cleanly (also on Ctrl-C or when a child dies), then computes the
metrics and loop statistics from the recording, adds the CPU use of every process while the
goals ran, and writes <name>.metrics.json and plots next to the MCAP.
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

    def cpu_seconds(self) -> dict[str, float]:
        """CPU time (user + system, s) of each child's process group, from /proc."""
        groups = {p.pid: name for name, p in self.children.items()}
        out = {name: 0.0 for name in self.children}
        tick = os.sysconf('SC_CLK_TCK')
        for entry in os.listdir('/proc'):
            if not entry.isdigit():
                continue
            try:
                with open(f'/proc/{entry}/stat') as f:
                    fields = f.read().rsplit(')', 1)[1].split()
            except OSError:
                continue
            name = groups.get(int(fields[2]))         # process group id
            if name:
                out[name] += (int(fields[11]) + int(fields[12])) / tick   # utime + stime
        return out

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
             recorder_needed: bool = True, repeat: int = 1) -> dict:
    """Wait for the graph, send the goal ``repeat`` times (each after the previous result),
    return the last result as a dict with 'all' (every result) and 'cpu_percent' (per process,
    while the goals ran; 100 = one core). Raises RuntimeError on failure."""
    import rclpy
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor

    from lambda_interfaces import FOLLOW_PATH_ACTION, STATE_MONITOR_TOPIC, STATE_TOPIC, slow_qos
    from lambda_interfaces.node_tools import end_ros
    from lambda_msgs.action import FollowPath
    from lambda_msgs.msg import RobotState

    rclpy.init(args=[])
    node = rclpy.create_node('experiment')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = threading.Event()
    # rclpy's action client registers a request's future after sending it: a response taken by
    # a concurrently spinning executor before that is dropped and the future never completes
    # (ros2/rclpy#1123). Requests are therefore sent only while the executor does not spin.
    spin_lock = threading.Lock()

    def spin():
        while not stop.is_set():
            with spin_lock:
                executor.spin_once(timeout_sec=0.05)

    robot_time = [None]         # stamp of the newest monitored state (s): sim time per wall time
    node.create_subscription(RobotState, STATE_MONITOR_TOPIC, lambda m: robot_time.__setitem__(
        0, m.header.stamp.sec + m.header.stamp.nanosec * 1e-9), slow_qos())
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    client = ActionClient(node, FollowPath, FOLLOW_PATH_ACTION)
    try:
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
        cpu0, wall0, robot0 = procs.cpu_seconds(), time.monotonic(), robot_time[0]
        results = []
        for run in range(repeat):
            print(f'experiment: connected; sending goal {path} ({controller_law})'
                  + (f', run {run + 1} of {repeat}' if repeat > 1 else ''), flush=True)
            with spin_lock:
                goal_future = client.send_goal_async(
                    FollowPath.Goal(path_name=path), feedback_callback=(
                        lambda fb: print(f'  progress {fb.feedback.progress * 100:5.1f} %  tip '
                                         f'error {fb.feedback.tracking_error_mm:8.4f} mm',
                                         flush=True)))
            handle = _wait(goal_future, 60, procs)
            if not handle.accepted:
                raise RuntimeError('goal rejected by the trajectory node')
            with spin_lock:
                result_future = handle.get_result_async()
            result = _wait(result_future, timeout, procs).result
            results.append({k: getattr(result, k) for k in (
                'success', 'message', 'rms_error_mm', 'max_error_mm', 'max_oscillation_mm',
                'residual_vibration_mm', 'peak_force_n', 'saturated_s')})
        cpu1, wall = procs.cpu_seconds(), time.monotonic() - wall0
        robot_s = robot_time[0] - robot0 if robot0 is not None else None
        return dict(results[-1], all=results, goals_wall_s=wall, goals_robot_s=robot_s,
                    realtime_factor=robot_s / wall if robot_s else None,
                    cpu_percent={n: 100.0 * (cpu1[n] - cpu0[n]) / wall for n in cpu1})
    finally:
        stop.set()
        thread.join(2)
        client.destroy()        # destroy_node leaves action clients (and the participant) alive
        node.destroy_node()
        end_ros()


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
    parser.add_argument('--repeat', type=int, default=1,
                        help='send the goal this many times (the path must end where it starts, '
                             'as the eight does; the trajectory node refuses a goal whose path '
                             'starts away from the tip)')
    parser.add_argument('--composed', action='store_true',
                        help='simulator and controller in one process sharing one executor')
    args = parser.parse_args(argv)
    params = args.params or default_params_file()
    if not params.exists():
        print(f'experiment: parameter file {params} not found', file=sys.stderr)
        return 2
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    record = args.record or pathlib.Path('results/runs') / f'{args.path}_{args.controller}_{stamp}.mcap'
    record = record.resolve()
    record.parent.mkdir(parents=True, exist_ok=True)
    for stale in (record, record.with_name(record.name + '.tmp')):
        stale.unlink(missing_ok=True)       # never analyse the file of an earlier run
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
        # lockstep: the stream pauses whenever a process is slow (the simulator waits for the
        # command), so the controller's wall-clock stale-state deadline must be much longer
        sim_args = [f"clock_mode:={'lockstep' if args.lockstep else 'realtime'}"]
        ctl_args = [f'control_law:={args.controller}'] + \
            (['state_timeout:=1.0'] if args.lockstep else [])
        if args.composed:       # one process: parameters addressed to their node by name
            # the simulator makes the clock: sim time is for the controller only
            procs.start('simulator+controller', 'lambda_bringup', 'composed', common + [
                a for v in sim_time[1::2] for a in ('-p', f'controller:{v}')] + [
                a for v in sim_args for a in ('-p', f'simulator:{v}')] + [
                a for v in ctl_args for a in ('-p', f'controller:{v}')])
        else:
            procs.start('simulator', 'lambda_robot_sim', 'simulator',
                        common + [a for v in sim_args for a in ('-p', v)])
            procs.start('controller', 'lambda_controller', 'controller',
                        common + sim_time + [a for v in ctl_args for a in ('-p', v)])
        # on simulated time the trajectory node runs its action server on the
        # SingleThreadedExecutor: with the EventsExecutor, 2 of 4 composed lockstep runs in the
        # full test suite never answered the goal request (cause not found; never seen in
        # real time). The MultiThreadedExecutor took 44 % of a core here, this one 18 %
        procs.start('trajectory', 'lambda_controller', 'trajectory', common + sim_time + (
            ['-p', 'executor:=single'] if args.lockstep else []))
        signal.signal(signal.SIGINT, previous)
        result = run_goal(args.path, args.controller, args.timeout, procs,
                          repeat=max(1, args.repeat))
    except KeyboardInterrupt:
        error = 'interrupted'
    except RuntimeError as exc:
        error = str(exc)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        codes = procs.stop([n for n in reversed(procs.children) if n != 'recorder'])
        codes.update(procs.stop(['recorder']))
        signal.signal(signal.SIGINT, previous)
    print(f'experiment: stopped all nodes (exit codes {codes}); logs in {log_dir}')
    if error or interrupted:
        print(f'experiment failed: {error or "interrupted"}', file=sys.stderr)
        return 1
    if not record.exists() or codes.get('recorder') != 0:
        print(f'experiment: the recorder did not finish the file (exit code '
              f"{codes.get('recorder')}); what it flushed is in "
              f"{record.with_name(record.name + '.tmp')}", file=sys.stderr)
        return 1
    from .analysis import analyse_recording
    report = analyse_recording(record, args.path, args.controller)
    report['cpu_percent'] = result.pop('cpu_percent') if result else {}
    report['action_result'] = result
    report['lockstep'] = args.lockstep
    report['deployment'] = 'composed' if args.composed else 'separate'

    metrics_file = record.with_suffix('.metrics.json')
    metrics_file.write_text(json.dumps(report, indent=1) + '\n')
    print(json.dumps({k: report[k] for k in report if k not in ('topics',)}, indent=1))
    print(f'experiment: recording {record}\n            metrics {metrics_file}\n'
          f'            plots {", ".join(report.get("plots", []))}')
    return 0 if result and result['success'] else 1


if __name__ == '__main__':
    sys.exit(main())
