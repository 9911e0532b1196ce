"""Robot and controller on two hosts: two network namespaces, DDS over UDP between them.

The simulator (and the recorder, like a logging computer next to the robot) runs in namespace
'robot', controller and trajectory in 'control'. Shared memory, which would bypass the link, is
switched off (FASTDDS_BUILTIN_TRANSPORTS=UDPv4); discovery range SUBNET so that the namespaces
find each other. The only addresses are loopback and the test's own 10.231.7.0/24 and
10.231.9.0/24. Needs root (ip netns); skips otherwise.

* lockstep over a veth pair: the line path tracks as on one host (the offline closed loop);
* real time over a link that delays every packet 1 ms and drops 1 % (tests/link_emulator.py; the
  kernel here has no netem): deadline misses, latency and tracking error are measured, forces
  stay finite and within the limit, and when the link is then cut the robot's watchdog ramps the
  forces to zero and the controller stops commanding.
"""
import contextlib
import json
import math
import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import uuid

import pytest
import yaml

from lambda_common.stamps import to_seconds
from lambda_common.topics import COMMAND_TOPIC, GROUND_TRUTH_TOPIC, REFERENCE_TOPIC, SENSOR_TOPIC
from lambda_dynamics.parameters import default_parameters
from lambda_msgs.msg import RobotState
from lambda_recording.run_analysis import analyse_recording, read_topics
from stack import FORCE_LIMIT, ROS2, Stack, report

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(ROS2 is None, reason='no ros2 command (source tools/env.sh)')]

ACROSS_HOSTS = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
LINK_EMULATOR = pathlib.Path(__file__).resolve().parents[1] / 'link_emulator.py'
RAMP_SAMPLES = 20               # lambda.yaml: watchdog_ramp_time 20 ms at 1 kHz


def ip(*args, check=True):
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check)


def in_namespace(ns: str) -> tuple:
    """The command prefix that runs a command in network namespace ``ns``."""
    return ('ip', 'netns', 'exec', ns)


@pytest.fixture
def hosts():
    """Two empty network namespaces (robot, control) with loopback up; removed afterwards."""
    tag = uuid.uuid4().hex[:6]
    robot, control = f'lr_robot_{tag}', f'lr_ctl_{tag}'
    if shutil.which('ip') is None:
        pytest.skip('needs iproute2 (ip) for network namespaces')
    if os.geteuid() != 0 or ip('netns', 'add', robot, check=False).returncode != 0:
        pytest.skip('needs root to create network namespaces (ip netns add)')
    try:
        ip('netns', 'add', control)
        for ns in (robot, control):
            ip('-n', ns, 'link', 'set', 'lo', 'up')
        yield robot, control
    finally:        # the processes in them are this test's children, stopped by Stack.stop
        for ns in (robot, control):
            ip('netns', 'del', ns, check=False)


def join_by_veth(robot: str, control: str) -> None:
    """A veth pair: robot 10.231.7.1, control 10.231.7.2, with the route for SPDP multicast."""
    tag = uuid.uuid4().hex[:6]
    ip('link', 'add', f'va{tag}', 'type', 'veth', 'peer', 'name', f'vb{tag}')
    for ns, dev, host in ((robot, f'va{tag}', 1), (control, f'vb{tag}', 2)):
        ip('link', 'set', dev, 'netns', ns)
        ip('-n', ns, 'addr', 'add', f'10.231.7.{host}/24', 'dev', dev)
        ip('-n', ns, 'link', 'set', dev, 'up', 'multicast', 'on')
        ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)


