"""The experiment runner end to end through `ros2 run` (lockstep): nodes started, goal followed,
everything stopped (no orphans), metrics, the estimator's errors and loop statistics computed
from the recording; the composed deployment (simulator and controller in one process) and the
in-process control loop (the default) give the same run, sample for sample."""
import ast
import json
import os
import re
import shutil
import signal
import subprocess
import time

import pytest
import yaml

from lambda_dynamics.parameters import default_parameters
from ros_helpers import ros2_run
from stack import PARAMS, report

ROS2 = shutil.which('ros2')
pytestmark = pytest.mark.skipif(ROS2 is None, reason='no ros2 command (source tools/env.sh)')


def run_experiment(record, *flags):
    result = ros2_run('lambda_bringup', 'experiment', '--path', 'line', '--controller', 'pd',
                      '--lockstep', '--record', str(record), *flags, timeout=400)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    # every node ended on the runner's SIGINT (none had to be killed)
    codes = ast.literal_eval(re.search(r'exit codes (\{.*?\})', result.stdout).group(1))
    assert set(codes.values()) == {0}, codes
    # a short summary on stdout (the whole report is in the metrics file), progress in quarters
    assert 'tip error (ground truth)' in result.stdout and '"topics"' not in result.stdout
    assert len(result.stdout.splitlines()) < 30, result.stdout
    return json.loads(record.with_suffix('.metrics.json').read_text())


def ideal_sensors(tmp_path):
    """The experiment's parameter file with a robot whose sensors are ideal: at rest before
    the goal nothing then moves the robot at all (noisy sensors make the hold's forces
    noise-driven), so runs that start their goal at different robot times can be compared
    sample for sample."""
    robot = tmp_path / 'robot_ideal_sensors.yaml'
    robot.write_text(yaml.safe_dump(default_parameters().with_overrides(
        {'sensors.ideal': True}).data))
    params = yaml.safe_load(PARAMS.read_text())
    for node in ('control_loop', 'simulator', 'controller', 'trajectory'):
        params[node]['ros__parameters']['robot_parameters'] = str(robot)
    out = tmp_path / 'lambda_ideal_sensors.yaml'
    out.write_text(yaml.safe_dump(params))
    return out


def tip_by_goal_time(record, goals_time_s) -> dict:
    """{ms since the goal's first reference: recorded tip (x, y) in m} over the goal. The goal
    starts at a robot time that depends on when it came in, the motion from then on does not."""
    from lambda_common.stamps import to_seconds
    from lambda_common.topics import GROUND_TRUTH_TOPIC
    from lambda_recording.run_analysis import read_topics
    start, end = goals_time_s
    out = {}
    for _, m in read_topics(record, (GROUND_TRUTH_TOPIC,))[GROUND_TRUTH_TOPIC]:
        t = to_seconds(m.header.stamp)
        if start <= t <= end:
            out[round((t - start) * 1000)] = (m.tip_position.x, m.tip_position.y)
    return out


def assert_robot_time_measured(metrics: dict) -> None:
    """The goals' robot time runs from the state before the first goal to the last result:
    it spans the recorded references, and the real-time factor comes from it."""
    first, last = metrics['goals_time_s']
    result = metrics['action_result']
    assert result['goals_robot_s'] >= last - first > 1.0
    assert result['realtime_factor'] == pytest.approx(result['goals_robot_s']
                                                      / result['goals_wall_s'])


