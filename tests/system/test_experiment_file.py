"""A user's experiment file through the command as a user types it (lockstep): own node entries
(a remap, an environment variable, a parameter), a path of the user's own paths file with a
goal's override, recorded topics; then `experiment --from` that recording repeats the run. Its
--dry-run lines and the refusal of a malformed file, through the command too."""
import json
import shutil

import pytest
import yaml

from lambda_bringup.deployments import builtin_file
from lambda_recording.record import DEFAULT_TOPICS
from ros_helpers import ros2_run

pytestmark = pytest.mark.skipif(shutil.which('ros2') is None,
                                reason='no ros2 command (source tools/env.sh)')

PRE_ACTUATION = POST_ACTUATION = 1.0     # s: the package's paths.yaml
MOTION = 1.5                             # s: the goal's duration override
MARKER = 'user-format:'                  # in the simulator's log lines only (its environment)


def user_files(tmp_path):
    """The user's paths file (slow_line: the line over 3 s) and experiment file (the separate
    deployment's nodes: the simulator on the ffrf plant, its markers remapped, its log format
    from its environment; the trajectory node on the user's paths file; one goal on slow_line,
    shortened by an override)."""
    from lambda_control.paths import load_path_config
    paths = load_path_config()
    assert paths['pre_actuation'] == PRE_ACTUATION and paths['post_actuation'] == POST_ACTUATION
    paths['paths']['slow_line'] = dict(paths['paths']['line'], duration=3.0)
    paths_file = tmp_path / 'my_paths.yaml'
    paths_file.write_text(yaml.safe_dump(paths))
    data = yaml.safe_load(builtin_file('separate').read_text())
    data['deployment'] = 'my_stack'
    data['arguments']['lockstep'] = True
    simulator = data['nodes']['simulator']
    simulator['parameters']['plant_model'] = 'ffrf'
    simulator['remaps'] = {'/lambda/markers': '/my/markers'}
    simulator['environment'] = {
        'RCUTILS_CONSOLE_OUTPUT_FORMAT': f'[{{severity}}] [{{name}}] {MARKER} {{message}}'}
    data['nodes']['trajectory']['parameters']['paths_file'] = str(paths_file)
    data['goals'] = [{'path': 'slow_line', 'parameters': {'duration': MOTION}}]
    data['recorded_topics'] = [t.replace('/lambda/markers', '/my/markers')
                               for t in DEFAULT_TOPICS]
    experiment = tmp_path / 'my_experiment.yaml'
    experiment.write_text(yaml.safe_dump(data, sort_keys=False))
    return experiment


def run(*argv):
    result = ros2_run('lambda_bringup', 'experiment', *argv, timeout=400)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def assert_the_users_run(record, control_rate) -> dict:
    metrics = json.loads(record.with_suffix('.metrics.json').read_text())
    assert metrics['deployment'] == 'my_stack' and metrics['action_result']['success']
    received = metrics['recorder']['messages_received']
    assert received.get('/my/markers', 0) > 0 and '/lambda/markers' not in received
    # the goal's horizon: the user's path with the goal's duration, not the file's 3 s
    horizon = metrics['recorder']['reference_samples'] / control_rate
    assert horizon == pytest.approx(PRE_ACTUATION + MOTION + POST_ACTUATION,
                                    abs=2.0 / control_rate)
    logs = record.with_suffix('.logs')
    assert MARKER in (logs / 'simulator.log').read_text()
    assert MARKER not in (logs / 'controller.log').read_text()
    return metrics


@pytest.mark.slow
def test_a_users_experiment_file_runs_and_its_recording_repeats_it(tmp_path):
    from lambda_dynamics.parameters import default_parameters
    control_rate = default_parameters().control_rate
    experiment = user_files(tmp_path)
    record = tmp_path / 'first.mcap'
    run('--file', str(experiment), '--controller', 'pd', '--record', str(record))
    first = assert_the_users_run(record, control_rate)
    assert json.loads(first['run']['arguments'])['controller'] == 'pd'
    # the same run again from what the recording says: no experiment file, no option
    again = tmp_path / 'again.mcap'
    result = run('--from', str(record), '--record', str(again))
    assert 'sending goal slow_line (pd, ekf)' in result.stdout
    second = assert_the_users_run(again, control_rate)
    assert json.loads(second['run']['experiment']) == json.loads(first['run']['experiment'])
    assert second['run']['parameter_file_text'] == first['run']['parameter_file_text']
    assert second['run']['parameter_file'] == str(again.with_suffix('.logs')
                                                  / 'parameter_file.yaml')
    assert json.loads(second['run']['arguments'])['controller'] == 'pd'
    assert second['lockstep'] and second['estimator'] == first['estimator']


def test_dry_run_and_a_malformed_file_through_the_command(tmp_path):
    """As a user types it: --dry-run prints the ros2 lines (the user's remap and environment in
    the simulator's) and starts nothing; a wrong type is refused in one line naming the key."""
    experiment = user_files(tmp_path)
    record = tmp_path / 'never.mcap'
    result = ros2_run('lambda_bringup', 'experiment', '--file', str(experiment), '--record',
                      str(record), '--dry-run', timeout=60)
    assert result.returncode == 0, result.stderr
    simulator = [line for line in result.stdout.splitlines()
                 if 'ros2 run lambda_robot_sim simulator' in line]
    assert len(simulator) == 1 and simulator[0].startswith("'RCUTILS_CONSOLE_OUTPUT_FORMAT=")
    assert '-r /lambda/markers:=/my/markers' in simulator[0]
    assert not record.with_suffix('.logs').exists()
    data = yaml.safe_load(experiment.read_text())
    data['goals'][0]['path_tolerance_mm'] = 'thirty'
    experiment.write_text(yaml.safe_dump(data))
    result = ros2_run('lambda_bringup', 'experiment', '--file', str(experiment), timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip() == (f'experiment: error: {experiment}: goals.0.'
                                     "path_tolerance_mm: Input should be a valid number, got "
                                     "'thirty'")
