"""`ros2 run lambda_bringup experiment`: one whole run, the launch file of this stack.

Runs an experiment file (``--file``; by default the built-in one of ``--deployment``:
config/experiment_<deployment>.yaml, docs/nodes.md "Experiment files"): starts its node
processes (`ros2 run`, one parameter file), brings the managed nodes up through their lifecycle
services (configure each, then activate them in the file's order, the robot before the
controller; a node that fails to configure is reported with its reason), waits until they are
connected, sends the file's goals (--repeat times, up to a failed one), waits for the results,
stops everything cleanly (also on Ctrl-C or when a child dies), then computes the metrics and
loop statistics from the recording, adds the CPU use of every process while the goals ran, and
writes <name>.metrics.json and plots next to the MCAP. Deployments: ``loop`` (default; robot,
observer and law in one real-time thread of one process, lambda_control_loop), ``separate``
(simulator and controller as two processes over topics, what a networked robot needs) or
``composed`` (those two nodes in one process sharing one executor). ``--from RUN.mcap`` repeats
a recorded run (its experiment and parameter file, from the recording); ``--dry-run`` prints the
equivalent ``ros2`` command lines and starts nothing.

Exit codes: 0 the goals succeeded and the recording is whole (--dry-run: the lines printed); 1 a
goal or the run failed (the reason on stderr); 2 bad arguments or a malformed file; 3 the goals
succeeded but the recording lost data (robot states, reference samples or loop periods: the
summary's WARNING says which).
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

from . import deployments
from .deployments import DEFAULT_DEPLOYMENT, ExperimentFile, Goal, Process
from .processes import NodeProcesses, unresolved

EXIT_DATA_LOST = 3            # the goals succeeded, the recording lost data
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
TRAJECTORY = ('lambda_controller', 'trajectory')     # the node that serves the goals
RESTORED_PARAMETER_FILE = 'parameter_file.yaml'      # --from: the recorded one, in the log folder
RUN_DESCRIPTION = 'run_description.json'             # in the log folder, for the recorder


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

    def bring_up(self, procs: NodeProcesses, managed, timeout: float = 60.0) -> None:
        """Configure every managed node, then activate them in order (``managed``: (node,
        process) pairs); RuntimeError naming the node and its reason if one fails or dies."""
        from lambda_common.lifecycle import LifecycleClient, LifecycleError
        lifecycle = LifecycleClient(self.node)

        def alive():
            _raise_if_dead(procs, 'during start-up')
        try:
            for transition in ('configure', 'activate'):
                for name, process in managed:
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
                       timeout: float = 60.0, over_topics: bool = False,
                       recorder: str = 'recorder', recorded_topics=()) -> None:
        """Until the robot publishes (this client has its monitored state: the goals' robot time
        starts from it), the controller (``over_topics``: reading the robot's state over topics)
        and the trajectory node listen, the recorder has a reader on every recorded loop topic
        (``recorded_topics``; empty: all) that has a publisher, and the action server answers;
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
        loop_input = SENSOR_TOPIC if estimator == 'ekf' or not over_topics \
            else GROUND_TRUTH_TOPIC
        recorded = tuple(t for t in (SENSOR_TOPIC, GROUND_TRUTH_TOPIC, COMMAND_TOPIC,
                                     ESTIMATE_TOPIC, REFERENCE_TOPIC, CONTROLLER_STATUS_TOPIC,
                                     LOOP_STATISTICS_TOPIC)
                         if not recorded_topics or t in recorded_topics)

        def recorder_reads(topic) -> bool:
            return not node.count_publishers(topic) or any(
                i.node_name == recorder for i in node.get_subscriptions_info_by_topic(topic))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            _raise_if_dead(procs, 'during start-up')
            if (node.count_publishers(loop_input) >= 1 and self.robot_time is not None
                    and (not over_topics or any(      # the controller's reader
                        i.node_name != recorder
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

    def follow(self, goal: Goal, timeout: float, procs: NodeProcesses, feedback=None) -> dict:
        """Send one goal and wait for its result: {field: value} of FollowPath's result."""
        with self.spin_lock:
            goal_future = self.client.send_goal_async(self.goal_type(**goal.action_goal()),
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


def run_goals(experiment: ExperimentFile, started: list[Process], procs: NodeProcesses) -> dict:
    """Bring the managed nodes of the ``started`` processes up, wait for the graph, send the
    experiment's goals (``repeat`` times; each after the previous result, none after a failed
    one), return the last result as a dict with 'all' (every result) and 'cpu_percent' (per
    process, while the goals ran; 100 = one core). Raises RuntimeError on failure."""
    run = experiment.arguments
    goals = GoalClient()
    try:
        goals.bring_up(procs, [(node, p.name) for p in started for node in p.managed])
        goals.wait_for_graph(procs, run.estimator, over_topics=controller_over_topics(started),
                             recorder=experiment.recorder,
                             recorded_topics=experiment.recorded_topics)
        cpu0, wall0, robot0 = procs.cpu_seconds(), time.monotonic(), goals.robot_time
        from lambda_common.progress import Progress
        results = []
        sequence = [goal for _ in range(run.repeat) for goal in experiment.goals]
        for number, goal in enumerate(sequence, 1):
            print(f'experiment: connected; sending goal {goal.path} ({run.controller}, '
                  f'{run.estimator})'
                  + (f', run {number} of {len(sequence)}' if len(sequence) > 1 else ''),
                  flush=True)
            bar = Progress(100, f'{goal.path} {run.controller}', unit='%')

            def progress(fb, bar=bar):
                bar.update(100 * fb.feedback.progress,
                           tip_error=f'{fb.feedback.tracking_error_mm:.3f} mm')
            try:
                results.append(goals.follow(goal, run.timeout, procs, progress))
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


def controller_over_topics(started: list[Process]) -> bool:
    """Whether the controller reads the robot's state over topics (not in the robot's own loop
    thread, lambda_control_loop)."""
    return not any((p.package, p.executable) == deployments.IN_PROCESS_LOOP for p in started)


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
    """The command line; an option left out is None (the experiment file's value)."""
    parser = argparse.ArgumentParser(
        prog='experiment', description=__doc__.splitlines()[0],
        epilog=__doc__[__doc__.index('Exit codes:'):].strip())
    parser.add_argument('--file', type=pathlib.Path,
                        help='experiment file (nodes, goals, recorded topics); default: the '
                             "built-in one of --deployment; the options below override it")
    parser.add_argument('--from', dest='from_recording', type=pathlib.Path, metavar='RUN.mcap',
                        help='repeat the run a recording of this runner was made by (its '
                             'experiment and parameter file, from the recording)')
    parser.add_argument('--dry-run', action='store_true',
                        help='print the equivalent ros2 command lines and start nothing')
    parser.add_argument('--path', help="path name (a path of the trajectory node's paths file: "
                                       'line, eight by default); replaces the goals')
    parser.add_argument('--controller',
                        help='control law: r-nlc, r-nlc-lqr, nlc, nlc-lqr, pd, ff')
    parser.add_argument('--estimator',
                        help='state estimator: ekf (the observer on the sensors) or oracle (the '
                             'true state: a research comparison)')
    parser.add_argument('--record', type=pathlib.Path, help='MCAP output path')
    parser.add_argument('--lockstep', action='store_true', default=None,
                        help='simulation time, lockstep')
    parser.add_argument('--params', type=pathlib.Path, default=None,
                        help="parameter file (instead of the experiment file's)")
    parser.add_argument('--timeout', type=float, help='s to wait for a result')
    parser.add_argument('--repeat', type=int,
                        help="send the goals this many times (a path must end where it starts, "
                             'as the eight does; the trajectory node refuses a goal whose path '
                             'starts away from the tip)')
    parser.add_argument('--deployment', default=None,
                        help='the built-in experiment file: loop (default: robot, observer and '
                             'law in one real-time thread), separate (simulator and controller '
                             'processes over topics) or composed (those two in one process, one '
                             'executor)')
    parser.add_argument('--composed', action='store_true',
                        help='the same as --deployment composed')
    parser.add_argument('--live', action='store_true', default=None,
                        help='also serve every topic to Foxglove (live_view, ws://localhost:8765)')
    return parser.parse_args(argv)


def parameter_sections(data, source) -> dict:
    """{node: {parameter: value}} of a ROS parameter file's mapping (``node: {ros__parameters:
    {...}}``); ConfigError (a ValueError) naming ``source`` and the key when it is no such
    mapping."""
    from typing import Annotated, Any

    from pydantic import ConfigDict, Field, RootModel

    from lambda_dynamics.config import ConfigError, Model, validate

    class NodeSection(Model):
        model_config = ConfigDict(extra='ignore')
        ros__parameters: dict[str, Any]

    class ParameterFile(RootModel):
        model_config = ConfigDict(strict=True)
        root: Annotated[dict[str, NodeSection], Field(min_length=1)]

    if not isinstance(data, dict):
        raise ConfigError(f'{source}: expected a mapping at the top level, got '
                          f'{type(data).__name__}')
    validate(ParameterFile, data, source)
    return {node: section['ros__parameters'] for node, section in data.items()}


def node_parameters(path: pathlib.Path) -> dict:
    """{node: {parameter: value}} of a ROS parameter file; ConfigError (a ValueError) naming the
    file and the key when it is no such file."""
    from lambda_dynamics.config import read_yaml
    return parameter_sections(read_yaml(path), path)


def validate(args, parser_error) -> None:
    """Resolve the run (the experiment file, the recording of --from or the built-in file, with
    the command line's overrides) into ``args.experiment`` and the run's names in ``args``
    (path: the last goal's, controller, estimator, lockstep, deployment, params), refusing
    before anything starts, naming the key: a malformed experiment or parameter file, unknown
    names (paths: those of the trajectory node's paths file, the package's by default; laws,
    estimators, packages and executables), conflicting options."""
    from lambda_control.control_laws import LAWS
    from lambda_control.estimation import ESTIMATORS
    from lambda_dynamics.config import ConfigError
    try:
        experiment, source, recorded_params = _experiment_source(args)
    except ConfigError as error:
        parser_error(str(error))
    for option, value, known in (('controller', args.controller, LAWS),
                                 ('estimator', args.estimator, ESTIMATORS)):
        if value is not None and value not in known:
            parser_error(f"unknown {option} '{value}' (known: {', '.join(known)})")
    if args.repeat is not None and args.repeat < 1:
        parser_error('--repeat must be at least 1')
    if args.timeout is not None and not args.timeout > 0:
        parser_error('--timeout must be positive')
    overrides = {k: getattr(args, k) for k in deployments.Arguments.model_fields
                 if getattr(args, k, None) is not None}
    run = experiment.arguments.model_copy(update=overrides)
    for key, value, known in (('controller', run.controller, LAWS),
                              ('estimator', run.estimator, ESTIMATORS)):
        if value not in known:
            parser_error(f"{source}: arguments.{key}: unknown {key} '{value}' (known: "
                         f"{', '.join(known)})")
    goals = [Goal(path=args.path)] if args.path is not None else experiment.goals
    params = args.params or (pathlib.Path(experiment.parameter_file)
                             if experiment.parameter_file else default_params_file())
    if recorded_params is not None and args.params is None:
        params = None            # restored into the run's log folder (main)
        sections = _checked(parameter_sections, recorded_params[2], recorded_params[0],
                            parser_error=parser_error)
    elif not params.exists():
        parser_error(f'parameter file {params} not found')
    else:
        sections = _checked(node_parameters, params, parser_error=parser_error)
    experiment = experiment.model_copy(update={'arguments': run, 'goals': goals})
    _check_goals(experiment, sections, source if args.path is None else None, parser_error)
    for key, entry in experiment.nodes.items():
        missing = unresolved(entry.package, entry.executable)
        if missing:
            parser_error(f'{source}: nodes.{key}.{missing[0]}: {missing[1]}')
    args.experiment, args.params = experiment, params
    args.recorded_parameter_file = recorded_params
    args.path, args.controller, args.estimator = goals[-1].path, run.controller, run.estimator
    args.lockstep, args.live, args.repeat, args.timeout = \
        run.lockstep, run.live, run.repeat, run.timeout
    args.deployment = experiment.deployment


def _experiment_source(args) -> tuple[ExperimentFile, str, tuple | None]:
    """(the experiment before the command line's overrides, its name for errors, (the name,
    the text, the mapping) of the recorded parameter file with --from, else None);
    ConfigError."""
    from lambda_dynamics.config import ConfigError
    chosen = [f'--{name}' for name, given in (
        ('file', args.file), ('from', args.from_recording),
        ('deployment', args.deployment or args.composed)) if given]
    if len(chosen) > 1:
        raise ConfigError(f"{' and '.join(chosen)} both choose the experiment: give one")
    if args.composed and args.deployment not in (None, 'composed'):
        raise ConfigError(f'--composed contradicts --deployment {args.deployment}')
    if args.file is not None:
        return deployments.load_experiment(args.file), str(args.file), None
    if args.from_recording is not None:
        return recorded_experiment(args.from_recording)
    deployment = 'composed' if args.composed else (args.deployment or DEFAULT_DEPLOYMENT)
    return deployments.builtin(deployment), str(deployments.builtin_file(deployment)), None


def recorded_experiment(record: pathlib.Path) -> tuple[ExperimentFile, str, tuple]:
    """The experiment a recording of this runner was made by, its name for errors and (the
    name, the text, the mapping) of its parameter file, from the recording's run description;
    ConfigError when it holds none."""
    import yaml

    from lambda_dynamics.config import ConfigError
    from lambda_recording.mcap_reader import check_recording
    from lambda_recording.run_analysis import recorded_run
    try:
        check_recording(record)
        run = recorded_run(record)
    except (OSError, ValueError) as error:
        raise ConfigError(f'--from {record}: {error}') from None
    if 'experiment' not in run or 'parameter_file_text' not in run:
        raise ConfigError(f'--from {record}: the recording does not say how it was made (no '
                          'experiment in its lambda_run metadata: not recorded by this runner, '
                          'or by an older one); it cannot be repeated')
    source = f'{record} (lambda_run experiment)'
    try:
        data = json.loads(run['experiment'])
        params = yaml.safe_load(run['parameter_file_text'])
    except (ValueError, yaml.YAMLError) as error:
        raise ConfigError(f'{source}: unreadable: {error}') from None
    if not isinstance(data, dict):
        raise ConfigError(f'{source}: expected a mapping, got {type(data).__name__}')
    return deployments.experiment_from(data, source), source, (
        f"{record} (lambda_run parameter_file_text, from {run.get('parameter_file', '?')})",
        run['parameter_file_text'], params)


def _checked(read, *inputs, parser_error):
    try:
        return read(*inputs)
    except ValueError as error:
        parser_error(str(error))


def _check_goals(experiment: ExperimentFile, sections: dict, source: str | None,
                 parser_error) -> None:
    """Each goal's path among those of the trajectory node's paths file (its parameter in the
    experiment, else in the parameter file, else the package's), its overrides among the
    path's parameters; ``source`` None: the goal is --path's."""
    from lambda_control.paths import PathError, load_path_config
    key = next((k for k, e in experiment.nodes.items()
                if (e.package, e.executable) == TRAJECTORY), None)
    paths_file = None
    if key is not None:
        paths_file = experiment.nodes[key].parameters.get(
            'paths_file', sections.get(key, {}).get('paths_file'))
    try:
        config = load_path_config(paths_file or None)
    except PathError as error:
        parser_error(str(error))
    known = sorted(config['paths'])
    for i, goal in enumerate(experiment.goals):
        at = f'{source}: goals.{i}.' if source else ''
        if goal.path not in known:
            parser_error(f"{at}{'path: ' if at else ''}unknown path '{goal.path}' "
                         f"(known: {', '.join(known)})")
        names = [n for n in config['paths'][goal.path] if n not in ('type', 'tolerances')] + [
            'pre_actuation', 'post_actuation']
        for name in goal.parameters:
            if name not in names:
                parser_error(f"{at}parameters.{name}: not a parameter of path '{goal.path}' "
                             f"(known: {', '.join(names)})")


def record_path(args) -> pathlib.Path:
    """The recording's path (absolute): --record, else results/runs/<path>_<controller>_<time>."""
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    return (args.record or pathlib.Path('results/runs')
            / f'{args.path}_{args.controller}_{stamp}.mcap').resolve()


def prepare_output(record: pathlib.Path) -> pathlib.Path:
    """The recording's folder and its log folder made, earlier files of the same name
    removed; returns the log folder."""
    record.parent.mkdir(parents=True, exist_ok=True)
    for stale in (record, record.with_name(record.name + '.tmp')):
        stale.unlink(missing_ok=True)       # never analyse the file of an earlier run
    log_dir = record.with_suffix('.logs')
    log_dir.mkdir(parents=True, exist_ok=True)
    for old in log_dir.glob('*.log'):
        old.unlink()
    return log_dir


def run_description(args, params: pathlib.Path, argv=None) -> dict[str, str]:
    """How a run is made, as string pairs for its recording (the recorder's run_description):
    the command line, the runner's arguments, the experiment (as resolved by ``validate``: what
    ``--from`` repeats), the parameter file and its text, the commit and the versions of the
    numerical packages."""
    import shlex

    from lambda_common.build_info import package_versions, source_commit
    versions = package_versions()
    experiment = getattr(args, 'experiment', None)
    arguments = {k: str(v) if isinstance(v, pathlib.Path) else v
                 for k, v in sorted(vars(args).items())
                 if k not in ('experiment', 'recorded_parameter_file')}
    return {
        'command_line': shlex.join(['ros2', 'run', 'lambda_bringup', 'experiment',
                                    *(sys.argv[1:] if argv is None else argv)]),
        'arguments': json.dumps(arguments),
        **({'experiment': json.dumps(experiment.model_dump(mode='json'))}
           if experiment is not None else {}),
        'parameter_file': str(params), 'parameter_file_text': params.read_text(),
        'commit': source_commit(), 'versions': json.dumps(versions),
        'started': datetime.datetime.now(datetime.UTC).isoformat(timespec='seconds'),
    }


def stack_processes(args, params: pathlib.Path, record: pathlib.Path) -> list[Process]:
    """The experiment's processes for this run (the recorder writing ``record`` with the run's
    description from its log folder)."""
    return deployments.processes(args.experiment, params, record,
                                 record.with_suffix('.logs') / RUN_DESCRIPTION)


def dry_run(args, params: pathlib.Path, record: pathlib.Path) -> str:
    """The equivalent command lines: each process's ``ros2 run`` (in its own shell, in this
    order), the lifecycle transitions, the goals (files the runner writes first are named, not
    written)."""
    from lambda_common.topics import FOLLOW_PATH_ACTION

    from .deployments import parameter_text
    started = stack_processes(args, params, record)
    run = args.experiment.arguments
    goals = [g.action_goal() for g in args.experiment.goals]
    lines = [f"# experiment: {args.deployment} deployment, {args.controller} ({args.estimator}), "
             f"{'lockstep' if run.lockstep else 'real time'}; recording {record}",
             *(p.command_line() for p in started)]
    managed = [node for p in started for node in p.managed]
    lines += [f'ros2 lifecycle set /{node} {t}' for t in ('configure', 'activate')
              for node in managed]
    for _ in range(run.repeat):
        for goal in goals:
            fields = {k: v for k, v in goal.items() if k == 'path_name' or v}
            lines.append(f'ros2 action send_goal {FOLLOW_PATH_ACTION} '
                         f"lambda_msgs/action/FollowPath '{parameter_text(fields)}' --feedback")
    return '\n'.join(lines)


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
    record = record_path(args)
    log_dir = record.with_suffix('.logs')
    params = args.params or log_dir / RESTORED_PARAMETER_FILE     # --from: the recorded one
    if args.dry_run:
        print(dry_run(args, params, record))
        return 0
    prepare_output(record)
    if args.recorded_parameter_file is not None and args.params is None:
        params.write_text(args.recorded_parameter_file[1])     # as recorded, comments too
    procs = NodeProcesses(log_dir)
    (log_dir / RUN_DESCRIPTION).write_text(
        json.dumps(run_description(args, params), indent=1))
    started = stack_processes(args, params, record)
    recorder = args.experiment.recorder
    interrupted = []
    previous = {sig: signal.signal(sig, lambda *_: interrupted.append(True))
                for sig in STOP_SIGNALS}
    result, error = None, ''
    try:
        for process in started:
            procs.start(process.name, process.package, process.executable, process.ros_args,
                        env=process.environment)
        if interrupted:
            raise KeyboardInterrupt
        # from here on Ctrl-C or SIGTERM stops the run, also when the runner was started with
        # SIGINT ignored (as a script's background job is: Python then leaves it ignored)
        for sig in STOP_SIGNALS:
            signal.signal(sig, _interrupt)
        result = run_goals(args.experiment, started, procs)
    except KeyboardInterrupt:
        error = 'interrupted'
    except RuntimeError as exc:
        error = str(exc)
    finally:
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        # one after the other: the controller first (the last managed node's process: it
        # brings the robot to rest while the robot runs, and the trajectory node then ends its
        # goal), then the others in the reverse of their start, the recorder last (it records
        # the stop)
        first = [p.name for p in started if p.managed][-1:]
        order = first + [n for n in reversed(procs.children) if n not in (*first, recorder)]
        codes = {}
        for name in [n for n in order if n in procs.children] + [recorder]:
            if name in procs.children:
                codes.update(procs.stop([name]))
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(f'experiment: stopped all nodes (exit codes {codes}); logs in {procs.log_dir}')
    if error or interrupted:
        print(f'experiment failed: {error or "interrupted"}', file=sys.stderr)
        return 1
    if not record.exists() or codes.get(recorder) != 0:
        print(f'experiment: the recorder did not finish the file (exit code '
              f"{codes.get(recorder)}); what it flushed is in "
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
