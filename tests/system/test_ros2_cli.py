"""The `ros2` verbs of the stand-in (lambda_common.cli behind tools/ros2_shim.py), run as a user
types them: their help and errors, `bag info` / `bag play` on a file, and the rest against a
running stack (control_loop on the ffrf plant, managed by hand, and the trajectory node)."""
import pathlib
import queue
import re
import shutil
import signal
import subprocess
import threading
import time

import pytest
import yaml

from stack import Stack

ROS2 = shutil.which('ros2')
COMMANDS = ('action', 'bag', 'lifecycle', 'node', 'param', 'run', 'service', 'topic')
pytestmark = pytest.mark.skipif(
    ROS2 is None or subprocess.run([ROS2, 'topic', '-h'], capture_output=True).returncode != 0,
    reason="no ros2 command with the workspace's verbs (source tools/env.sh, make setup)")


def ros2(*args, env=None, timeout=180, stdin=None):
    """`ros2 args` to its end; the CompletedProcess (text output)."""
    return subprocess.run([ROS2, *args], capture_output=True, text=True, timeout=timeout,
                          env=env, input=stdin)


def ok(*args, env=None, timeout=180):
    """stdout of `ros2 args`, which must succeed."""
    result = ros2(*args, env=env, timeout=timeout)
    assert result.returncode == 0, f'ros2 {" ".join(args)}: {result.stderr}{result.stdout}'
    assert 'Traceback' not in result.stderr
    return result.stdout


def fails(*args, env=None, timeout=180) -> str:
    """stderr of `ros2 args`, which must fail with exit code 1 and no traceback."""
    result = ros2(*args, env=env, timeout=timeout)
    assert result.returncode == 1, f'ros2 {" ".join(args)}: {result.returncode} {result.stdout}'
    assert 'Traceback' not in result.stderr, result.stderr
    return result.stderr


