"""Every node starts through `ros2 run`, answers on its interface, and exits cleanly (code 0)
on SIGINT with its DDS participant deleted; bad parameters are refused at start-up naming the
key, a missing or malformed parameter file with an error."""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
from collections import Counter

import pytest
import rclpy
import rclpy.task
from std_msgs.msg import Header

from lambda_common.topics import (
    COMMAND_TOPIC,
    FOLLOW_PATH_ACTION,
    GROUND_TRUTH_MONITOR_TOPIC,
    GROUND_TRUTH_TOPIC,
    REFERENCE_TOPIC,
    SENSOR_TOPIC,
)
from lambda_recording.play import read_messages
from lambda_recording.run_analysis import recorder_statistics
from ros_helpers import ros2_run, ros_context, wait_for
from stack import report

ROS2 = shutil.which('ros2')
pytestmark = pytest.mark.skipif(ROS2 is None, reason='no ros2 command (source tools/env.sh)')


def start(*args, **kw):
    return subprocess.Popen([ROS2, 'run', *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kw)


def stop(proc, timeout=60):
    """SIGINT, then the exit code and output (``exit_code_and_output``)."""
    proc.send_signal(signal.SIGINT)
    return exit_code_and_output(proc, timeout)


def exit_code_and_output(proc, timeout=60):
    """The exit code and output of a process asked to stop; one still running after
    ``timeout`` s hangs (a loaded machine has held a clean shutdown past 15 s)."""
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        pytest.fail(f'did not exit on SIGINT:\n{out}')
    return proc.returncode, out


@pytest.mark.slow
@pytest.mark.parametrize('executable', [('lambda_robot_sim', 'simulator', 'plant_model:=ffrf'),
                                        ('lambda_control_loop', 'control_loop',
                                         'plant_model:=ffrf'),
                                        ('lambda_bringup', 'live_view', 'port:={free}')])
@pytest.mark.parametrize('after', [0.1, 0.3, 0.5, 1.0])
def test_a_signal_during_start_up_ends_the_node(executable, after):
    """SIGINT at any moment of the start-up ends the node, once: exit code 0, or the
    interpreter's own end (KeyboardInterrupt, or killed by the signal) when it came before the
    executable's entry point took the signals (lambda_common.early), inside Python's or the
    entry script's own imports, never in the stack's code."""
    package, name, parameter = executable
    with socket.socket() as sock:             # a port nobody listens on (the live view's)
        sock.bind(('127.0.0.1', 0))
        free = sock.getsockname()[1]
    proc = start(package, name, '--ros-args', '-p', parameter.format(free=free),
                 start_new_session=True)
    time.sleep(after)
    os.killpg(proc.pid, signal.SIGINT)
    code, out = exit_code_and_output(proc)
    raised = [line for line in out.splitlines() if line.lstrip().startswith('File "')]
    # frames in the stack's modules (the generated entry script, lambda_*/lib/..., is not one)
    ours = [line for line in raised if '/lambda_' in line and '.py"' in line]
    report('SIGINT during start-up', executable=name, after_s=after, exit_code=code,
           traceback_frames=len(raised))
    assert code in (0, 1, -signal.SIGINT), out[-2000:]
    assert code == 0 or not ours, out[-2000:]


@pytest.fixture
def graph():
    with ros_context() as ctx:
        node = rclpy.create_node('probe', context=ctx)
        yield node
        node.destroy_node()


def test_simulator_publishes_state_and_stops(graph):
    proc = start('lambda_robot_sim', 'simulator')
    try:
        assert wait_for(lambda: graph.count_publishers(SENSOR_TOPIC) >= 1, 30)
        assert wait_for(lambda: graph.count_publishers(GROUND_TRUTH_TOPIC) >= 1, 30)
    finally:
        code, out = stop(proc)
    assert code == 0, out


def test_controller_and_trajectory_answer_and_stop(graph, tmp_path):
    ctl = start('lambda_controller', 'controller')
    trj = start('lambda_controller', 'trajectory', '--ros-args', '-p',
                f'cache_dir:={tmp_path}')
    from rclpy.action import ActionClient

    from lambda_msgs.action import FollowPath
    client = ActionClient(graph, FollowPath, FOLLOW_PATH_ACTION)
    try:
        assert wait_for(lambda: graph.count_publishers(COMMAND_TOPIC) >= 1, 40)
        assert wait_for(lambda: graph.count_subscribers(SENSOR_TOPIC) >= 1, 40)
        assert wait_for(lambda: graph.count_subscribers(GROUND_TRUTH_MONITOR_TOPIC) >= 1, 40)
        assert wait_for(client.server_is_ready, 40)
    finally:
        results = [stop(ctl), stop(trj)]
    for code, out in results:
        assert code == 0, out


def test_a_goal_waits_until_the_controller_and_the_recorder_hear_the_references(tmp_path):
    """A controller that reports HOLD but has no reference reader matched (a node's endpoints
    are discovered one by one): the goal is refused with the reason, not streamed to nobody.
    With a 'controller' node reading the references, the goal still waits for the recorder
    named in recorder_nodes (a recording must hold the whole goal); once a 'recorder' node
    reads them too, the same goal passes that check (and is refused by the next one: the tip
    it reports is not at the path's start)."""
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor

    from lambda_common.stamps import to_stamp
    from lambda_common.topics import CONTROLLER_STATUS_TOPIC, reference_qos, slow_qos
    from lambda_msgs.action import FollowPath
    from lambda_msgs.msg import ControllerStatus, ReferenceChunk
    trj = start('lambda_controller', 'trajectory', '--ros-args', '-p', f'cache_dir:={tmp_path}',
                '-p', 'feedforward:=rigid', '-p', 'controller_ready_timeout:=3.0',
                '-p', 'recorder_nodes:=[recorder]')
    with ros_context() as ctx:
        status_node = rclpy.create_node('status_only', context=ctx)
        status_pub = status_node.create_publisher(ControllerStatus, CONTROLLER_STATUS_TOPIC,
                                                  slow_qos())
        status_node.create_timer(0.02, lambda: status_pub.publish(ControllerStatus(
            header=Header(stamp=to_stamp(time.time())), mode=ControllerStatus.MODE_HOLD)))
        client = ActionClient(status_node, FollowPath, FOLLOW_PATH_ACTION)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(status_node)

        def follow() -> str:
            """The goal's result message. A goal request sent while the server has not yet
            matched this client's reply reader goes unanswered (docs/known-issues.md, "A
            service request can go unanswered"): sent again after 10 s, when a goal that did
            arrive has ended (refused after controller_ready_timeout)."""
            for _ in range(3):
                goal = client.send_goal_async(FollowPath.Goal(path_name='line'))
                executor.spin_until_future_complete(goal, timeout_sec=10)
                if goal.done():
                    break
            assert goal.done() and goal.result().accepted
            result = goal.result().get_result_async()
            executor.spin_until_future_complete(result, timeout_sec=60)
            assert result.done()
            return result.result().result.message
        try:
            assert wait_for(client.server_is_ready, 40)
            unheard = follow()
            heard_by = []
            for name in ('controller', 'recorder'):
                reader = rclpy.create_node(name, context=ctx)
                reader.create_subscription(ReferenceChunk, REFERENCE_TOPIC, lambda _: None,
                                           reference_qos())
                executor.add_node(reader)
                executor.spin_until_future_complete(rclpy.task.Future(), timeout_sec=1.0)
                heard_by.append(follow())
            unrecorded, heard = heard_by
        finally:
            code, out = stop(trj)
            client.destroy()
            executor.shutdown(timeout_sec=1.0)
            status_node.destroy_node()
    assert 'the controller does not hear the references' in unheard, unheard
    assert 'the recorder does not hear the references (no reader of recorder' in unrecorded, \
        unrecorded
    assert 'does not hear' not in heard and 'from the start of path' in heard, heard
    assert code == 0, out


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGKILL])
def test_control_loop_publishes_commands_and_ends_with_its_publisher(graph, sig):
    """The in-process loop's topics come from its publisher process; SIGINT ends both (exit
    code 0), and when the loop's process is killed its publisher ends by itself (pipe closed):
    no process of the group is left either way."""
    proc = start('lambda_control_loop', 'control_loop', '--ros-args', '-p',
                 'plant_model:=ffrf', start_new_session=True)
    try:
        assert wait_for(lambda: graph.count_publishers(SENSOR_TOPIC) >= 1
                        and graph.count_publishers(COMMAND_TOPIC) >= 1
                        and graph.count_subscribers(REFERENCE_TOPIC) >= 1, 40)
        # nothing subscribes to the robot's input: the loop reads its driver directly
        assert graph.count_subscribers(SENSOR_TOPIC) == 0
        assert graph.count_subscribers(COMMAND_TOPIC) == 0
    finally:
        if sig == signal.SIGINT:
            code, out = stop(proc)
        else:
            proc.kill()
            code, out = proc.wait(), ''
    if sig == signal.SIGINT:
        assert code == 0, out
    assert wait_for(lambda: not _group_alive(proc.pid), 20), 'the publisher process was left'


