"""`analyse` as a user types it, in a shell without ROS sourced (no AMENT_PREFIX_PATH, no ROS_*
variables, no workspace install paths: the venv's Python with the package sources on
PYTHONPATH), on a recording made with plain `ros2 run lambda_recording record` beside a running
stack (control_loop on the ffrf plant and the trajectory node; one goal sent with `ros2 action
send_goal`): it writes the report and CSV tables whose columns and rows are the recording's;
two files give one report with both; bad input is refused with exit code 1."""
import os
import pathlib
import shutil
import subprocess
import sys
import time

import pandas as pd
import pytest
from mcap.reader import make_reader

from lambda_common.topics import COMMAND_TOPIC, GROUND_TRUTH_TOPIC
from stack import Stack

ROOT = pathlib.Path(__file__).resolve().parents[2]
ROS2 = shutil.which('ros2')
PNG = b'\x89PNG\r\n\x1a\n'
pytestmark = pytest.mark.skipif(ROS2 is None, reason='no ros2 command (source tools/env.sh)')


def without_ros() -> dict:
    """This environment less everything that sourcing ROS or the workspace sets; PYTHONPATH
    only the package sources."""
    ros = ('ROS_', 'AMENT_', 'COLCON_', 'RMW_', 'FASTRTPS_', 'CMAKE_PREFIX_PATH', 'PYTHONPATH',
           'LD_LIBRARY_PATH', '_ROS_WHEELS', 'VIRTUAL_ENV', 'LAMBDA_')
    env = {k: v for k, v in os.environ.items() if not k.startswith(ros)}
    env['PATH'] = '/usr/bin:/bin'
    sources = sorted((ROOT / 'ros2_ws' / 'src').glob('lambda_*'))
    env['PYTHONPATH'] = ':'.join(str(p) for p in sources)
    return env


def analyse(*args, cwd):
    """`python -m lambda_recording.analyse args` with the venv's Python, without ROS."""
    return subprocess.run([sys.executable, '-m', 'lambda_recording.analyse', *map(str, args)],
                          capture_output=True, text=True, env=without_ros(), cwd=cwd,
                          timeout=600)


def ros2(*args, env, timeout=300):
    return subprocess.run([ROS2, *args], capture_output=True, text=True, env=env,
                          timeout=timeout)


@pytest.fixture(scope='module')
def plain_recording(tmp_path_factory):
    """A recording of the line made with plain `record` (no run description: the analysis
    learns the run from the messages alone)."""
    import domain_coordinator
    folder = tmp_path_factory.mktemp('analyse')
    record = folder / 'plain_run.mcap'
    with domain_coordinator.domain_id() as domain:
        stack = Stack(folder, env={'ROS_DOMAIN_ID': str(domain)})
        try:
            stack.start_node('control_loop', 'plant_model:=ffrf')
            stack.start_node('trajectory', f'cache_dir:={folder}')
            stack.start('recorder', 'lambda_recording', 'record', ['-p', f'output:={record}'])
            env = stack.env
            end = time.monotonic() + 180
            while True:     # every node discovered (a loaded host starts them slowly)
                names = set(ros2('node', 'list', env=env).stdout.split())
                if {'/control_loop', '/trajectory', '/recorder'} <= names:
                    break
                assert time.monotonic() < end and not stack.dead(), \
                    f'the stack did not come up: {names} {stack.dead()}'
            # at home, where the line starts (the hold after start-up can leave it off)
            reset = ros2('service', 'call', '/lambda/reset', 'lambda_msgs/srv/ResetSimulator',
                         env=env)
            assert reset.returncode == 0, reset.stdout + reset.stderr
            goal = ros2('action', 'send_goal', '/lambda/follow_path',
                        'lambda_msgs/action/FollowPath', '{path_name: line}', env=env)
            assert goal.returncode == 0 and 'SUCCEEDED' in goal.stdout, \
                goal.stdout + goal.stderr + stack.log_tail('trajectory')
            assert stack.stop(['recorder'], timeout=30) == {'recorder': 0}, \
                stack.log_tail('recorder')
        finally:
            stack.stop()
    assert record.is_file()
    return record


def counts(path) -> dict:
    """Messages per topic, from the file's summary."""
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    return {summary.channels[c].topic: n
            for c, n in summary.statistics.channel_message_counts.items()}


