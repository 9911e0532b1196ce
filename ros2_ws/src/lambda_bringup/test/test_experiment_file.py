"""Experiment files (lambda_bringup.deployments): a user's file runs through the same path as the
built-in deployments, --dry-run prints the ros2 command lines it would run, a malformed file is
refused before anything starts naming the key (exit code 2), and --from repeats what a
recording says it was made by, or refuses a recording that does not say."""
import shlex

import pytest
import yaml

from lambda_bringup.deployments import DEPLOYMENTS, builtin_file, parameter_text, substitute
from lambda_bringup.experiment import main, parse_args, run_description, validate


def user_paths_file(tmp_path):
    """The package's paths with one of the user's own: slow_line."""
    from lambda_control.paths import load_path_config
    paths = load_path_config()
    paths['paths']['slow_line'] = dict(paths['paths']['line'], duration=2.0)
    out = tmp_path / 'my_paths.yaml'
    out.write_text(yaml.safe_dump(paths))
    return out


def user_experiment(tmp_path, **changes) -> dict:
    """A user's experiment: the separate deployment's nodes, the simulator's markers remapped,
    an environment variable and a parameter of its own, the trajectory node on the user's
    paths file, a goal on the user's path with overrides."""
    data = yaml.safe_load(builtin_file('separate').read_text())
    data['deployment'] = 'my_stack'
    simulator = data['nodes']['simulator']
    simulator['remaps'] = {'/lambda/markers': '/my/markers'}
    simulator['environment'] = {'MY_LABEL': 'bench 3'}
    simulator['parameters']['plant_model'] = 'ffrf'
    data['nodes']['trajectory']['parameters']['paths_file'] = str(user_paths_file(tmp_path))
    data['goals'] = [{'path': 'slow_line', 'parameters': {'duration': 1.5},
                      'path_tolerance_mm': 30.0}]
    data['recorded_topics'] = ['/lambda/ground_truth', '/lambda/reference', '/my/markers']
    data.update(changes)
    return data


def write(tmp_path, data, name='my_experiment.yaml'):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


def dry_run_lines(capsys, *argv) -> list[str]:
    assert main([*argv, '--dry-run']) == 0
    out = capsys.readouterr().out
    return out.splitlines()


def ros2_runs(lines) -> dict:
    """{node name: (environment, package, executable, --ros-args arguments)} of the
    ``ros2 run`` lines."""
    runs = {}
    for line in lines:
        words = shlex.split(line)
        if 'run' not in words or words[words.index('run') - 1] != 'ros2':
            continue
        at = words.index('ros2')
        env, (package, executable), ros_args = words[:at], words[at + 2:at + 4], words[at + 5:]
        assert words[at + 4] == '--ros-args', line
        node = next((a.split(':=')[1] for a in ros_args if a.startswith('__node:=')),
                    executable)
        runs[node] = (env, package, executable, ros_args)
    return runs


def test_dry_run_prints_the_ros2_lines_of_a_users_file_and_starts_nothing(tmp_path, capsys):
    experiment = write(tmp_path, user_experiment(tmp_path))
    record = tmp_path / 'run.mcap'
    lines = dry_run_lines(capsys, '--file', str(experiment), '--record', str(record),
                          '--lockstep', '--controller', 'pd')
    runs = ros2_runs(lines)
    assert list(runs) == ['recorder', 'simulator', 'controller', 'trajectory']   # file order
    env, package, executable, args = runs['simulator']
    assert (env, package, executable) == (['MY_LABEL=bench 3'], 'lambda_robot_sim', 'simulator')
    pairs = list(zip(args[::2], args[1::2], strict=True))
    assert ('-r', '/lambda/markers:=/my/markers') in pairs
    assert ('-p', 'plant_model:=ffrf') in pairs
    assert ('-p', 'clock_mode:=lockstep') in pairs and ('-p', 'clock_mode:=realtime') not in pairs
    controller = runs['controller'][3]
    assert 'control_law:=pd' in controller and 'use_sim_time:=true' in controller
    assert controller[1].endswith('lambda_bringup/config/lambda.yaml')     # --params-file
    recorder = runs['recorder'][3]
    assert f'output:={record}' in recorder
    assert 'topics:=[/lambda/ground_truth, /lambda/reference, /my/markers]' in recorder
    assert 'ros2 lifecycle set /simulator configure' in lines
    assert lines.index('ros2 lifecycle set /simulator activate') < \
        lines.index('ros2 lifecycle set /controller activate')
    goal = [line for line in lines if line.startswith('ros2 action send_goal')]
    assert len(goal) == 1 and yaml.safe_load(shlex.split(goal[0])[5]) == {
        'path_name': 'slow_line', 'parameter_names': ['duration'], 'parameter_values': [1.5],
        'path_tolerance_mm': 30.0}
    assert not record.exists() and not record.with_suffix('.logs').exists()


