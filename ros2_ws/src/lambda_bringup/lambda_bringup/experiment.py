"""`ros2 run lambda_bringup experiment`: one whole run, the launch file of this stack.

Starts the robot's control loop, the trajectory node and the recorder as processes (`ros2 run`,
one parameter file). Deployments: ``loop`` (default; robot, observer and law in one real-time
thread of one process, lambda_control_loop), ``separate`` (simulator and controller as two
processes over topics, what a networked robot needs) or ``composed`` (those two nodes in one
process sharing one executor),
brings the managed nodes up through their lifecycle services (configure each, then activate the
robot before the controller; a node that fails to configure is reported with its reason),
waits until they are connected, sends the follow-path goal (--repeat times, up to a failed
one), waits for the results, stops everything cleanly (also on Ctrl-C or when a child dies),
then computes the metrics and loop statistics from the recording, adds the CPU use of every
process while the goals ran, and writes <name>.metrics.json and plots next to the MCAP.

Exit codes: 0 the goals succeeded and the recording is whole; 1 a goal or the run failed (the
reason on stderr); 2 bad arguments; 3 the goals succeeded but the recording lost data (robot
states, reference samples or loop periods: the summary's WARNING says which).
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import pathlib
import signal
import sys
import threading
import time

from .deployments import DEFAULT_DEPLOYMENT, DEPLOYMENTS, EXECUTABLES
from .processes import NodeProcesses

RECORDER_DRAIN_TIME = 20.0    # s: the most the recorder, stopped last, takes for its backlog
RECORDER_NODE = 'recorder'
EXIT_DATA_LOST = 3            # the goals succeeded, the recording lost data
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def default_params_file() -> pathlib.Path:
    """The package's parameter file, config/lambda.yaml (installed, else the source tree's)."""
    from lambda_dynamics.config import config_file
    return config_file('lambda_bringup', 'lambda.yaml')


class GoalClient:
    """The runner's own node: the follow-path action client and the robot's clock (from the
    decimated state), spun in a background thread."""

    def __init__(self):
        import rclpy
        from rclpy.action import ActionClient
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        from lambda_common.stamps import to_seconds
        from lambda_common.topics import FOLLOW_PATH_ACTION, GROUND_TRUTH_MONITOR_TOPIC, slow_qos
        from lambda_msgs.action import FollowPath
        from lambda_msgs.msg import RobotState

        # no rclpy signal handler: Ctrl-C is the runner's (a KeyboardInterrupt in the main
        # thread, which stops the run), not a shutdown of the context under the spin thread
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('experiment')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.robot_time = None    # stamp of the newest monitored state (s)
        self.node.create_subscription(
            RobotState, GROUND_TRUTH_MONITOR_TOPIC,
            lambda m: setattr(self, 'robot_time', to_seconds(m.header.stamp)), slow_qos())
        self.client = ActionClient(self.node, FollowPath, FOLLOW_PATH_ACTION)
        self.goal_type = FollowPath.Goal
        self._stop = threading.Event()
        # rclpy's action client registers a request's future after sending it: a response taken
        # by a concurrently spinning executor before that is dropped and the future never
        # completes (ros2/rclpy#1123). Requests are therefore sent only while it does not spin.
        self.spin_lock = threading.Lock()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set():
            with self.spin_lock:
                self.executor.spin_once(timeout_sec=0.05)

    def bring_up(self, procs: NodeProcesses, deployment: str, timeout: float = 60.0) -> None:
        """Configure every managed node of ``deployment``, then activate them in order;
        RuntimeError naming the node and its reason if one fails or dies."""
        from lambda_common.lifecycle import LifecycleClient, LifecycleError
        lifecycle = LifecycleClient(self.node)

        def alive():
            _raise_if_dead(procs, 'during start-up')
        try:
            for transition in ('configure', 'activate'):
                for name, process in DEPLOYMENTS[deployment].managed:
                    try:
                        ok = lifecycle.change(name, transition, timeout, check=alive)
                    except LifecycleError as error:
                        raise RuntimeError(str(error)) from None
                    if not ok:
                        raise RuntimeError(f'{name} failed to {transition}: '
                                           f'{transition_error(procs.log(process), name)}')
        finally:
            lifecycle.destroy()

    def wait_for_graph(self, procs: NodeProcesses, estimator: str = 'ekf',
                       timeout: float = 60.0, deployment: str = DEFAULT_DEPLOYMENT) -> None:
        """Until the robot publishes (this client has its monitored state: the goals' robot time
        starts from it), the controller and the trajectory node listen, the recorder has a reader
        on every recorded loop topic that has a publisher, and the action server answers;
        RuntimeError if a node dies or time runs out. (The trajectory node itself streams a goal
        only once the recorder's reference reader matched it: recorder_nodes.)"""
        from lambda_common.topics import (
            COMMAND_TOPIC,
            CONTROLLER_STATUS_TOPIC,
            ESTIMATE_TOPIC,
            GROUND_TRUTH_MONITOR_TOPIC,
            GROUND_TRUTH_TOPIC,
            LOOP_STATISTICS_TOPIC,
            REFERENCE_TOPIC,
            SENSOR_TOPIC,
        )
        node = self.node
        over_topics = DEPLOYMENTS[deployment].controller_over_topics
        loop_input = SENSOR_TOPIC if estimator == 'ekf' or not over_topics \
            else GROUND_TRUTH_TOPIC
        recorded = (SENSOR_TOPIC, GROUND_TRUTH_TOPIC, COMMAND_TOPIC, ESTIMATE_TOPIC,
                    REFERENCE_TOPIC, CONTROLLER_STATUS_TOPIC, LOOP_STATISTICS_TOPIC)

        def recorder_reads(topic) -> bool:
            return not node.count_publishers(topic) or any(
                i.node_name == RECORDER_NODE
                for i in node.get_subscriptions_info_by_topic(topic))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            _raise_if_dead(procs, 'during start-up')
            if (node.count_publishers(loop_input) >= 1 and self.robot_time is not None
                    and (not over_topics or any(      # the controller's reader
                        i.node_name != RECORDER_NODE
                        for i in node.get_subscriptions_info_by_topic(loop_input)))
                    and node.count_subscribers(GROUND_TRUTH_MONITOR_TOPIC) >= 1   # trajectory
                    and node.count_subscribers(REFERENCE_TOPIC) >= 1      # the controller
                    and all(recorder_reads(t) for t in recorded)
                    and self.client.server_is_ready()):
                return
            time.sleep(0.1)
        missing = [t for t in recorded if not recorder_reads(t)]
        raise RuntimeError(f'nodes did not connect within {timeout:.0f} s'
                           + ('' if self.robot_time is not None else
                              f' (no robot state on {GROUND_TRUTH_MONITOR_TOPIC})')
                           + (f" (the recorder does not read {', '.join(missing)})"
                              if missing else ''))

    def follow(self, path: str, timeout: float, procs: NodeProcesses, feedback=None) -> dict:
        """Send one goal and wait for its result: {field: value} of FollowPath's result."""
        with self.spin_lock:
            goal_future = self.client.send_goal_async(self.goal_type(path_name=path),
                                                      feedback_callback=feedback)
        handle = _wait(goal_future, 60, procs)
        if not handle.accepted:
            raise RuntimeError('goal rejected by the trajectory node')
        with self.spin_lock:
            result_future = handle.get_result_async()
        result = _wait(result_future, timeout, procs).result
        return {k: getattr(result, k) for k in result.get_fields_and_field_types()}

    def close(self) -> None:
        from lambda_common.process import end_ros
        self._stop.set()
        self._thread.join(2)
        self.client.destroy()    # destroy_node leaves action clients (and the participant) alive
        self.node.destroy_node()
        end_ros()


def run_goal(path: str, controller_law: str, timeout: float, procs: NodeProcesses,
             repeat: int = 1, estimator: str = 'ekf',
             deployment: str = DEFAULT_DEPLOYMENT) -> dict:
    """Wait for the graph, send the goal ``repeat`` times (each after the previous result;
    none after a failed one), return the last result as a dict with 'all' (every result) and
    'cpu_percent' (per process, while the goals ran; 100 = one core). Raises RuntimeError on
    failure."""
    goals = GoalClient()
    try:
        goals.bring_up(procs, deployment)
        goals.wait_for_graph(procs, estimator, deployment=deployment)
        cpu0, wall0, robot0 = procs.cpu_seconds(), time.monotonic(), goals.robot_time
        from lambda_common.progress import Progress
        results = []
        for run in range(repeat):
            print(f'experiment: connected; sending goal {path} ({controller_law}, {estimator})'
                  + (f', run {run + 1} of {repeat}' if repeat > 1 else ''), flush=True)
            bar = Progress(100, f'{path} {controller_law}', unit='%')

            def progress(fb, bar=bar):
                bar.update(100 * fb.feedback.progress,
                           tip_error=f'{fb.feedback.tracking_error_mm:.3f} mm')
            try:
                results.append(goals.follow(path, timeout, procs, progress))
            finally:
                bar.close()
            if not results[-1].get('success'):
                break           # a later goal would hide the failure (and start elsewhere)
        cpu1, wall = procs.cpu_seconds(), time.monotonic() - wall0
        robot_s = goals.robot_time - robot0 if robot0 is not None else None
        return dict(results[-1], all=results, goals_wall_s=wall, goals_robot_s=robot_s,
                    realtime_factor=robot_s / wall if robot_s else None,
                    cpu_percent={n: 100.0 * (cpu1[n] - cpu0[n]) / wall for n in cpu1})
    finally:
        goals.close()


def transition_error(log: str, name: str) -> str:
    """The reason a managed node logged for its failed transition (the last one), or a
    pointer to its log."""
    import re
    found = re.findall(rf'\[{re.escape(name)}\]: configure failed: (.*)', log)
    return found[-1] if found else 'no reason in its log'


def _raise_if_dead(procs: NodeProcesses, when: str) -> None:
    dead = procs.dead()
    if dead:
        name = dead[0].split(' ')[0]
        raise RuntimeError(f'a node died {when}: {", ".join(dead)}; last lines of its log:\n'
                           + procs.log_tail(name))


def _wait(future, timeout, procs):
    end = time.monotonic() + timeout
    while not future.done():
        _raise_if_dead(procs, 'while the goal ran')
        if time.monotonic() > end:
            raise RuntimeError(f'no answer within {timeout} s')
        time.sleep(0.05)
    return future.result()


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog='experiment', description=__doc__.splitlines()[0],
        epilog=__doc__[__doc__.index('Exit codes:'):].strip())
    parser.add_argument('--path', default='eight', help='path name (line, eight)')
    parser.add_argument('--controller', default='r-nlc',
                        help='control law: r-nlc, r-nlc-lqr, nlc, nlc-lqr, pd, ff')
    parser.add_argument('--estimator', default='ekf',
                        help='state estimator: ekf (the observer on the sensors) or oracle (the '
                             'true state: a research comparison)')
    parser.add_argument('--record', type=pathlib.Path, help='MCAP output path')
    parser.add_argument('--lockstep', action='store_true', help='simulation time, lockstep')
    parser.add_argument('--params', type=pathlib.Path, default=None, help='parameter file')
    parser.add_argument('--timeout', type=float, default=300.0, help='s to wait for the result')
    parser.add_argument('--repeat', type=int, default=1,
                        help='send the goal this many times (the path must end where it starts, '
                             'as the eight does; the trajectory node refuses a goal whose path '
                             'starts away from the tip)')
    parser.add_argument('--deployment', default=None,
                        help='loop (default: robot, observer and law in one real-time thread), '
                             'separate (simulator and controller processes over topics) or '
                             'composed (those two in one process, one executor)')
    parser.add_argument('--composed', action='store_true',
                        help='the same as --deployment composed')
    parser.add_argument('--live', action='store_true',
                        help='also serve every topic to Foxglove (live_view, ws://localhost:8765)')
    return parser.parse_args(argv)