def columns(cls, message) -> list:
    """The table columns a message type gives (analyse's rule: header -> stamp_ns, a point or
    vector -> _x, _y, _z, an array -> one column per element from 1)."""
    out = ['t_s', 'log_time_ns']
    for name, kind in cls.get_fields_and_field_types().items():
        if name == 'header':
            out.append('stamp_ns')
        elif kind in ('geometry_msgs/Point', 'geometry_msgs/Vector3'):
            out += [f'{name}_{axis}' for axis in 'xyz']
        elif kind.startswith('sequence') or kind.endswith(']'):
            out += [f'{name}_{k + 1}' for k in range(len(getattr(message, name)))]
        else:
            out.append(name)
    return out


@pytest.mark.slow
def test_analyse_without_ros_writes_the_report_and_tables_of_a_plain_recording(
        plain_recording, tmp_path):
    from rclpy.serialization import deserialize_message

    from lambda_msgs.msg import ActuatorCommand, RobotState
    env = without_ros()
    assert 'AMENT_PREFIX_PATH' not in env and not any(k.startswith('ROS_') for k in env)
    # the generated message classes are not there: the file's own schemas are all it has
    probe = subprocess.run([sys.executable, '-c', 'import lambda_msgs'], env=env,
                           capture_output=True, text=True)
    assert probe.returncode == 1 and "No module named 'lambda_msgs'" in probe.stderr
    out = tmp_path / 'out'
    result = analyse(plain_recording, '--out', out, '--csv', out / 'csv', cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Traceback' not in result.stderr
    report = out / 'plain_run.report.png'
    assert f'report {report}: 9 of 9 figures' in result.stdout, result.stdout
    assert report.read_bytes()[:8] == PNG and report.stat().st_size > 100_000
    assert (out / 'plain_run.analysis.json').is_file()
    # the run as its messages tell it: the controller, the estimator, the deployment
    assert 'path ?, r-nlc (ekf), loop deployment, plant ?, real time' in result.stdout
    recorded = counts(plain_recording)
    with open(plain_recording, 'rb') as f:
        first = {}
        for _, channel, message in make_reader(f).iter_messages(
                topics=[GROUND_TRUTH_TOPIC, COMMAND_TOPIC]):
            first.setdefault(channel.topic, message.data)
            if len(first) == 2:
                break
    for table, topic, cls in (('states', GROUND_TRUTH_TOPIC, RobotState),
                              ('commands', COMMAND_TOPIC, ActuatorCommand)):
        frame = pd.read_csv(out / 'csv' / f'plain_run.{table}.csv')
        assert len(frame) == recorded[topic] > 1000, table
        assert list(frame.columns) == columns(cls, deserialize_message(first[topic], cls))
    tracking = pd.read_csv(out / 'csv' / 'plain_run.tracking.csv')
    references = pd.read_csv(out / 'csv' / 'plain_run.references.csv')
    assert references['t_s'].iloc[0] == 0.0 and 0.0 <= tracking['t_s'].iloc[0] < 0.002
    assert set(tracking['phase']) == {0, 1, 2}        # pre-actuation, motion, post-actuation


@pytest.mark.slow
def test_two_recordings_give_one_report_with_both(plain_recording, tmp_path):
    second = tmp_path / 'again.mcap'
    shutil.copy(plain_recording, second)
    result = analyse(plain_recording, second, '--out', tmp_path, cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    report = tmp_path / 'plain_run+again.report.png'
    assert f'report {report}: 9 of 9 figures' in result.stdout
    assert report.read_bytes()[:8] == PNG
    assert result.stdout.count('analyse: ') == 2       # each run's metrics
    assert {p.name for p in tmp_path.glob('*.analysis.json')} == \
        {'plain_run.analysis.json', 'again.analysis.json'}


def test_bad_input_gets_a_clear_message_and_exit_code(tmp_path):
    text = tmp_path / 'text.mcap'
    text.write_text('no recording\n')
    for args, words in (((tmp_path / 'missing.mcap',), 'no such file'),
                        ((text,), 'not an MCAP file')):
        result = analyse(*args, '--out', tmp_path / 'out', cwd=tmp_path)
        assert result.returncode == 1, result.stdout + result.stderr
        assert words in result.stderr and 'Traceback' not in result.stderr
        assert not (tmp_path / 'out').exists()
    result = analyse('--no-such-option', cwd=tmp_path)
    assert result.returncode == 2 and 'usage: analyse' in result.stderr