@pytest.mark.parametrize('deployment', DEPLOYMENTS)
def test_a_built_in_deployment_is_an_experiment_file_like_a_users(tmp_path, capsys, deployment):
    """--deployment NAME runs its file through the same path as --file with a copy of it."""
    copy = write(tmp_path, builtin_file(deployment).read_text(), 'copy.yaml')
    flags = ['--record', str(tmp_path / 'run.mcap'), '--lockstep', '--live']
    assert dry_run_lines(capsys, '--deployment', deployment, *flags) == \
        dry_run_lines(capsys, '--file', str(copy), *flags)


def test_the_command_lines_options_override_the_file(tmp_path, capsys):
    data = user_experiment(tmp_path, arguments={'controller': 'nlc', 'lockstep': True,
                                                'repeat': 2})
    experiment = write(tmp_path, data)
    args = parse_args(['--file', str(experiment), '--path', 'eight', '--estimator', 'oracle'])
    validate(args, pytest.fail)
    assert (args.path, args.controller, args.estimator, args.lockstep, args.repeat) == \
        ('eight', 'nlc', 'oracle', True, 2)
    assert args.deployment == 'my_stack'
    assert [g.path for g in args.experiment.goals] == ['eight']      # --path replaces them
    params = write(tmp_path, builtin_file('loop').with_name('lambda.yaml').read_text(),
                   'my_params.yaml')
    lines = dry_run_lines(capsys, '--file', str(experiment), '--params', str(params),
                          '--record', str(tmp_path / 'r.mcap'))
    runs = ros2_runs(lines)
    assert all(args[args.index('--params-file') + 1] == str(params)
               for *_, args in runs.values())
    assert sum(line.startswith('ros2 action send_goal') for line in lines) == 2   # repeat


def test_a_parameter_file_relative_to_the_experiment_file(tmp_path, capsys):
    (tmp_path / 'conf').mkdir()
    write(tmp_path / 'conf', builtin_file('loop').with_name('lambda.yaml').read_text(),
          'params.yaml')
    experiment = write(tmp_path / 'conf', user_experiment(tmp_path,
                                                          parameter_file='params.yaml'))
    runs = ros2_runs(dry_run_lines(capsys, '--file', str(experiment)))
    assert runs['trajectory'][3][1] == str(tmp_path / 'conf' / 'params.yaml')


def test_variables_take_their_value_and_type():
    values = {'controller': 'pd', 'lockstep': True}
    assert substitute({'a': '$(var lockstep)', 'b': ['x_$(var controller)', 3]}, values) == \
        {'a': True, 'b': ['x_pd', 3]}
    assert [parameter_text(v) for v in (True, 2.0, ['a', 'b'], '1.0', '')] == \
        ['true', '2.0', '[a, b]', "'1.0'", "''"]


def mutate(data, path, value):
    keys = path.split('.')
    target = data
    for key in keys[:-1]:
        target = target[int(key) if isinstance(target, list) else key]
    target[keys[-1]] = value
    return data


@pytest.mark.parametrize('key, value, message', [
    ('nodes.simulator.managd', True, 'nodes.simulator.managd: unknown key'),
    ('recorded_topic', [], 'recorded_topic: unknown key'),
    ('nodes.simulator.managed', 'yes', 'nodes.simulator.managed: Input should be a valid '
                                       "boolean, got 'yes'"),
    ('goals.0.path_tolerance_mm', '30', 'goals.0.path_tolerance_mm: Input should be a valid '
                                        "number, got '30'"),
    ('nodes.simulator.package', 'lambda_nowhere',
     "nodes.simulator.package: package 'lambda_nowhere' not found"),
    ('nodes.simulator.executable', 'simulate',
     "nodes.simulator.executable: package 'lambda_robot_sim' has no executable 'simulate'"),
    ('goals.0.path', 'circle', "goals.0.path: unknown path 'circle' (known: eight, line, "
                               'slow_line)'),
    ('goals.0.parameters', {'speed': 1.0}, "goals.0.parameters.speed: not a parameter of path "
                                           "'slow_line'"),
    ('nodes.controller.parameters.control_law', '$(var law)',
     "nodes.controller.parameters.control_law: unknown variable 'law'"),
    ('arguments.controller', 'mpc', "arguments.controller: unknown controller 'mpc'"),
    ('nodes.controller.environment', {'MY VAR': '1'},
     'nodes.controller.environment.MY VAR: not an environment variable name'),
    ('goals', [], 'goals: List should have at least 1 item'),
    ('nodes.recorder.package', 'lambda_bringup', 'nodes: expected one node running '
                                                 'lambda_recording record'),
])
def test_a_malformed_experiment_file_is_refused_naming_the_key(tmp_path, capsys, key, value,
                                                               message):
    experiment = write(tmp_path, mutate(user_experiment(tmp_path), key, value))
    record = tmp_path / 'never.mcap'
    with pytest.raises(SystemExit) as exit_code:
        main(['--file', str(experiment), '--record', str(record)])
    err = capsys.readouterr().err
    assert exit_code.value.code == 2
    assert f'{experiment}: {message}' in err and 'Traceback' not in err
    assert len(err.strip().splitlines()) == 1
    assert not record.with_suffix('.logs').exists()         # nothing started