def node_parameters(path: pathlib.Path) -> dict:
    """{node: {parameter: value}} of a ROS parameter file (``node: {ros__parameters: {...}}``);
    ConfigError (a ValueError) naming the file and the key when it is no such file."""
    from typing import Annotated, Any

    from pydantic import ConfigDict, Field, RootModel

    from lambda_dynamics.config import Model, load

    class NodeSection(Model):
        model_config = ConfigDict(extra='ignore')
        ros__parameters: dict[str, Any]

    class ParameterFile(RootModel):
        model_config = ConfigDict(strict=True)
        root: Annotated[dict[str, NodeSection], Field(min_length=1)]

    data, _ = load(ParameterFile, path)
    return {node: section['ros__parameters'] for node, section in data.items()}


def validate(args, parser_error) -> None:
    """Refuse a malformed parameter file and unknown path or controller names before anything
    starts (paths: those of the trajectory node's paths file, the package's by default)."""
    from lambda_control.control_laws import LAWS
    from lambda_control.estimation import ESTIMATORS
    from lambda_control.paths import PathError, load_path_config
    paths_file = None
    if args.params is not None:
        try:
            paths_file = node_parameters(args.params).get('trajectory', {}).get('paths_file')
        except ValueError as error:
            parser_error(str(error))
    try:
        known = sorted(load_path_config(paths_file or None)['paths'])
    except PathError as error:
        parser_error(str(error))
    if args.path not in known:
        parser_error(f"unknown path '{args.path}' (known: {', '.join(known)})")
    if args.controller not in LAWS:
        parser_error(f"unknown controller '{args.controller}' (known: {', '.join(LAWS)})")
    if args.estimator not in ESTIMATORS:
        parser_error(f"unknown estimator '{args.estimator}' (known: {', '.join(ESTIMATORS)})")
    if args.repeat < 1:
        parser_error('--repeat must be at least 1')
    if args.composed and args.deployment not in (None, 'composed'):
        parser_error(f'--composed contradicts --deployment {args.deployment}')
    args.deployment = 'composed' if args.composed else (args.deployment or DEFAULT_DEPLOYMENT)
    if args.deployment not in DEPLOYMENTS:
        parser_error(f"unknown deployment '{args.deployment}' (known: "
                     f"{', '.join(DEPLOYMENTS)})")