class Running:
    """`ros2 args` in the background, its output lines collected as they come."""

    def __init__(self, *args, env=None):
        self.proc = subprocess.Popen([ROS2, *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=env)
        self.lines = {'stdout': queue.Queue(), 'stderr': queue.Queue()}
        self.seen = {'stdout': [], 'stderr': []}
        for name in self.lines:
            threading.Thread(target=self._read, args=(name,), daemon=True).start()

    def _read(self, name):
        for line in getattr(self.proc, name):
            self.lines[name].put(line)

    def wait_for(self, pattern: str, stream: str = 'stdout', timeout: float = 120) -> str:
        """The first line (of those not yet taken) matching ``pattern``; fails after
        ``timeout`` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self.lines[stream].get(timeout=0.2)
            except queue.Empty:
                assert self.proc.poll() is None or not self.lines[stream].empty(), \
                    f'ended ({self.proc.returncode}) before {pattern!r}: {self.seen}'
                continue
            self.seen[stream].append(line)
            if re.search(pattern, line):
                return line
        raise AssertionError(f'no line matching {pattern!r} within {timeout} s: {self.seen}')

    def interrupt(self, timeout: float = 60) -> int:
        """Ctrl-C, and the exit code."""
        self.proc.send_signal(signal.SIGINT)
        return self.proc.wait(timeout)

    def rest(self, stream: str = 'stdout') -> str:
        """What came on ``stream`` after the lines taken, once the process has ended."""
        self.proc.wait(60)
        time.sleep(0.2)                 # the reader threads take the last lines
        out = []
        while not self.lines[stream].empty():
            out.append(self.lines[stream].get())
        return ''.join(out)


# --- without a stack -----------------------------------------------------------------------

def test_help_lists_every_command_and_each_command_its_verbs():
    out = ok('-h')
    for command in COMMANDS:
        assert re.search(rf'^\s+{command}\s+\S', out, re.MULTILINE), out
    verbs = {'topic': ('list', 'info', 'echo', 'hz'), 'node': ('list', 'info'),
             'param': ('list', 'get', 'set', 'describe', 'dump'),
             'lifecycle': ('nodes', 'get', 'set', 'list'),
             'action': ('list', 'info', 'send_goal'), 'service': ('list', 'call'),
             'bag': ('info', 'record', 'play')}
    for command, names in verbs.items():
        out = ok(command, '-h')
        for verb in names:
            assert re.search(rf'^\s+{verb}\s+\S', out, re.MULTILINE), (command, out)
    assert 'Various topic related sub-commands' in ok('topic')      # no verb: the help


def test_unknown_command_or_verb_names_the_known_ones():
    result = ros2('nosuch')
    assert result.returncode == 2
    assert "invalid choice: 'nosuch'" in result.stderr
    assert all(f"'{c}'" in result.stderr for c in COMMANDS), result.stderr
    result = ros2('topic', 'nosuch')
    assert result.returncode == 2
    assert all(f"'{v}'" in result.stderr for v in ('list', 'info', 'echo', 'hz'))


def test_what_is_not_there_fails_clearly():
    """On an empty domain (this test's own): exit code 1 and a message, never a traceback."""
    assert 'Node not found' in fails('node', 'info', '/nosuch', '--spin-time', '0.5')
    assert 'Node not found' in fails('param', 'get', '/nosuch', 'x', '--spin-time', '0.5')
    assert 'Node not found' in fails('lifecycle', 'get', '/nosuch', '--spin-time', '0.5')
    assert "Unknown topic '/nosuch'" in fails('topic', 'info', '/nosuch', '--spin-time', '0.5')
    assert 'Could not determine the type' in fails('topic', 'echo', '/nosuch', '--spin-time',
                                                   '0.5')
    assert 'The passed message type is invalid' in fails(
        'topic', 'echo', '/nosuch', 'no_such_pkg/msg/Nothing', '--spin-time', '0.5')
    assert 'The passed action type is invalid' in fails(
        'action', 'send_goal', '/x', 'lambda_msgs/action/Nothing', '{}')
    assert 'Failed to populate message fields' in fails(
        'action', 'send_goal', '/x', 'lambda_msgs/action/FollowPath', '{no_field: 1}')
    assert 'Failed to populate field' in fails(
        'service', 'call', '/x', 'lambda_msgs/srv/ResetSimulator', '{use_home: [1, 2}')
    assert "No service '/nosuch' within 1 s" in fails(
        'service', 'call', '/nosuch', 'lambda_msgs/srv/ResetSimulator', '--timeout', '1')


def write_bag(path: pathlib.Path) -> dict:
    """An MCAP file written by the project's recorder's writer: 7 controller statuses over
    0.6 s and 3 states; returns what it holds."""
    from rclpy.serialization import serialize_message

    from lambda_msgs.msg import ControllerStatus, RobotState
    from lambda_recording.mcap_writer import McapRecordingWriter
    writer = McapRecordingWriter(path)
    writer.add_topic('/lambda/controller_status', 'lambda_msgs/msg/ControllerStatus')
    writer.add_topic('/lambda/ground_truth', 'lambda_msgs/msg/RobotState')
    t0 = 1_700_000_000_250_000_000
    for i in range(7):
        writer.write('/lambda/controller_status',
                     serialize_message(ControllerStatus(state_counter=i, mode=1)),
                     t0 + i * 100_000_000)
    for i in range(3):
        writer.write('/lambda/ground_truth', serialize_message(RobotState(counter=i)),
                     t0 + i * 100_000_000 + 50_000_000)
    writer.close()
    return {'start': t0, 'end': t0 + 600_000_000}


def test_bag_info_prints_the_counts_the_file_holds(tmp_path):
    path = tmp_path / 'run.mcap'
    held = write_bag(path)
    out = ok('bag', 'info', str(path))
    lines = out.splitlines()
    assert lines[0] == ''                       # rosbag2's layout begins with an empty line
    assert 'Files:             run.mcap' in lines
    assert 'Storage id:        mcap' in lines and 'ROS Distro:        jazzy' in lines
    assert 'Duration:          0.600000000s' in lines
    start = next(line for line in lines if line.startswith('Start:'))
    assert start.endswith(f"({held['start'] // 10**9}.{held['start'] % 10**9:09d})")
    assert 'Messages:          10' in lines
    assert ('Topic information: Topic: /lambda/controller_status | Type: '
            'lambda_msgs/msg/ControllerStatus | Count: 7 | Serialization Format: cdr') in lines
    assert (' ' * 19 + 'Topic: /lambda/ground_truth | Type: lambda_msgs/msg/RobotState | '
            'Count: 3 | Serialization Format: cdr') in lines
    assert re.search(r'^Bag size:          \d+\.\d KiB$', out, re.MULTILINE)
    assert ok('bag', 'info', str(path), '-t').split() == ['/lambda/controller_status',
                                                           '/lambda/ground_truth']
    # a folder (rosbag2's layout) holds its files
    assert 'Messages:          10' in ok('bag', 'info', str(tmp_path)).splitlines()


def test_bag_info_refuses_a_missing_or_damaged_file(tmp_path):
    assert 'does not exist' in fails('bag', 'info', str(tmp_path / 'none.mcap'))
    damaged = tmp_path / 'damaged.mcap'
    write_bag(tmp_path / 'whole.mcap')
    damaged.write_bytes((tmp_path / 'whole.mcap').read_bytes()[:300])
    assert 'damaged.mcap' in fails('bag', 'info', str(damaged))


def test_bag_play_plays_the_topics_asked_for(tmp_path):
    """Through the project's player: only the topic asked for, each of its messages."""
    path = tmp_path / 'run.mcap'
    write_bag(path)
    out = ok('bag', 'play', str(path), '--topics', '/lambda/ground_truth', '--rate', '4',
             '--wait-for-subscribers', '0')
    assert 'play: published /lambda/ground_truth: 3' in out
    assert '/lambda/controller_status' not in out


# --- against a running stack ---------------------------------------------------------------

@pytest.fixture(scope='module')
def stack(tmp_path_factory):
    """control_loop (ffrf plant, autostart off: unconfigured) and the trajectory node on a
    domain of their own; yields the environment the verbs run in."""
    import domain_coordinator
    log_dir = tmp_path_factory.mktemp('ros2_cli_stack')
    with domain_coordinator.domain_id() as domain:
        procs = Stack(log_dir, env={'ROS_DOMAIN_ID': str(domain)})
        try:
            procs.start_node('control_loop', 'plant_model:=ffrf', 'autostart:=false')
            procs.start_node('trajectory', f'cache_dir:={log_dir}')
            env = procs.env
            end = time.monotonic() + 180
            while True:        # both nodes discovered (their start takes long on a loaded host)
                names = ros2('node', 'list', env=env).stdout.split()
                if {'/control_loop', '/trajectory'} <= set(names):
                    break
                assert time.monotonic() < end and not procs.dead(), \
                    f'the stack did not come up: {names} {procs.dead()}\n' \
                    f"{procs.log_tail('control_loop')}\n{procs.log_tail('trajectory')}"
            yield env
        finally:
            codes = procs.stop()
    assert codes == {'control_loop': 0, 'trajectory': 0}, codes


def state(env) -> str:
    return ok('lifecycle', 'get', '/control_loop', env=env).strip()


@pytest.fixture
def active(stack):
    """The control loop active (configured and activated through the verbs if it is not)."""
    now = state(stack)
    if now != 'active [3]':
        if now == 'unconfigured [1]':
            ok('lifecycle', 'set', '/control_loop', 'configure', env=stack)
        ok('lifecycle', 'set', '/control_loop', 'activate', env=stack)
        assert state(stack) == 'active [3]'
    return stack


@pytest.mark.slow
def test_lifecycle_verbs_drive_the_control_loop(stack):
    assert ok('lifecycle', 'nodes', env=stack).split() == ['/control_loop']
    if state(stack) != 'unconfigured [1]':       # after the other tests (another order)
        if state(stack) == 'active [3]':
            ok('lifecycle', 'set', '/control_loop', 'deactivate', env=stack)
        ok('lifecycle', 'set', '/control_loop', 'cleanup', env=stack)
    assert state(stack) == 'unconfigured [1]'
    assert ok('lifecycle', 'get', env=stack).strip() == '/control_loop: unconfigured [1]'
    assert ok('lifecycle', 'list', 'control_loop', env=stack).splitlines() == [
        '- configure [1]', '\tStart: unconfigured', '\tGoal: configuring',
        '- shutdown [5]', '\tStart: unconfigured', '\tGoal: shuttingdown']
    refused = fails('lifecycle', 'set', '/control_loop', 'activate', env=stack)
    assert refused.splitlines() == ['Unknown transition requested, available ones are:',
                                    '- configure [1]', '- shutdown [5]']
    assert 'Node not found' in fails('lifecycle', 'get', '/trajectory', env=stack)  # unmanaged

    assert ok('lifecycle', 'set', '/control_loop', 'configure', env=stack) == \
        'Transitioning successful\n'
    assert state(stack) == 'inactive [2]'
    # configured: the robot reports, the controller is inactive
    status = yaml.safe_load(ok('topic', 'echo', '/lambda/controller_status', '--once',
                               env=stack).split('---')[0])
    assert status['mode'] == 4                              # MODE_INACTIVE
    assert ok('lifecycle', 'set', '/control_loop', '3', env=stack) == \
        'Transitioning successful\n'                        # activate, by its id
    assert state(stack) == 'active [3]'


@pytest.mark.slow
def test_topic_verbs(active):
    names = ok('topic', 'list', env=active).splitlines()
    assert '/lambda/sensors' in names and '/lambda/controller_status' in names
    assert '/lambda/sensors [lambda_msgs/msg/SensorSample]' in ok('topic', 'list', '-t',
                                                                  env=active).splitlines()
    count = ok('topic', 'list', '-c', env=active)
    assert re.fullmatch(r'\d+\n', count) and int(count) >= 10    # the stack's, /rosout, ...
    info = ok('topic', 'info', '/lambda/sensors', env=active).splitlines()
    assert info[:2] == ['Type: lambda_msgs/msg/SensorSample', 'Publisher count: 1']
    assert re.fullmatch(r'Subscription count: \d+', info[2])
    verbose = ok('topic', 'info', '/lambda/sensors', '-v', env=active)
    assert 'Node name: control_loop_publisher' in verbose and 'Reliability: RELIABLE' in verbose

    out = ok('topic', 'echo', '/lambda/controller_status', '--once', env=active)
    assert out.endswith('---\n') and out.count('---\n') == 1
    status = yaml.safe_load(out[:-len('---\n')])
    assert re.search(r'^mode: \d+$', out, re.MULTILINE)
    assert status['control_law'] == 'r-nlc' and status['mode'] in (0, 1, 3)  # hold, track, tare
    assert set(status['header']) == {'stamp', 'frame_id'} and len(status['force']) == 2
    csv = ok('topic', 'echo', '/lambda/controller_status', '--once', '--csv', env=active)
    assert len(csv.splitlines()) == 1 and ',r-nlc,ekf,' in csv
    field = ok('topic', 'echo', '/lambda/ground_truth_monitor', '--once', '--field',
               'tip_position', env=active)
    assert set(yaml.safe_load(field.split('---')[0])) == {'x', 'y', 'z'}

    hz = Running('topic', 'hz', '/lambda/controller_status', '--window', '50', env=active)
    try:
        rate = hz.wait_for(r'^average rate: ')
        stats = hz.wait_for(r'min:')
    finally:
        assert hz.interrupt() == 0
    assert re.fullmatch(r'average rate: \d+\.\d{3}\n', rate), rate
    assert re.fullmatch(r'\tmin: \d+\.\d{3}s max: \d+\.\d{3}s std dev: \d+\.\d{5}s window: '
                        r'\d+\n', stats), stats
    assert 0 < int(stats.split('window: ')[1]) <= 50
    assert float(rate.split()[-1]) > 0


@pytest.mark.slow
def test_node_verbs(active):
    names = ok('node', 'list', env=active).splitlines()
    assert '/control_loop' in names and '/trajectory' in names
    assert not any(n.startswith('/_') for n in names)            # the verbs' own nodes hidden
    assert any(n.startswith('/_ros2cli_node_list_')            # -a: itself among them
               for n in ok('node', 'list', '-a', env=active).split())
    info = ok('node', 'info', '/trajectory', env=active).splitlines()
    assert info[0] == '/trajectory'
    assert [line for line in info if line.startswith('  ') and not line.startswith('    ')] \
        == ['  Subscribers:', '  Publishers:', '  Service Servers:', '  Service Clients:',
            '  Action Servers:', '  Action Clients:']
    servers = info[info.index('  Action Servers:') + 1]
    assert servers == '    /lambda/follow_path: lambda_msgs/action/FollowPath'
    assert '    /lambda/reference: lambda_msgs/msg/ReferenceChunk' in info     # a publisher
    loop = ok('node', 'info', 'control_loop', env=active).splitlines()
    assert '    /lambda/reset: lambda_msgs/srv/ResetSimulator' in loop
    assert '    /control_loop/get_state: lifecycle_msgs/srv/GetState' in loop


@pytest.mark.slow
def test_param_verbs(active):
    assert ok('param', 'get', '/control_loop', 'stop_time', env=active) == \
        'Double value is: 0.5\n'
    assert ok('param', 'get', 'control_loop', 'watchdog_timeout', env=active) == \
        'Double value is: 0.005\n'
    assert ok('param', 'get', '/control_loop', 'plant_model', env=active) == \
        'String value is: ffrf\n'
    assert ok('param', 'get', '/control_loop', 'autostart', '--hide-type', env=active) == \
        'False\n'
    assert 'Parameter not set' in fails('param', 'get', '/control_loop', 'nosuch', env=active)

    read_only = fails('param', 'set', '/control_loop', 'plant_model', 'exact', env=active)
    assert read_only.startswith('Setting parameter failed: ') and 'read-only' in read_only
    assert '    Read only: true' in ok('param', 'describe', '/control_loop', 'plant_model',
                                      env=active).splitlines()
    refused = fails('param', 'set', '/control_loop', 'stop_time', '100.0', env=active)
    assert refused.startswith('Setting parameter failed: ') and 'out of range' in refused
    assert 'Setting parameter failed: ' in fails('param', 'set', '/control_loop', 'stop_time',
                                                 'text', env=active)          # wrong type
    assert ok('param', 'set', '/control_loop', 'stop_time', '0.7', env=active) == \
        'Set parameter successful\n'
    assert ok('param', 'get', '/control_loop', 'stop_time', env=active) == \
        'Double value is: 0.7\n'
    ok('param', 'set', '/control_loop', 'stop_time', '0.5', env=active)

    # the law's gains: shown as designed once configured, set at runtime, refused with the reason
    designed = ok('param', 'get', '/control_loop', 'kp', env=active)
    assert designed.startswith('Double values are: ') and 'nan' not in designed
    assert ok('param', 'set', '/control_loop', 'kp', '[1500.0, 1500.0, -1700.0]',
              env=active) == 'Set parameter successful\n'
    assert '[1500.0, 1500.0, -1700.0]' in ok('param', 'get', '/control_loop', 'kp', env=active)
    refused = fails('param', 'set', '/control_loop', 'kd', '[1.0]', env=active)
    assert refused.startswith('Setting parameter failed: ') and 'takes 3 values, got 1' in refused
    designed_list = designed[designed.index('['):designed.rindex(']') + 1]
    ok('param', 'set', '/control_loop', 'kp', designed_list, env=active)      # as it was

    described = ok('param', 'describe', '/control_loop', 'stop_time', env=active).splitlines()
    assert described[:2] == ['Parameter name: stop_time', '  Type: double']
    assert described[2].startswith('  Description: s of the smooth stop')
    assert described[3:] == ['  Constraints:', '    Min value: 0.05', '    Max value: 10.0']
    listed = ok('param', 'list', '/control_loop', env=active).splitlines()
    assert '  stop_time' in listed and listed == sorted(listed)
    typed = ok('param', 'list', '/control_loop', '--param-type', env=active).splitlines()
    assert '  stop_time (type: double)' in typed and '  cpu_affinity (type: integer array)' \
        in typed
    dumped = yaml.safe_load(ok('param', 'dump', '/control_loop', env=active))
    params = dumped['/control_loop']['ros__parameters']
    assert params['plant_model'] == 'ffrf' and params['autostart'] is False
    assert params['stop_time'] == 0.5 and params['cpu_affinity'] == [-1]
    assert [line.strip() for line in listed] == sorted(params)


@pytest.mark.slow
def test_service_verbs(active):
    names = ok('service', 'list', env=active).splitlines()
    assert '/lambda/reset' in names and '/control_loop/get_state' in names
    assert not any('/_action/' in n for n in names)                  # hidden
    assert '/lambda/reset [lambda_msgs/srv/ResetSimulator]' in ok(
        'service', 'list', '-t', env=active).splitlines()
    out = ok('service', 'call', '/lambda/reset', 'lambda_msgs/srv/ResetSimulator',
             '{use_home: true}', env=active)
    assert 'requester: making request: lambda_msgs.srv.ResetSimulator_Request(use_home=True' \
        in out
    assert 'response:\nlambda_msgs.srv.ResetSimulator_Response(success=True' in out
    # a refused request: its answer says why
    out = ok('service', 'call', '/lambda/reset', 'lambda_msgs/srv/ResetSimulator',
             '{use_home: false, sled_position: [5.0, -5.0]}', env=active)
    assert 'ResetSimulator_Response(success=False' in out


def tip(env) -> tuple:
    out = ok('topic', 'echo', '/lambda/ground_truth_monitor', '--once', '--field',
             'tip_position', env=env)
    p = yaml.safe_load(out.split('---')[0])
    return p['x'], p['y']


@pytest.mark.slow
def test_action_verbs_move_the_robot(active):
    assert ok('action', 'list', env=active).splitlines() == ['/lambda/follow_path']
    assert ok('action', 'list', '-t', env=active).splitlines() == [
        '/lambda/follow_path [lambda_msgs/action/FollowPath]']
    assert ok('action', 'info', '/lambda/follow_path', env=active).splitlines() == [
        'Action: /lambda/follow_path', 'Action clients: 0', 'Action servers: 1',
        '    /trajectory']

    ok('service', 'call', '/lambda/reset', 'lambda_msgs/srv/ResetSimulator', env=active)
    start = tip(active)                          # at home, where the line starts
    result = ros2('action', 'send_goal', '/lambda/follow_path', 'lambda_msgs/action/FollowPath',
                  '{path_name: line}', '--feedback', env=active, timeout=300)
    out = result.stdout
    assert result.returncode == 0, out + result.stderr
    assert out.startswith('Waiting for an action server to become available...\n'
                          'Sending goal:\n     path_name: line\n')
    assert re.search(r'^Goal accepted with ID: [0-9a-f]{32}$', out, re.MULTILINE)
    assert re.search(r'^Feedback:\n    progress: ', out, re.MULTILINE)
    assert out.rstrip().endswith('Goal finished with status: SUCCEEDED')
    # ros2cli's layout: the first line of the YAML indented, the others not
    outcome = yaml.safe_load(out[out.index('Result:\n') + len('Result:\n'):
                                 out.index('Goal finished with status')].strip())
    assert outcome['success'] is True and outcome['message'] == ''
    assert outcome['peak_force_n'] > 0 and outcome['rms_error_mm'] < 5.0
    end = tip(active)
    assert abs(end[0] - start[0]) + abs(end[1] - start[1]) > 0.05    # m: the line moved it

    # from there the line does not start at the tip: refused, said so, exit code 1
    result = ros2('action', 'send_goal', '/lambda/follow_path', 'lambda_msgs/action/FollowPath',
                  '{path_name: line}', env=active, timeout=300)
    assert result.returncode == 1
    assert 'Goal finished with status: ABORTED' in result.stdout
    assert "from the start of path ''line''" in result.stdout


@pytest.mark.slow
def test_bag_record_through_the_recorder(active, tmp_path):
    bag = tmp_path / 'run1'
    recording = Running('bag', 'record', '-o', str(bag), '--topics',
                        '/lambda/controller_status', env=active)
    recording.wait_for(r'\[recorder\]: recording /lambda/controller_status', 'stderr')
    time.sleep(3.0)
    assert recording.interrupt() == 0
    counts = re.search(r'messages received per topic: /lambda/controller_status: (\d+)',
                       recording.rest())
    assert counts and int(counts[1]) > 0
    assert (bag / 'run1_0.mcap').is_file()
    assert (f'Topic information: Topic: /lambda/controller_status | Type: '
            f'lambda_msgs/msg/ControllerStatus | Count: {counts[1]} | Serialization Format: '
            'cdr') in ok('bag', 'info', str(bag)).splitlines()
    assert "Output folder '" in fails('bag', 'record', '-o', str(bag), env=active)