@pytest.mark.parametrize('text, message', [
    ('eight\n', 'expected a mapping at the top level, got str'),
    ('goals: [\n', 'malformed YAML'),
])
def test_an_experiment_file_that_is_no_mapping_is_refused(tmp_path, capsys, text, message):
    with pytest.raises(SystemExit) as exit_code:
        main(['--file', str(write(tmp_path, text)), '--dry-run'])
    assert exit_code.value.code == 2 and message in capsys.readouterr().err


def test_options_that_choose_two_experiments_are_refused(tmp_path, capsys):
    experiment = write(tmp_path, user_experiment(tmp_path))
    with pytest.raises(SystemExit):
        main(['--file', str(experiment), '--deployment', 'separate', '--dry-run'])
    assert '--file and --deployment both choose the experiment' in capsys.readouterr().err


def recording(tmp_path, name, description=None):
    """An MCAP file with one topic and, if given, the runner's run description."""
    from rclpy.serialization import serialize_message

    from lambda_common.topics import SENSOR_TOPIC
    from lambda_msgs.msg import SensorSample
    from lambda_recording.mcap_writer import RUN_METADATA, McapRecordingWriter
    out = McapRecordingWriter(tmp_path / name)
    out.add_topic(SENSOR_TOPIC, 'lambda_msgs/msg/SensorSample')
    out.write(SENSOR_TOPIC, serialize_message(SensorSample()), 1)
    if description is not None:
        out.add_metadata(RUN_METADATA, description)
    return out.close()


def test_from_a_recording_prints_the_run_it_was_made_by(tmp_path, capsys):
    """--from RUN.mcap --dry-run: the same processes, parameters, goals as the recorded run,
    with the recorded parameter file restored beside the new recording."""
    argv = ['--file', str(write(tmp_path, user_experiment(tmp_path))), '--lockstep',
            '--controller', 'pd']
    args = parse_args(argv)
    validate(args, pytest.fail)
    run = recording(tmp_path, 'described.mcap', run_description(args, args.params, argv))
    record = tmp_path / 'again.mcap'
    original = dry_run_lines(capsys, *argv, '--record', str(record))
    repeated = dry_run_lines(capsys, '--from', str(run), '--record', str(record))
    restored = str(record.with_suffix('.logs') / 'parameter_file.yaml')
    assert restored in repeated[1]
    assert [line.replace(restored, str(args.params)) for line in repeated] == original
    assert not record.with_suffix('.logs').exists()         # a dry run writes nothing


@pytest.mark.parametrize('description, message', [
    (None, 'the recording does not say how it was made'),
    ({'command_line': 'ros2 run lambda_bringup experiment'},
     'the recording does not say how it was made'),
])
def test_from_a_recording_without_its_provenance_is_refused(tmp_path, capsys, description,
                                                            message):
    run = recording(tmp_path, 'plain.mcap', description)
    with pytest.raises(SystemExit) as exit_code:
        main(['--from', str(run), '--dry-run'])
    err = capsys.readouterr().err
    assert exit_code.value.code == 2 and f'--from {run}: {message}' in err
    assert 'Traceback' not in err
    with pytest.raises(SystemExit):
        main(['--from', str(tmp_path / 'missing.mcap'), '--dry-run'])
    assert f'--from {tmp_path / "missing.mcap"}' in capsys.readouterr().err


def test_a_composed_process_takes_parameters_of_its_own_nodes_only(tmp_path, capsys):
    data = yaml.safe_load(builtin_file('composed').read_text())
    data['nodes']['simulator+controller']['parameters']['robot'] = {'plant_model': 'ffrf'}
    experiment = write(tmp_path, data)
    with pytest.raises(SystemExit):
        main(['--file', str(experiment), '--dry-run'])
    assert (f"{experiment}: nodes.simulator+controller.parameters.robot: not one of the nodes "
            'of this process (simulator, controller)') in capsys.readouterr().err
    del data['nodes']['simulator+controller']['nodes']       # then its key must be a node name
    with pytest.raises(SystemExit):
        main(['--file', str(write(tmp_path, data)), '--dry-run'])
    assert 'nodes.simulator+controller: a process of one node is named by its key' in \
        capsys.readouterr().err