@pytest.mark.slow
def test_lockstep_experiment_writes_recording_and_metrics(tmp_path):
    record = tmp_path / 'line_pd.mcap'
    params = ideal_sensors(tmp_path)
    metrics = run_experiment(record, '--deployment', 'separate', '--params', str(params))
    from lambda_control.metrics import METRIC_NAMES
    assert set(METRIC_NAMES) <= set(metrics)
    # the goal result's message has every metric but the static offset (recordings have it)
    assert set(METRIC_NAMES) - {'static_offset_mm'} <= set(metrics['action_result'])
    assert metrics['rms_error_mm'] < 1.5     # offline 1.14 mm over the motion; ff alone 96 mm
    assert metrics['action_result']['success']
    # the observer's errors against the recorded ground truth (ideal sensors: model error only)
    est = metrics['estimation']
    assert est['estimator'] == 'ekf' and est['samples'] > 200 and est['unhealthy_samples'] == 0
    assert est['elastic_max_mm'] < 1.0
    assert metrics['loop']['steps'] > 3000
    assert metrics['loop']['simulator']['commands_rejected'] == '0'
    assert metrics['robot_fault'] == {'samples': 0, 'after_goal_start_s': None, 'reason': ''}
    assert_robot_time_measured(metrics)
    # the recording says how it was made and with which robot (not the default: ideal
    # sensors), and was analysed with that robot
    ideal = default_parameters().with_overrides({'sensors.ideal': True})
    assert metrics['robot'] == {'hash': ideal.hash, 'from': 'recording'}
    assert ideal.hash != default_parameters().hash
    assert metrics['run']['parameter_file'] == str(params)
    assert metrics['run']['command_line'].startswith('ros2 run lambda_bringup experiment')
    # and with which controller and path: the nodes' own latched descriptions
    from lambda_common.topics import CONTROLLER_PARAMETERS_TOPIC, PATH_PARAMETERS_TOPIC
    from lambda_recording.run_analysis import read_topics
    described = read_topics(record, (CONTROLLER_PARAMETERS_TOPIC, PATH_PARAMETERS_TOPIC))
    controller = json.loads(described[CONTROLLER_PARAMETERS_TOPIC][-1][1].data)
    assert (controller['control_law'], controller['estimator']) == ('pd', 'ekf')
    assert len(controller['feedback_gains']['kp']) == 2
    goal = json.loads(described[PATH_PARAMETERS_TOPIC][-1][1].data)['goal']
    assert goal['path']['name'] == 'line' and goal['feedforward'].startswith('stable')
    # the run's own timing statistics are in the recording
    loop = metrics['loop_statistics']
    assert loop['steps'] >= 2000 and loop['commands'] == loop['steps']
    assert loop['deadline_misses'] == 0 and loop['latency_us']['p50'] > 0
    # nothing is lost (in lockstep the simulator waits for its readers, the recorder too),
    # and the recorder's own counts (file metadata) match what the file holds
    received = metrics['recorder']['messages_received']
    assert {'/lambda/sensors', '/lambda/ground_truth', '/lambda/estimate', '/lambda/command',
            '/lambda/loop_statistics'} <= set(received)
    assert received['/lambda/sensors'] == metrics['loop']['steps']
    # the gap count is the one an independent reading of the file gives
    from lambda_common.topics import SENSOR_TOPIC
    from lambda_recording.run_analysis import read_topics
    counters = sorted({m.counter for _, m in read_topics(record, (SENSOR_TOPIC,))[SENSOR_TOPIC]})
    gaps = counters[-1] - counters[0] + 1 - len(counters)
    assert metrics['recorder']['state_counter_gaps'] == gaps == 0
    # the goal's references, whole (reliable and kept for the recorder: none may be lost)
    assert metrics['recorder']['reference_samples_missing'] == 0
    assert metrics['recorder']['reference_ends_at_rest']
    assert set(metrics['cpu_percent']) == {'recorder', 'simulator', 'controller', 'trajectory'}
    assert record.exists() and not record.with_name(record.name + '.tmp').exists()
    leftover = subprocess.run(['pgrep', '-f', str(record)], capture_output=True, text=True)
    assert leftover.stdout.strip() == '', 'child processes left running'
    composed_record = tmp_path / 'line_pd_composed.mcap'
    composed = run_experiment(composed_record, '--composed', '--params', str(params))
    assert composed['deployment'] == 'composed'
    assert set(composed['cpu_percent']) == {'recorder', 'simulator+controller', 'trajectory'}
    assert composed['recorder']['state_counter_gaps'] == 0
    # lockstep is deterministic: one process or two, the same run, sample by sample (not just
    # the RMS). The goal starts after a rest whose
    # length depends on discovery (1.2-1.6 s of simulated time), so the runs start from rest
    # states that agree to round-off, not bit for bit (up to 6e-11 m seen): within 1 nm. A
    # command acting one period late (a few mN off) moves the tip by about 0.1 um in 0.1 s
    separate_run = tip_by_goal_time(record, metrics['goals_time_s'])
    composed_run = tip_by_goal_time(composed_record, composed['goals_time_s'])
    common = separate_run.keys() & composed_run.keys()
    assert len(common) > 0.9 * max(len(separate_run), len(composed_run)) > 2000
    assert max(abs(separate_run[k][i] - composed_run[k][i]) for k in common for i in (0, 1)) \
        < 1e-9
    # the in-process loop (no topics inside the loop) is the same run too
    loop_record = tmp_path / 'line_pd_loop.mcap'
    loop = run_experiment(loop_record, '--params', str(params))
    assert loop['deployment'] == 'loop'
    assert set(loop['cpu_percent']) == {'recorder', 'control_loop', 'trajectory'}
    assert loop['action_result']['success'] and loop['recorder']['state_counter_gaps'] == 0
    assert_robot_time_measured(loop)
    stats = loop['loop_statistics']
    assert stats['deadline_misses'] == 0 and stats['records_dropped'] == 0
    assert list(stats['phase_us']) == ['read', 'estimate', 'law', 'write', 'integrate',
                                       'handoff']
    # the loop thread's own CPU (lockstep: it computes or waits for its publisher; one core
    # at most); the separate deployment's simulator does not measure it
    assert 0.0 < stats['thread_cpu_percent'] <= 100.5
    assert metrics['loop_statistics']['thread_cpu_percent'] is None
    loop_run = tip_by_goal_time(loop_record, loop['goals_time_s'])
    common = separate_run.keys() & loop_run.keys()
    assert len(common) > 0.9 * max(len(separate_run), len(loop_run)) > 2000
    assert max(abs(separate_run[k][i] - loop_run[k][i]) for k in common for i in (0, 1)) \
        < 1e-9