@pytest.mark.parametrize('count_lost', [False, True])
def test_recorder_writes_its_file_on_sigint(tmp_path, count_lost):
    out_file = tmp_path / 'run.mcap'
    proc = start('lambda_recording', 'record', '--ros-args', '-p', f'output:={out_file}',
                 '-p', f'count_lost_messages:={str(count_lost).lower()}')
    assert wait_for(lambda: (tmp_path / 'run.mcap.tmp').exists(), 30)
    time.sleep(0.5)
    code, out = stop(proc)
    assert code == 0, out
    assert out_file.exists() and not (tmp_path / 'run.mcap.tmp').exists()
    assert 'messages received per topic' in out
    # the middleware's loss events are counted only on request (they can deadlock the recorder)
    assert ('lost (middleware events): 0' in out) == count_lost
    assert ('messages_lost' in recorder_statistics(out_file)) == count_lost


def test_recorder_takes_its_backlog_before_it_closes(tmp_path):
    """A burst the recorder has not taken yet when SIGINT comes (what a recorder starved on a
    loaded machine holds in the middleware), delivered with a pause after the stop request (a
    reliable writer repairs what a reader missed at its next heartbeat, 100 ms): every message
    of it is in the file (the sender stays alive until the recorder has ended, so the reliable
    streams are whole in the middleware). The drain ends once the recorder has been idle for
    0.5 s; its time bound is set far above the default (2 s) here, which a starved recorder
    can need all of for this burst (16 MB: 5675 of the 8000 messages in 2 s once with a CPU
    hog beside the test suite)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    topics = [f'/drain_test_{i}' for i in range(8)]
    out_file = tmp_path / 'run.mcap'
    proc = start('lambda_recording', 'record', '--ros-args', '-p', f'output:={out_file}',
                 '-p', f'topics:={json.dumps(topics)}', '-p', 'drain_time:=30.0')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    with ros_context() as ctx:
        node = rclpy.create_node('burst', context=ctx)
        pubs = [node.create_publisher(String, t, qos) for t in topics]
        try:
            assert wait_for(lambda: all(p.get_subscription_count() >= 1 for p in pubs), 40)
            time.sleep(0.5)                          # the writers' side of every match
            message = String(data='x' * 2000)
            for i in range(1000):
                if i == 100:
                    proc.send_signal(signal.SIGINT)
                    time.sleep(0.2)                  # two heartbeats without a message
                for p in pubs:
                    p.publish(message)
            code, out = exit_code_and_output(proc)
        finally:
            node.destroy_node()
    assert code == 0, out
    counts = Counter(m[0] for m in read_messages(out_file)[0])
    assert counts == dict.fromkeys(topics, 1000), out


@pytest.mark.parametrize('args, key', [
    (['--ros-args', '-p', 'lockstep_timeout:=0.0'], 'lockstep_timeout'),
    (['--ros-args', '-p', 'clock_mode:=warp'], 'clock_mode'),
    (['--ros-args', '-p', 'colour:=red'], 'colour'),
])
def test_bad_parameters_are_refused_naming_the_key(args, key):
    result = ros2_run('lambda_robot_sim', 'simulator', *args)
    assert result.returncode == 2
    assert key in result.stderr


@pytest.mark.parametrize('args, key', [
    (['--ros-args', '-p', 'clock_mode:=warp'], 'clock_mode'),
    (['--ros-args', '-p', 'control_law:=bang-bang'], 'control_law'),
    (['--ros-args', '-p', 'loop_priority:=120'], 'loop_priority'),
])
def test_bad_control_loop_parameters_are_refused_naming_the_key(args, key):
    result = ros2_run('lambda_control_loop', 'control_loop', *args)
    assert result.returncode == 2
    assert key in result.stderr and 'Traceback' not in result.stderr


def test_bad_parameter_file_is_refused(tmp_path):
    bad = tmp_path / 'params.yaml'
    bad.write_text('controller:\n  ros__parameters:\n    control_law: mpc\n')
    result = ros2_run('lambda_controller', 'controller', '--ros-args', '--params-file', str(bad))
    assert result.returncode == 2 and 'control_law' in result.stderr


def test_bad_robot_parameter_file_is_refused(tmp_path):
    bad = tmp_path / 'robot.yaml'
    bad.write_text('arm1: {length: -1}\n')
    result = ros2_run('lambda_robot_sim', 'simulator', '--ros-args', '-p',
                      f'robot_parameters:={bad}')
    assert result.returncode == 2 and 'robot_parameters' in result.stderr


def _robot_file(tmp_path, section, key, value):
    import yaml

    from lambda_dynamics.parameters import DEFAULT_PATH
    data = yaml.safe_load(DEFAULT_PATH.read_text())
    node = data
    for part in section.split('.'):
        node = node[part]
    node[key] = value
    path = tmp_path / 'robot.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('section, key, value', [
    ('sleds', 'mass', -2.0),                   # negative mass
    ('arm1', 'tip_mass', -0.1),
    ('models.reduced', 'arm1_modes', 0),       # zero modes where the controllers need one
    ('models.plant', 'arm1_modes', 0),
    ('simulation', 'step', 0.0),
    ('sleds', 'force_limit', 'strong'),        # wrong type
    ('section', 'youngs_moduls', 7e10),        # unknown (misspelt) key
])
def test_invalid_robot_parameter_files_are_refused_naming_the_key(tmp_path, section, key, value):
    path = _robot_file(tmp_path, section, key, value)
    for package, executable in (('lambda_robot_sim', 'simulator'),
                                ('lambda_controller', 'controller')):
        result = ros2_run(package, executable, '--ros-args', '-p', f'robot_parameters:={path}')
        assert result.returncode == 2, result.stderr
        assert f'{section.split(".")[-1]}.{key}' in result.stderr


@pytest.mark.parametrize('text, key', [
    ('simulator:\n  ros__parameters:\n    lockstep_timeout: 0.0\n', 'lockstep_timeout'),
    ('simulator:\n  ros__parameters:\n    lockstep_timeout: fast\n', 'lockstep_timeout'),  # type
    ('simulator:\n  ros__parameters:\n    watchdog_timeout: -1.0\n', 'watchdog_timeout'),
    ('simulator:\n  ros__parameters:\n    lockstep_timeout: 0.1\n    colour: red\n', 'colour'),
])
def test_invalid_node_parameter_files_are_refused_naming_the_key(tmp_path, text, key):
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    result = ros2_run('lambda_robot_sim', 'simulator', '--ros-args', '--params-file', str(path))
    assert result.returncode == 2 and key in result.stderr, result.stderr


@pytest.mark.parametrize('text', [
    None, 'simulator:\n  ros__parameters:\n    lockstep_timeout: [1\n'])
def test_missing_or_malformed_parameter_file_is_refused(tmp_path, text):
    path = tmp_path / 'params.yaml'
    if text is not None:
        path.write_text(text)
    result = ros2_run('lambda_robot_sim', 'simulator', '--ros-args', '--params-file', str(path))
    assert result.returncode == 2, result.stderr
    assert str(path) in result.stderr and 'Traceback' not in result.stderr, result.stderr


# Runs a node's main() in this interpreter, sends itself SIGINT once the node is up and prints
# the Fast DDS participant threads seen while running and after main() returned.
PARTICIPANT_SCRIPT = textwrap.dedent('''
    import importlib, json, os, signal, sys, threading, time
    def participant_threads():
        names = []
        for task in os.listdir('/proc/self/task'):
            try:
                names.append(open(f'/proc/self/task/{task}/comm').read().strip())
            except OSError:
                pass
        return sorted(n for n in names if n.startswith('dds.udp'))
    running = []
    def interrupt():
        time.sleep(4.0)
        running.extend(participant_threads())
        os.kill(os.getpid(), signal.SIGINT)
    threading.Thread(target=interrupt, daemon=True).start()
    code = importlib.import_module(sys.argv[1]).main(['node', '--ros-args', *sys.argv[2:]])
    print(json.dumps({'code': code, 'running': running, 'after': participant_threads()}))
''')


@pytest.mark.parametrize('module, args', [
    ('lambda_robot_sim.simulator_node', []),
    ('lambda_controller.controller_node', []),
    ('lambda_controller.trajectory_node', []),
    ('lambda_recording.record', ['output:=recording.mcap']),
    ('lambda_control_loop.control_loop_node', ['plant_model:=ffrf']),
])
def test_node_ends_with_its_participant_deleted(tmp_path, module, args):
    """Left to the exit handlers, Fast DDS deletes a live participant in a destructor that can
    deadlock (a node then hangs after SIGINT); main() must have deleted it already."""
    params = [a for p in args for a in ('-p', p)]
    result = subprocess.run([sys.executable, '-c', PARTICIPANT_SCRIPT, module, *params],
                            capture_output=True, text=True, timeout=60, cwd=tmp_path)
    seen = json.loads(result.stdout.strip().splitlines()[-1])
    assert seen['code'] == 0, result.stderr
    assert seen['running']                      # the check can see a participant
    assert seen['after'] == [], seen