@contextlib.contextmanager
def emulated_link(robot: str, control: str, delay_ms: float, loss: float):
    """The link emulator between the namespaces (robot 10.231.9.1, control 10.231.9.2); yields
    (process, statistics), the statistics filled in when the link is taken down."""
    if not os.path.exists('/dev/net/tun'):
        pytest.skip('no /dev/net/tun for the link emulator')
    proc = subprocess.Popen([sys.executable, str(LINK_EMULATOR), robot, '10.231.9.1', control,
                             '10.231.9.2', '--delay-ms', str(delay_ms), '--loss', str(loss)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    statistics = {}
    try:
        assert proc.stdout.readline().strip() == 'ready', proc.stderr.read()
        yield proc, statistics
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
        statistics.update(json.loads(out.strip().splitlines()[-1]) if out.strip() else
                          {'error': err})


# Sent from the control namespace, as an operator there would: waits until the simulator,
# controller, trajectory and recorder have all matched, sends the goal, prints the result.
GOAL_SCRIPT = textwrap.dedent('''
    import json, sys, time
    import rclpy
    from rclpy.action import ActionClient
    from lambda_common.topics import FOLLOW_PATH_ACTION, REFERENCE_TOPIC, SENSOR_TOPIC
    from lambda_common.process import end_ros
    from lambda_msgs.action import FollowPath
    rclpy.init()
    node = rclpy.create_node('goal_sender')
    client = ActionClient(node, FollowPath, FOLLOW_PATH_ACTION)

    def matched():
        return (client.server_is_ready() and node.count_publishers(SENSOR_TOPIC) >= 1
                and node.count_subscribers(SENSOR_TOPIC) >= 2      # controller and recorder
                and node.count_subscribers(REFERENCE_TOPIC) >= 2)

    end = time.monotonic() + 90
    while time.monotonic() < end and not matched():
        rclpy.spin_once(node, timeout_sec=0.1)
    if not matched():
        sys.exit('the two sides did not discover each other in 90 s')
    end = time.monotonic() + 2.0                 # the matching of every endpoint pair
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    goal = client.send_goal_async(FollowPath.Goal(path_name=sys.argv[1]))
    rclpy.spin_until_future_complete(node, goal, timeout_sec=30)
    if not goal.done() or not goal.result().accepted:
        sys.exit('goal not accepted within 30 s')
    result = goal.result().get_result_async()
    rclpy.spin_until_future_complete(node, result, timeout_sec=180)
    if not result.done():
        sys.exit('no result within 180 s')
    r = result.result().result
    print(json.dumps({k: getattr(r, k) for k in ('success', 'message', 'rms_error_mm',
                                                 'max_error_mm', 'peak_force_n')}), flush=True)
    client.destroy()
    node.destroy_node()
    end_ros()
''')


def start_across(stack: Stack, robot: str, control: str, record: pathlib.Path, lockstep: bool,
                 loop_reliability: str = 'auto', robot_parameters: str = ''):
    """Simulator and recorder in ``robot``, controller and trajectory in ``control``
    (``robot_parameters``: a robot.yaml for all three, default the package's)."""
    sim_time = ('use_sim_time:=true',) if lockstep else ()
    params = (f'robot_parameters:={robot_parameters}',) if robot_parameters else ()
    in_robot, in_control = in_namespace(robot), in_namespace(control)
    reliability = f'loop_reliability:={loop_reliability}'
    # the ffrf plant: the supervisor's timing shows in the forces exactly, 1 kHz holds anywhere
    # lockstep: a wall-clock timeout long enough that no command is stepped past on a loaded
    # machine, and a goal start far enough ahead that a loaded trajectory node's first chunk
    # is never late (the run must be deterministic: it is compared with the offline loop)
    stack.start_node('simulator', 'plant_model:=ffrf',
                     f"clock_mode:={'lockstep' if lockstep else 'realtime'}",
                     *(('lockstep_timeout:=1.0',) if lockstep else ()),
                     reliability, *params, prefix=in_robot)
    # stopped with the others, the recorder takes its backlog (a loaded machine leaves it
    # seconds behind; the references are reliable and must be recorded whole) once they are gone
    stack.start_node('recorder', f'output:={record}', 'drain_time:=20.0', *sim_time,
                     prefix=in_robot)
    stack.start_node('controller', *sim_time, *(('state_timeout:=1.0',) if lockstep else ()),
                     reliability, *params, prefix=in_control)
    # in lockstep on the SingleThreadedExecutor, as the experiment runner does (README: an
    # EventsExecutor action server left a lockstep goal unanswered in some runs)
    stack.start_node('trajectory', *sim_time,
                     *(('executor:=single', 'start_delay:=2.0') if lockstep else ()),
                     f'cache_dir:={stack.log_dir}', *params, prefix=in_control)


def follow_path(control: str, path: str) -> dict:
    done = subprocess.run([*in_namespace(control), sys.executable, '-c', GOAL_SCRIPT, path],
                          capture_output=True, text=True, timeout=240,
                          env=dict(os.environ, **ACROSS_HOSTS))
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_lockstep_across_two_hosts_matches_one_host(hosts, tmp_path):
    from offline import offline_metrics
    robot, control = hosts
    join_by_veth(robot, control)
    stack = Stack(tmp_path, env=ACROSS_HOSTS)
    # ideal sensors: on the ffrf plant the tracking error is of the size of the sensor noise,
    # and the goal starts at another robot time than offline (other noise samples)
    ideal = default_parameters().with_overrides({'sensors.ideal': True})
    robot_file = tmp_path / 'robot_ideal_sensors.yaml'
    robot_file.write_text(yaml.safe_dump(ideal.data))
    try:
        start_across(stack, robot, control, tmp_path / 'run.mcap', lockstep=True,
                     robot_parameters=str(robot_file))
        result = follow_path(control, 'line')
    finally:
        stack.stop()
    offline = offline_metrics('line', 'r-nlc', 'ffrf', ideal)
    report('two hosts lockstep', **result, offline_rms_mm=offline['rms_error_mm'],
           offline_max_mm=offline['max_error_mm'])
    assert result['success'], result['message']
    # the same run as offline: the largest error agrees (the action's from the 100 Hz monitor,
    # the offline one from every sample), and so does the RMS unless the trajectory node lost
    # monitor samples (it says how many; a loaded machine, the RMS then over fewer samples)
    assert result['max_error_mm'] == pytest.approx(offline['max_error_mm'], rel=0.005)
    if 'lost' not in result['message']:
        assert result['rms_error_mm'] == pytest.approx(offline['rms_error_mm'], rel=0.10)


# auto: the loop's subscriptions best effort in real time (the default); reliable: for comparison
@pytest.mark.parametrize('loop_reliability', ['auto', 'reliable'])
def test_lossy_delayed_link_in_real_time_stays_safe(hosts, tmp_path, loop_reliability):
    robot, control = hosts
    record = tmp_path / 'run.mcap'
    stack = Stack(tmp_path, env=ACROSS_HOSTS)
    with emulated_link(robot, control, delay_ms=1.0, loss=0.01) as (link, link_statistics):
        try:
            start_across(stack, robot, control, record, lockstep=False,
                         loop_reliability=loop_reliability)
            result = follow_path(control, 'eight')
            # the robot holds the end of the path (long enough for the last repairs of the
            # reliable streams: heartbeats every 100 ms); now the link goes down
            time.sleep(1.0)
            os.killpg(link.pid, signal.SIGUSR1)
            time.sleep(1.0)
        finally:
            stack.stop()
    recorded = read_topics(record, (GROUND_TRUTH_TOPIC, SENSOR_TOPIC, REFERENCE_TOPIC,
                                    COMMAND_TOPIC))
    states = [m for _, m in recorded[GROUND_TRUTH_TOPIC]]
    assert link_statistics['dropped'][0] > 0 and link_statistics['dropped'][1] > 0
    assert all(math.isfinite(v) for m in states
               for v in (*m.applied_force, *m.sled_position, m.tip_position.x, m.tip_position.y))
    # what the controller asked for (the robot's own saturation and trip would hide a command
    # beyond the limit in the applied force): finite and within the limit
    commands = [m.force for _, m in recorded[COMMAND_TOPIC]]
    assert len(commands) > 1000
    assert all(math.isfinite(f) and abs(f) <= FORCE_LIMIT for force in commands for f in force)
    assert all(abs(f) <= FORCE_LIMIT for m in states for f in m.applied_force)
    if 'estimator unhealthy' in stack.log('controller'):
        # reliable loop QoS only: a lost sample holds the newer ones back until it is repaired,
        # they reach the controller in bursts, and across such a gap the observer can miss the
        # encoders by more than its glitch gate (the drives' force changed meanwhile); after
        # 20 rejected readings it stops the controller (docs/known-issues.md), at any point of
        # the goal. Safe: from the robot's last commanded sample on the watchdog ramps the
        # force to zero and holds it there (the frictionless ffrf rail then lets the sleds coast)
        report(f'two hosts real time, link 1 ms delay 1 % loss, {loop_reliability}', goal=result,
               observer_stopped=True, link=link_statistics)
        assert loop_reliability == 'reliable', stack.log('controller')
        last_ok = max(i for i, m in enumerate(states) if m.status == RobotState.STATUS_OK)
        assert all(tuple(m.applied_force) == (0, 0) for m in states[last_ok + RAMP_SAMPLES + 2:])
        return
    faults = [i for i, m in enumerate(states) if m.status == RobotState.STATUS_FAULT]
    if not result['success'] and faults:
        # reliable loop QoS only: repairs hold the command stream back for more than the
        # watchdog's timeout and ramp (25 ms), and the drives trip, as real ones do on a lost
        # heartbeat. Safe: zero force from the trip on, the goal aborted
        report(f'two hosts real time, link 1 ms delay 1 % loss, {loop_reliability}', goal=result,
               drives_tripped=True, link=link_statistics)
        assert loop_reliability == 'reliable', result['message']
        assert all(tuple(m.applied_force) == (0, 0) for m in states[faults[0]:])
        return
    analysis = analyse_recording(record, 'eight', 'r-nlc', plot=False)
    loop = analysis['loop_statistics']
    watchdog = [m.status == RobotState.STATUS_WATCHDOG for m in states]
    start, end = analysis['goals_time_s']
    in_goal = [w for m, w in zip(states, watchdog) if start <= to_seconds(m.header.stamp) <= end]
    # the cut: the start of the last watchdog episode (it lasts to the end); zero force
    # RAMP_SAMPLES later
    cut = max(i for i in range(1, len(states)) if watchdog[i] and not watchdog[i - 1])
    zero = next(i for i in range(cut, len(states)) if tuple(states[i].applied_force) == (0, 0))
    report(f'two hosts real time, link 1 ms delay 1 % loss, {loop_reliability}', goal=result,
           observer_stopped=False,
           tip_rms_mm=analysis['rms_error_mm'], tip_max_mm=analysis['max_error_mm'],
           deadline_misses=loop['deadline_misses'], steps=loop['steps'],
           statistics_windows=loop['windows'],
           deadline_miss_fraction=loop['deadline_miss_fraction'], latency_us=loop['latency_us'],
           commands_rejected=analysis['loop']['simulator'].get('commands_rejected'),
           link=link_statistics, watchdog_samples_in_goal=[sum(in_goal), len(in_goal)],
           watchdog_to_zero_samples=zero - cut)
    assert result['success'], result['message']
    assert result['peak_force_n'] <= FORCE_LIMIT
    # the goal ran (its references span 3 s: rest, the 2 s eight, rest) and every sample the
    # recorder missed is accounted: over the lossy link on a loaded machine it can lose many,
    # whole seconds of states (the counter's gaps say how many)
    assert end - start > 3.0
    # on the topic the analysis checks exactly: the sensors (the ground truth loses other samples)
    counters = [m.counter for _, m in recorded[SENSOR_TOPIC]
                if start <= to_seconds(m.header.stamp) <= end]
    report('two hosts real time: recorded share of the goal', recorded=len(counters),
           span=counters[-1] - counters[0] + 1,
           state_counter_gaps=analysis['recorder']['state_counter_gaps'])
    assert analysis['recorder']['state_counter_gaps'] >= counters[-1] - counters[0] + 1 \
        - len(counters)
    # the goal's references crossed the link whole: reliable, kept for a recorder that matched
    # late, repaired before the cut (every sample the trajectory node planned)
    planned = int(re.search(r"path 'eight', (\d+) samples", stack.log('trajectory')).group(1))
    assert analysis['recorder']['reference_samples'] == planned
    assert analysis['recorder']['reference_samples_missing'] == 0
    assert analysis['recorder']['reference_ends_at_rest']
    # the loop's timing in the recording comes in whole 1 s windows (inside the goal: up to 3;
    # a starved recorder keeps fewer, or none)
    assert loop['steps'] == 1000 * loop['windows']
    # it followed the path, judged in robot time from the recording: a robot that stands still
    # is 62 mm off (the eight's largest distance from its start; its goal also leaves the path
    # tolerance, 50 mm, and aborts). Tracking over this link depends on the machine's load (max
    # 0.1-0.5 mm on a quiet one, 7.6 mm with reliable loop QoS while another job used a core);
    # the robot that once stayed at the start on a loaded one is what the trajectory node's
    # wait for the controller's matched reference reader removed (docs/known-issues.md)
    assert analysis['max_error_mm'] < 25.0
    # it never ran away: no sled left the rail travel (the limit switches would have stopped the
    # robot: FAULT), and when the link went down it held the end of the path (the eight ends
    # where it starts); the only fault is the drives' trip where the ramp after the cut ends
    assert all(i >= zero for i in faults)
    end_tip = recorded[REFERENCE_TOPIC][-1][1].tip_position[-2:]     # the last desired tip
    held = states[cut - 1].tip_position
    assert math.hypot(held.x - end_tip[0], held.y - end_tip[1]) < 2e-3
    # after the cut: forces ramped to zero within the ramp, and zero from then on
    assert to_seconds(states[cut].header.stamp) > end
    assert zero - cut <= RAMP_SAMPLES + 1
    assert all(tuple(m.applied_force) == (0, 0) for m in states[zero:])
    assert 'measurement stream stale' in stack.log('controller')