FREEZES, FREEZE_S, FREEZE_GAP_S = 5, 0.6, 0.3    # the recorder stopped 3 s in 4.5 s
MIN_FREEZES = 3         # of them while the goal runs (a fast machine may finish it sooner)


@pytest.mark.slow
@pytest.mark.parametrize('deployment', ['loop', 'separate'])
def test_lockstep_waits_for_a_recorder_that_falls_behind(tmp_path, deployment):
    """The recorder frozen (SIGSTOP) again and again, 3 s in all, while the robot runs in
    lockstep: the recording is whole. The loop's writers (the simulator's in the separate
    deployment) keep what the recorder has not acknowledged, and the loop waits at the end of
    each pacing window until it has (lambda_common.pacing); without that, their depth of 10
    would lose thousands of samples to the frozen reader.

    Each freeze is shorter than a second: Fast DDS's shared-memory watchdog marks the port of
    a process whose listener has not stirred for about a second as broken, and the reader
    stays deaf to that writer for good (docs/known-issues.md); a 3 s freeze lost the samples
    of the rest of the run in some runs, whatever the loop did."""
    import signal
    import time
    record = tmp_path / 'frozen_recorder.mcap'
    # the trajectory node aborts a goal after 2 s (wall) without a robot state: a stall
    # longer than the freezes, so that the goal outlasts them
    params = yaml.safe_load(PARAMS.read_text())
    params['trajectory']['ros__parameters']['state_timeout'] = 10.0
    # 10 s of robot time at rest before the line: in lockstep the line alone (3 s) takes about
    # 1 s on a fast 2-vCPU VM, less than the freezes
    params['trajectory']['ros__parameters']['start_delay'] = 10.0
    params_file = tmp_path / 'lambda.yaml'
    params_file.write_text(yaml.safe_dump(params))
    runner = subprocess.Popen(
        [ROS2, 'run', 'lambda_bringup', 'experiment', '--path', 'line', '--controller', 'pd',
         '--lockstep', '--deployment', deployment, '--record', str(record),
         '--params', str(params_file)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out = []
        for line in runner.stdout:          # the nodes are up once the goal is sent
            out.append(line)
            if 'sending goal' in line:
                break
        recorders = subprocess.run(['pgrep', '-f', f'lambda_recording.*{record}'],
                                   capture_output=True, text=True).stdout.split()
        assert len(recorders) == 1, (recorders, out)
        recorder = int(recorders[0])
        frozen = 0
        for _ in range(FREEZES):
            if runner.poll() is not None:
                break
            try:
                os.kill(recorder, signal.SIGSTOP)
            except ProcessLookupError:      # the run has ended: its recorder is gone
                break
            time.sleep(FREEZE_S)
            os.kill(recorder, signal.SIGCONT)
            frozen += 1
            time.sleep(FREEZE_GAP_S)
        assert frozen >= MIN_FREEZES, f'the run ended after {frozen} of {FREEZES} freezes'
        out += runner.stdout.readlines()
        assert runner.wait(timeout=300) == 0, ''.join(out)[-3000:]
    finally:
        if runner.poll() is None:
            runner.kill()
    metrics = json.loads(record.with_suffix('.metrics.json').read_text())
    assert metrics['deployment'] == deployment and metrics['action_result']['success']
    recorded = metrics['recorder']
    assert recorded['state_counter_gaps'] == 0 and recorded['reference_samples_missing'] == 0
    # the recording spans the freeze: the loop went on after it (the whole goal is there)
    assert recorded['messages_received']['/lambda/sensors'] == metrics['loop']['steps'] > 3000
    assert metrics['loop_statistics']['records_dropped'] == 0


@pytest.mark.slow
def test_repeat_stops_at_the_first_failed_goal(tmp_path):
    """--repeat of a path that does not end where it starts: the second goal is refused, no
    third is sent (it could succeed and hide the failure), the run fails and says why."""
    record = tmp_path / 'line_three_times.mcap'
    result = ros2_run('lambda_bringup', 'experiment', '--path', 'line', '--controller', 'pd',
                      '--lockstep', '--repeat', '3', '--record', str(record), timeout=300)
    assert result.returncode == 1, result.stdout[-2000:] + result.stderr[-2000:]
    assert 'run 2 of 3' in result.stdout and 'run 3 of 3' not in result.stdout
    assert "the goal failed: refused: the tip is" in result.stderr
    goals = json.loads(record.with_suffix('.metrics.json').read_text())['action_result']
    assert [g['success'] for g in goals['all']] == [True, False] and not goals['success']
    assert "from the start of path 'line'" in goals['message']


@pytest.mark.parametrize('flags, message', [
    (['--path', 'circle'], "unknown path 'circle' (known: eight, line)"),
    (['--controller', 'foo'],
     "unknown controller 'foo' (known: r-nlc, r-nlc-lqr, nlc, nlc-lqr, pd, ff)"),
])
def test_unknown_names_are_refused_before_anything_starts(tmp_path, flags, message):
    record = tmp_path / 'never.mcap'
    result = ros2_run('lambda_bringup', 'experiment', *flags, '--record', str(record), '--lockstep',
                      timeout=60)
    assert result.returncode == 2
    assert message in result.stderr and 'Traceback' not in result.stderr
    assert not record.with_suffix('.logs').exists()         # no node was started


def slow_real_time_params(tmp_path):
    """The experiment's parameter file for a real-time run on the ffrf plant (its loop without
    the late stop: tests/stack.py) with the eight slowed to 6 s of motion, so that a signal
    sent at the goal's half-way progress lands in mid-motion, loaded machine or not."""
    from lambda_control.paths import DEFAULT_PATHS_FILE
    from stack import robot_file_without_late_stop
    paths = yaml.safe_load(DEFAULT_PATHS_FILE.read_text())
    paths['paths']['eight']['duration'] = 6.0
    paths_file = tmp_path / 'paths_slow_eight.yaml'
    paths_file.write_text(yaml.safe_dump(paths))
    params = yaml.safe_load(PARAMS.read_text())
    params['trajectory']['ros__parameters']['paths_file'] = str(paths_file)
    for node in ('simulator', 'control_loop'):
        params[node]['ros__parameters']['plant_model'] = 'ffrf'
    params['control_loop']['ros__parameters']['robot_parameters'] = \
        str(robot_file_without_late_stop(tmp_path))
    out = tmp_path / 'lambda_real_time.yaml'
    out.write_text(yaml.safe_dump(params))
    return out


@pytest.mark.slow
@pytest.mark.parametrize('deployment', ['loop', 'separate'])
def test_ctrl_c_mid_motion_ends_the_run_at_rest(tmp_path, deployment):
    """Ctrl-C (SIGINT) to the runner in mid-motion: it stops the nodes one after the other,
    the controller first, which brings the robot to rest before its process ends, the recorder
    last, so the recording shows the stop; the runner ends within seconds with exit code 1,
    says it was interrupted, and prints no traceback. Judged in robot time from the
    recording."""
    from lambda_common.stamps import to_seconds
    from lambda_common.topics import CONTROLLER_STATUS_TOPIC, GROUND_TRUTH_TOPIC
    from lambda_msgs.msg import ControllerStatus, RobotState
    from lambda_recording.run_analysis import read_topics
    record = tmp_path / 'interrupted.mcap'
    runner = subprocess.Popen(
        [ROS2, 'run', 'lambda_bringup', 'experiment', '--path', 'eight', '--controller', 'r-nlc',
         '--deployment', deployment, '--record', str(record),
         '--params', str(slow_real_time_params(tmp_path))],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out = []
        # mid-motion by the goal's own progress (robot time): half the horizon (pre-actuation
        # 1 s, the 6 s eight, 1 s after) is 3 s into the motion, however late a loaded machine
        # started the goal (a fixed wall-clock wait once signalled before the motion)
        for line in runner.stdout:
            out.append(line)
            if ': 50 %' in line:
                break
        os.kill(runner.pid, signal.SIGINT)
        interrupted = time.monotonic()
        out += runner.stdout.readlines()
        code = runner.wait(timeout=60)
        took = time.monotonic() - interrupted
    finally:
        if runner.poll() is None:
            runner.kill()
    text = ''.join(out)
    assert code == 1 and 'experiment failed: interrupted' in text, text[-3000:]
    assert 'Traceback' not in text and 'ExternalShutdownException' not in text, text[-3000:]
    codes = ast.literal_eval(re.search(r'exit codes (\{.*?\})', text).group(1))
    assert set(codes.values()) == {0}, codes
    recorded = read_topics(record, (GROUND_TRUTH_TOPIC, CONTROLLER_STATUS_TOPIC))
    states = [(to_seconds(m.header.stamp), max(map(abs, m.sled_velocity)), m.status)
              for _, m in recorded[GROUND_TRUTH_TOPIC]]
    statuses = [(to_seconds(m.header.stamp), m.mode) for _, m in recorded[CONTROLLER_STATUS_TOPIC]]
    tracking = min(t for t, mode in statuses if mode == ControllerStatus.MODE_TRACK)
    t_off = min(t for t, mode in statuses if mode == ControllerStatus.MODE_INACTIVE
                and t > tracking)                   # the stop's (not the one before activation)
    # the end of control: the first state of the robot's watchdog after the stop (separate:
    # the controller's process ended), or the last state of the in-process loop
    end = min((t for t, _, st in states if st == RobotState.STATUS_WATCHDOG and t > t_off),
              default=states[-1][0])
    moving = max(v for t, v, _ in states if t_off - 1.0 <= t <= t_off)
    resting = max(v for t, v, _ in states if end - 0.05 <= t <= end)
    report(f'experiment Ctrl-C mid-motion ({deployment})', runner_exit_s=took,
           sled_speed_mm_s=1e3 * moving, speed_at_the_end_mm_s=1e3 * resting,
           controlled_after_inactive_s=end - t_off)
    assert moving > 0.05, 'the signal came after the motion'
    assert resting < 0.01 and end - t_off >= 0.5