def prepare_output(record: pathlib.Path | None, args) -> pathlib.Path:
    """The recording's path (made absolute, earlier files of the same name removed) and its
    log folder."""
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    record = (record or pathlib.Path('results/runs')
              / f'{args.path}_{args.controller}_{stamp}.mcap').resolve()
    record.parent.mkdir(parents=True, exist_ok=True)
    for stale in (record, record.with_name(record.name + '.tmp')):
        stale.unlink(missing_ok=True)       # never analyse the file of an earlier run
    log_dir = record.with_suffix('.logs')
    log_dir.mkdir(parents=True, exist_ok=True)
    for old in log_dir.glob('*.log'):
        old.unlink()
    return record


def source_commit() -> str:
    """The commit of the checkout this package runs from ('+ uncommitted changes' when the
    tree differs from it), or 'unknown' outside a git checkout."""
    import subprocess
    here = pathlib.Path(__file__).resolve().parent
    try:
        commit = subprocess.run(['git', '-C', str(here), 'rev-parse', 'HEAD'], check=True,
                                capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(['git', '-C', str(here), 'status', '--porcelain'], check=True,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return commit + (' + uncommitted changes' if dirty else '')


def run_description(args, params: pathlib.Path, argv=None) -> dict[str, str]:
    """How a run is made, as string pairs for its recording (the recorder's run_description):
    the command line, the runner's arguments, the parameter file and its text, the commit and
    the versions of the numerical packages."""
    import importlib.metadata
    import shlex
    versions = {}
    for name in ('numpy', 'scipy', 'numba', 'exudyn', 'mcap', 'ros-jazzy-rclpy'):
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = 'not installed'
    return {
        'command_line': shlex.join(['ros2', 'run', 'lambda_bringup', 'experiment',
                                    *(sys.argv[1:] if argv is None else argv)]),
        'arguments': json.dumps({k: str(v) if isinstance(v, pathlib.Path) else v
                                 for k, v in sorted(vars(args).items())}),
        'parameter_file': str(params), 'parameter_file_text': params.read_text(),
        'commit': source_commit(), 'versions': json.dumps(versions),
        'started': datetime.datetime.now(datetime.UTC).isoformat(timespec='seconds'),
    }


def start_stack(procs: NodeProcesses, params: pathlib.Path, record: pathlib.Path, args) -> None:
    """Recorder (with the run's description), the control loop (or simulator and controller,
    separate or composed), trajectory node."""
    common = ['--params-file', str(params)]
    description = procs.log_dir / 'run_description.json'
    description.write_text(json.dumps(run_description(args, params), indent=1))
    sim_time = ['-p', 'use_sim_time:=true'] if args.lockstep else []
    # stopped after the other nodes, the recorder takes its whole backlog (a loaded machine
    # can leave it seconds behind) and ends as soon as it is idle
    procs.start('recorder', *EXECUTABLES['recorder'],
                common + ['-r', f'__node:={RECORDER_NODE}', '-p', f'output:={record}',
                          '-p', f'drain_time:={RECORDER_DRAIN_TIME}',
                          '-p', f'run_description:={description}'] + sim_time)
    # lockstep: the stream pauses whenever a process is slow (the simulator waits for the
    # command), so the controller's wall-clock stale-state deadline must be much longer
    sim_args = [f"clock_mode:={'lockstep' if args.lockstep else 'realtime'}"]
    ctl_args = [f'control_law:={args.controller}', f'estimator:={args.estimator}'] + \
        (['state_timeout:=1.0'] if args.lockstep else [])
    managed = ['autostart:=false']       # the runner drives their lifecycle (bring_up)
    if args.deployment == 'loop':
        procs.start('control_loop', *EXECUTABLES['control_loop'], common + [
            a for v in sim_args + managed + [f'control_law:={args.controller}',
                                             f'estimator:={args.estimator}'] for a in ('-p', v)])
    elif args.deployment == 'composed':   # one process: parameters addressed to their node
        # the simulator makes the clock: sim time is for the controller only
        procs.start('simulator+controller', *EXECUTABLES['simulator+controller'], common + [
            a for v in sim_time[1::2] for a in ('-p', f'controller:{v}')] + [
            a for v in sim_args + managed for a in ('-p', f'simulator:{v}')] + [
            a for v in ctl_args + managed for a in ('-p', f'controller:{v}')])
    else:
        procs.start('simulator', *EXECUTABLES['simulator'],
                    common + [a for v in sim_args + managed for a in ('-p', v)])
        procs.start('controller', *EXECUTABLES['controller'],
                    common + sim_time + [a for v in ctl_args + managed for a in ('-p', v)])
    # on simulated time the trajectory node runs its action server on the
    # SingleThreadedExecutor: with the EventsExecutor its action server left goal requests
    # unanswered in lockstep (cause not found; never in real time)
    procs.start('trajectory', *EXECUTABLES['trajectory'], common + sim_time + [
        '-p', f'recorder_nodes:=[{RECORDER_NODE}]'] + (
        ['-p', 'executor:=single'] if args.lockstep else []))
    if args.live:
        procs.start('live_view', *EXECUTABLES['live_view'], common + sim_time)


def write_report(record: pathlib.Path, result: dict, args) -> int:
    """Metrics from the recording, CPU and action result; <name>.metrics.json and plots."""
    from lambda_recording.run_analysis import analyse_recording
    try:
        report = analyse_recording(record, args.path, args.controller)
    except ValueError as error:         # e.g. a goal aborted before its references were sent
        print(f'experiment: the recording cannot be analysed ({error}); {goal_outcome(result)}. '
              f'The recording is kept: {record}', file=sys.stderr)
        return 1
    report['cpu_percent'] = result.pop('cpu_percent')
    report['action_result'] = result
    report['lockstep'] = args.lockstep
    report['deployment'] = args.deployment
    report['estimator'] = args.estimator
    metrics_file = record.with_suffix('.metrics.json')
    metrics_file.write_text(json.dumps(report, indent=1) + '\n')
    print(summary(report, args, record, metrics_file))
    if not result['success']:
        print(f'experiment: {goal_outcome(result)}', file=sys.stderr)
        return 1
    lost = data_lost(report)
    if lost:
        print(f'experiment: the goal succeeded, but the recording lost data ({lost}); exit code '
              f'{EXIT_DATA_LOST}', file=sys.stderr)
        return EXIT_DATA_LOST
    return 0


def data_lost(report: dict) -> str:
    """What the recording lost ('' if nothing): robot states (the counter's gaps), samples of
    the goal's references, periods the in-process loop dropped before they were published."""
    recorder, loop = report.get('recorder', {}), report.get('loop_statistics', {})
    lost = [f'{n} {what}' for n, what in (
        (recorder.get('state_counter_gaps') or 0, 'robot states'),
        (recorder.get('reference_samples_missing') or 0, 'reference samples'),
        (loop.get('records_dropped') or 0, 'loop periods dropped before publishing')) if n]
    return ', '.join(lost)


def goal_outcome(result: dict) -> str:
    """What became of the (last) goal, for the user."""
    return 'the goal succeeded' if result.get('success') else \
        f"the goal failed: {result.get('message') or 'no reason given'}"


def summary(report: dict, args, record: pathlib.Path, metrics_file: pathlib.Path) -> str:
    """The few lines the experiment ends with (the whole report is in the metrics file), and
    plain warnings when the robot stopped with a fault, when the loop missed more than 1 % of
    its deadlines, or when no loop statistics reached the recording (real time)."""
    loop = report.get('loop_statistics', {})
    est = report.get('estimation') or {}
    latency = loop.get('latency_us') or {}
    miss = loop.get('deadline_miss_fraction')
    lines = [
        f"experiment: {args.path} with {args.controller} ({args.estimator}), "
        f"{'lockstep' if args.lockstep else 'real time'}, {report['deployment']} deployment",
        f"  tip error (ground truth)  in motion RMS {report['rms_error_mm']:.3f} mm, max "
        f"{report['max_error_mm']:.3f} mm; oscillation {report['max_oscillation_mm']:.3f} mm",
        f"  after the path            residual {report['residual_vibration_mm']:.3f} mm, "
        f"settled {_settling(report['settling_time_s'])}",
        f"  force                     peak {report['peak_force_n']:.1f} N, RMS in motion "
        f"{report['rms_force_n']:.1f} N, saturated {report['saturated_s']:.3f} s",
    ]
    if est:
        lines.append(f"  estimate ({est['estimator']})            elastic error RMS "
                     f"{est['elastic_rms_mm']:.3f} mm, max {est['elastic_max_mm']:.3f} mm; "
                     f"unhealthy samples {est['unhealthy_samples']}")
    if miss is not None:
        lines.append(f"  loop                      deadline misses {100 * miss:.2f} % "
                     f"({loop['deadline_misses']} of {loop['steps']}), latency p50 "
                     f"{_us(latency.get('p50'))}, p99 {_us(latency.get('p99'))}")
    recorder = report.get('recorder', {})
    gaps = recorder.get('state_counter_gaps')
    if gaps is not None:
        missing = recorder.get('reference_samples_missing')
        references = f'{missing} reference samples missing' if missing else 'references whole'
        if not recorder.get('reference_ends_at_rest'):
            references += ", cut off before the goal's end"
        lines.append(f'  recorder                  {gaps} samples lost; {references}')
    lines += [f'  recording {record}', f'  metrics   {metrics_file}',
              f"  plots     {', '.join(report.get('plots', []))}"]
    fault = report.get('robot_fault') or {}
    if fault.get('samples'):
        lines.append(f"WARNING: the robot stopped with a fault "
                     f"{fault['after_goal_start_s']:.3f} s after the goal started"
                     f"{': ' + fault['reason'] if fault.get('reason') else ''}; the metrics "
                     'include the stopped part of the run')
    lost = data_lost(report)
    if lost:
        lines.append(f'WARNING: the recording lost data ({lost}): the metrics are computed from '
                     f'what arrived; exit code {EXIT_DATA_LOST}')
    if miss is not None and miss > 0.01:
        lines.append(f'WARNING: the loop missed {100 * miss:.1f} % of its deadlines: commands '
                     'often came too late, so this run does not show what the controller does '
                     'on time (see docs/realtime.md; --lockstep gives the undisturbed run)')
    elif miss is None and not args.lockstep:
        lines.append('WARNING: no loop statistics window reached the recording, so how many '
                     'deadlines this run missed is unknown')
    return '\n'.join(lines)


def _settling(seconds: float) -> str:
    return 'not within the horizon' if math.isnan(seconds) else f'after {seconds:.3f} s'


def _us(value) -> str:
    return f'{value:.0f} us' if value is not None else 'n/a'


def main(argv=None) -> int:
    args = parse_args(argv)
    validate(args, _refuse)
    params = args.params or default_params_file()
    if not params.exists():
        print(f'experiment: parameter file {params} not found', file=sys.stderr)
        return 2
    record = prepare_output(args.record, args)
    procs = NodeProcesses(record.with_suffix('.logs'))
    interrupted = []
    previous = {sig: signal.signal(sig, lambda *_: interrupted.append(True))
                for sig in STOP_SIGNALS}
    result, error = None, ''
    try:
        start_stack(procs, params, record, args)
        if interrupted:
            raise KeyboardInterrupt
        # from here on Ctrl-C or SIGTERM stops the run, also when the runner was started with
        # SIGINT ignored (as a script's background job is: Python then leaves it ignored)
        for sig in STOP_SIGNALS:
            signal.signal(sig, _interrupt)
        result = run_goal(args.path, args.controller, args.timeout, procs, repeat=args.repeat,
                          estimator=args.estimator, deployment=args.deployment)
    except KeyboardInterrupt:
        error = 'interrupted'
    except RuntimeError as exc:
        error = str(exc)
    finally:
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        # one after the other: the controller first (it brings the robot to rest while the
        # robot runs, and the trajectory node then ends its goal), then the others in the
        # reverse of their start, the recorder last (it records the stop)
        first = DEPLOYMENTS[args.deployment].controller_process
        order = [first] + [n for n in reversed(procs.children) if n not in (first, 'recorder')]
        codes = {}
        for name in [n for n in order if n in procs.children] + ['recorder']:
            codes.update(procs.stop([name]))
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(f'experiment: stopped all nodes (exit codes {codes}); logs in {procs.log_dir}')
    if error or interrupted:
        print(f'experiment failed: {error or "interrupted"}', file=sys.stderr)
        return 1
    if not record.exists() or codes.get('recorder') != 0:
        print(f'experiment: the recorder did not finish the file (exit code '
              f"{codes.get('recorder')}); what it flushed is in "
              f"{record.with_name(record.name + '.tmp')}", file=sys.stderr)
        return 1
    return write_report(record, result, args)


def _interrupt(*_):
    raise KeyboardInterrupt


def _refuse(text: str):
    print(f'experiment: error: {text}', file=sys.stderr)
    raise SystemExit(2)


if __name__ == '__main__':
    sys.exit(main())
