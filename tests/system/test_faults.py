"""Faults of a running stack (separate processes, real time, the experiment's parameter file):
each test kills or starves one part, or cancels a goal in mid-motion, and states what must hold
afterwards. The figures they measure are printed (pytest -s) and summarised in the README's
reliability table."""
import collections
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from action_msgs.msg import GoalStatus
from mcap.reader import make_reader

from lambda_common.process import RESTART_PARTICIPANT_IDS, participant_profile
from lambda_common.topics import (
    GROUND_TRUTH_MONITOR_TOPIC,
    GROUND_TRUTH_TOPIC,
    REFERENCE_TOPIC,
    SENSOR_TOPIC,
)
from lambda_msgs.msg import ControllerStatus, RobotState
from lambda_recording.play import read_messages
from ros_helpers import ros2_run, wait_for
from stack import (
    FORCE_LIMIT,
    INTO_MOTION,
    MID_MOTION_PATH,
    PRE_ACTUATION,
    ROS2,
    report,
    running_stack,
    start_motion,
    wait_result,
)

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(ROS2 is None, reason='no ros2 command (source tools/env.sh)')]

CHUNK_DURATION = 0.02           # trajectory node: s of samples per reference message


@pytest.fixture
def running(tmp_path):
    """Simulator, controller and trajectory running and connected; yields (stack, probe)."""
    with running_stack(tmp_path) as (stack, probe):
        # the ffrf plant: an ideal force source, so the forces show the supervisor's timing
        # exactly (the exact plant's drives add their lag), and fast enough for 1 kHz anywhere
        stack.start_node('simulator', 'plant_model:=ffrf')
        stack.start_node('controller')
        stack.start_node('trajectory', f'cache_dir:={tmp_path}')
        # the controller's reference reader too (the probe's own is the other)
        assert wait_for(lambda: probe.connected(subscribers=(SENSOR_TOPIC,
                                                             GROUND_TRUTH_MONITOR_TOPIC))
                        and len(probe.reference_readers()) >= 2
                        and len(probe.commands) > 100, 90), stack.log('controller')
        yield stack, probe


# the watchdog's zero force: its last ramp sample, or the trip it latches there
STOPPED_DRIVES = (RobotState.STATUS_WATCHDOG, RobotState.STATUS_FAULT)


def kill_controller_mid_motion(stack, probe):
    """SIGKILL the controller in mid-motion and check, in robot time, what the robot does
    without it; returns the goal's result future. A loaded machine can hold the robot back at
    the goal's start (the feedback then says mid-motion of a robot that has not begun): the
    watchdog's checks hold on such a kill too, and whether it came in motion is reported. A
    loaded probe can miss samples (its reliable writer keeps only 10, and after a kill the
    simulator's writes to the dead reader's shared-memory port can stall:
    docs/known-issues.md): the samples' counters say which it missed (reported), and the ramp is
    judged on the samples it did see, which can only confirm or refute its length. Only what
    arrived since the call counts: a reset before it restarted the sample counters."""
    sent, commanded = probe.state_count, probe.command_count
    goal = start_motion(probe)
    received = probe.state_count
    killed = stack.signal('controller')

    def zero_force_sample():
        """Counter of the first zero-force watchdog sample received since the kill."""
        return next((c for _, c, f, st, *_ in probe.states[received:]
                     if st in STOPPED_DRIVES and f == (0.0, 0.0)), None)
    # judged by the samples' counters (robot time): a loaded probe receives them late and in
    # bursts, so a receive time tells nothing about when the robot got there
    assert wait_for(lambda: zero_force_sample() is not None
                    and probe.states[-1][1] > zero_force_sample() + 500, 60)
    last_answered = max(c for _, c, _ in probe.commands[commanded:])   # the dead one's last
    # the 200 samples before its last command, by counter (robot time): the newest states a
    # loaded probe held at the kill can be seconds old. (The slow eight's sleds slow down to
    # 52 mm/s for an instant where they turn, in the window start_motion kills in; over 0.2 s
    # they exceed 125 mm/s throughout it.)
    before = [s for s in probe.states[sent:] if last_answered - 200 < s[1] <= last_answered]
    assert before, 'none of the 200 samples before the last command received'
    after = [(t, c, f, st) for t, c, f, st, *_ in probe.states[received:] if c > last_answered]
    counters = [c for _, c, _, _ in after]
    zero = next((t, c) for t, c, f, _ in after if f == (0.0, 0.0))
    # the ramp's samples seen: the watchdog's, the force not yet zero
    ramping = [c for _, c, f, st in after if st == RobotState.STATUS_WATCHDOG and c < zero[1]]
    force_before = max(abs(x) for _, _, f, *_ in before for x in f)
    speed_before = max(abs(x) for *_, v, _, _ in before for x in v)
    # killed in motion, pushing (at rest the hold needs about 0.1 N)
    in_motion = speed_before > 0.05 and force_before > 0.2
    seen = {c for _, c, *_ in probe.states[sent:]}
    complete = all(c in seen for c in range(last_answered, zero[1] + 1))
    report('controller SIGKILL', force_before_n=force_before,
           sled_speed_before_mm_s=1e3 * speed_before,
           zero_force_after_s=zero[0] - killed, ramp_samples_seen=len(ramping),
           ramp_span_seen=max(ramping) - min(ramping) + 1 if ramping else 0,
           zero_force_samples_after_last_command=zero[1] - last_answered,
           probe_missed_samples=counters[-1] - counters[0] + 1 - len(counters),
           probe_missed_before_zero=zero[1] - last_answered - sum(
               last_answered < c <= zero[1] for c in counters),
           ramp_seen_whole=complete, killed_in_motion=bool(in_motion))
    # in robot time (the robot's own clock, whatever the probe's scheduling): the last command
    # acts one sample late, then timeout 5 samples, ramp 20 samples (+1 of command latching);
    # the timeout runs from when that command arrived, up to 3 periods after its sample (the
    # loop's latency reaches 3 ms at times: 27 or 28 samples measured). A sample the probe
    # missed only moves the first zero-force sample it saw later, never earlier.
    assert zero[1] - last_answered <= 2 + 5 + 20 + 3
    # the ramp lasts 20 samples (+1 of command latching): no two of its samples seen are
    # further apart (on a complete view: its first to the last before zero force)
    assert max(ramping, default=0) - min(ramping, default=0) <= 20
    # (the wall time at this probe, reported, adds transport and this test process's own
    # scheduling: once 1 s when the machine was loaded)
    # the ramp that reached zero tripped the drives (latched until acknowledged)
    assert all(f == (0.0, 0.0) and st == RobotState.STATUS_FAULT
               for _, c, f, st in after if zero[1] < c <= zero[1] + 500)
    assert all(s[5] for s in probe.states)                        # never NaN
    return goal




def restart_controller(stack, probe, restarts: int) -> None:
    """The coasting robot (the ffrf rail has no friction: it would coast to the limit
    switches) put back home, a new controller started and matched; its first commands
    within the limit; then the operator's acknowledge of the watchdog's trip (only that lets
    commands act), once the new controller commands: a stall of its start-up (seen: 27 ms
    without a command, on a loaded machine) trips the drives again, which the same acknowledge
    clears.

    The new controller gets a participant id of its own: Fast DDS would give it the killed
    one's, whose shared-memory port the running writers still hold, and a restarted node
    that reopens it can stay deaf to them (docs/known-issues.md; seen here: the goal after
    the restart ran with the robot standing still)."""
    assert probe.reset()
    readers = probe.reference_readers()
    restarted = time.monotonic()
    profile = participant_profile(RESTART_PARTICIPANT_IDS[restarts], stack.log_dir)
    stack.start_node('controller', env={'FASTRTPS_DEFAULT_PROFILES_FILE': profile})
    assert wait_for(lambda: any(t > restarted for t, *_ in probe.commands), 60)
    # the new controller commands once its sensor reader has matched; its reference reader is
    # another endpoint, discovered on its own (on a loaded machine seconds later), and a
    # reference sent before that never reaches it: the next goal waits for it
    assert wait_for(lambda: probe.reference_readers() - readers, 60)
    time.sleep(1.0)                                   # the writer's side of the match
    first = [f for t, _, f in probe.commands if t > restarted][:200]
    assert max(abs(x) for f in first for x in f) <= FORCE_LIMIT
    assert 'drive watchdog' in probe.acknowledge()


def test_controller_killed_mid_run_then_restarted(running):
    """The robot ramps its force to zero and holds it there within a bound in robot time; a
    restarted controller takes over and the next goal tracks as before; the killed one's
    goal aborts. One kill, judged on the samples the probe saw (what it missed is
    reported)."""
    stack, probe = running
    goal = kill_controller_mid_motion(stack, probe)
    restart_controller(stack, probe, 0)
    result = wait_result(goal, 30)                               # the killed run's goal
    assert result is not None and not result.result.success, 'a goal nobody controls'
    assert 'no controller status' in result.result.message \
        or 'the controller restarted' in result.result.message, result.result.message
    result = wait_result(probe.send_goal('line'), 60)
    report('controller restarted', rms_error_mm=result.result.rms_error_mm,
           peak_force_n=result.result.peak_force_n)
    assert result.result.success and result.result.rms_error_mm < 0.1
    assert result.result.peak_force_n <= FORCE_LIMIT


def test_simulator_killed_controller_stops_and_goal_aborts(running):
    stack, probe = running
    goal = start_motion(probe)
    killed = stack.signal('simulator')
    status = probe.first_status(ControllerStatus.MODE_STOPPED, killed, 30)
    assert status is not None
    result = wait_result(goal, 30)
    assert result is not None
    aborted = time.monotonic() - killed
    assert wait_for(lambda: time.monotonic() - probe.states[-1][0] > 1.0, 60)
    last_sample = probe.states[-1][0]
    # the controller's reaction in the stamps' time (its own clock against the simulator's
    # last sample, one host's wall clock): the probe receives both late under load, and not
    # by the same lag. A last sample the probe missed only makes the figure larger
    stopped = status[2] - probe.states[-1][6]
    late_commands = [c for t, c, _ in probe.commands if t > last_sample + 0.1]
    report('simulator SIGKILL', controller_stopped_after_last_sample_s=stopped,
           goal_aborted_within_s=aborted, commands_after_kill=len(late_commands),
           probe_lag_at_kill_s=last_sample - killed)
    # the controller stops before the goal's own timeout would end it (the trajectory node's
    # state_timeout, 2 s): its 50 ms timeout runs from the last sample it processed, and a
    # loaded controller processes them late (up to a second behind the robot)
    assert stopped < 2.0
    assert not late_commands
    # the controller reports the stale stream (STOPPED) first; the trajectory node's own
    # timeout names the lost stream if that report came late
    message = result.result.message
    assert not result.result.success and ('measurement stream stale' in message
                                          or 'state stream lost' in message), message


def kill_trajectory_mid_path(stack, probe, name, also_kill=(), loaded=False):
    """Kill the trajectory node (after the nodes ``also_kill``) in mid-motion; returns
    [(force, status)] of every state after the kill once the robot has held (the sleds at
    rest 5 s after the end of the references; 7 s when ``loaded``: a CPU hog beside the
    in-process loop, whose robot clock is the wall clock).

    Motion and rest are judged in robot time (the states' stamps), from the controller's
    switch to HOLD (its status stamp: where its references ended): a loaded probe receives
    states late and in bursts, its own references can end earlier (a sample lost on a loaded
    machine is repaired by the writer, and the killed writer repairs nothing), and under a
    hog the loop's publisher may drop records (counted), so neither receive times, nor a
    fixed window of stamps, nor the references this probe received are reliable."""
    at_rest_after = 7.0 if loaded else 5.0
    start_motion(probe)
    for other in also_kill:
        stack.signal(other)
    killed, killed_wall = stack.signal('trajectory'), time.time()
    # (wall time only bounds the wait: on a loaded machine the robot's clock lags, once 1.7 s,
    # and the probe receives seconds late, the statuses from before the goal too: the HOLD
    # sought is stamped after the motion started, which was more than 1 s before the kill)
    status = probe.first_status(ControllerStatus.MODE_HOLD, killed, 30,
                                stamped_after=killed_wall - INTO_MOTION)
    assert status is not None and probe.reference_end is not None
    hold, _, hold_stamp = status
    hold -= killed
    # in robot time: HOLD from the first sample after the last buffered reference (status
    # every 10th sample); in wall time that is the references' lead (0.3 s + a chunk) plus
    # however far the robot's clock fell behind (overruns)
    end = probe.reference_end
    hold_after_references_s = hold_stamp - end
    assert wait_for(lambda: probe.states[-1][6] > hold_stamp + at_rest_after + 1.0, 30)

    def speed(t0, t1=float('inf')):
        """Largest sled speed of the states stamped in [hold + t0, hold + t1] (0 if none)."""
        return max((abs(x) for *_, v, _, stamp in probe.states
                    if t0 <= stamp - hold_stamp <= t1 for x in v), default=0.0)
    # the last 2 s before the hold: under a hog the in-process loop's publisher drops records
    # (counted), once every state of the last second
    moving, rest = speed(-2.0, 0.0), speed(at_rest_after)
    after = [(f, st) for t, _, f, st, *_ in probe.states if t > killed]
    watchdog = sum(st == RobotState.STATUS_WATCHDOG for _, st in after)
    report(name, hold_after_s=hold, hold_after_references_s=hold_after_references_s,
           sled_speed_last_2_s_before_hold_mm_s=1e3 * moving,
           sled_speed_at_rest_mm_s=1e3 * rest, watchdog_samples=watchdog, samples=len(after))
    # the probe and the controller are separate readers: the chunk the trajectory node was
    # sending when it was killed can reach the controller and not the probe (once: 22 ms),
    # or the probe and not the controller (once: HOLD 10 ms before the probe's last sample,
    # under a hog): the controller held at the end of its references, one chunk at most
    # before the end of the probe's
    assert hold_after_references_s > -CHUNK_DURATION
    if not loaded:
        # tracked no longer than the references: judged by the last TRACK status, as a
        # loaded probe can lose statuses (their writer keeps 10) and so see HOLD late
        last_track = max(stamp for _, mode, stamp in probe.status
                         if mode == ControllerStatus.MODE_TRACK)
        assert last_track - end <= 0.001 + CHUNK_DURATION
    # (with a CPU hog beside it the probe can miss every chunk in flight at the kill: how long
    # after its last one the loop held is reported, not asserted; 0.36 s measured once)
    # held: the sleds come to rest (the arm's 1 %-damped vibration decays under the controller)
    # (loaded: the hog makes the loop coast through some periods, so the hold brakes the arm's
    # vibration less; 2.8-26 mm/s measured 5 s after the kill)
    assert moving > 0.05, (f'not killed in motion: {moving} m/s at most in the last 2 s '
                           'before the hold (0: none of those states received)')
    assert rest < (0.025 if loaded else 0.005) and rest < 0.1 * moving
    assert all(max(map(abs, f)) <= FORCE_LIMIT for f, _ in after)
    assert all(s[5] for s in probe.states)                        # never NaN
    return after


def test_trajectory_killed_mid_path_controller_holds(running):
    stack, probe = running
    after = kill_trajectory_mid_path(stack, probe, 'trajectory SIGKILL')
    # safe throughout: never a fault. Over topics a dying participant can stall the loop for
    # a few samples (the watchdog then ramps: the safe reaction, counted and reported)
    assert all(st in (RobotState.STATUS_OK, RobotState.STATUS_WATCHDOG) for _, st in after)
    assert sum(st == RobotState.STATUS_WATCHDOG for _, st in after) < 0.1 * len(after)


LOOKAHEAD = 1.0                 # lambda.yaml's trajectory node: s of references ahead
STOP_TIME = 0.5                 # lambda.yaml: s of the stop after a cancel (both nodes')
# N from one sample's command to the next across a cancel: ten times what the slow eight's
# controller stop from full speed changes it by (at most 7 N), a fifth of the drives' slew
# fault (1.2e5 N/s); a stop planned after the cancel and joined part way jumped by 110 N
FORCE_STEP = 20.0


STALL_S = 0.6      # below LOOKAHEAD, and below the 1 s after which Fast DDS's shared-memory
                   # watchdog takes a stopped reader for dead (docs/known-issues.md)


def test_a_trajectory_node_stalled_mid_path_leaves_the_goal_undisturbed(tmp_path):
    """The trajectory node stopped (SIGSTOP) for STALL_S in mid-motion, as a process starved by
    a loaded machine: what it streamed ahead (lambda.yaml's LOOKAHEAD) carries the controller
    through, so it tracks throughout (every status stamped from the stall to the last
    reference is TRACK: with 0.3 s ahead its references ran out, it stopped the sleds and the
    goal aborted on its path tolerance) and the goal succeeds. In robot time (the stamps)."""
    with running_stack(tmp_path) as (stack, probe):
        stack.start_node('control_loop', 'plant_model:=ffrf')
        stack.start_node('trajectory', f'cache_dir:={tmp_path}')
        assert wait_for(lambda: probe.connected(subscribers=(REFERENCE_TOPIC,))
                        and len(probe.commands) > 100, 90), stack.log('control_loop')
        goal = probe.send_goal(*MID_MOTION_PATH)           # with the path's tolerance
        assert goal is not None
        assert wait_for(lambda: probe.goal_times
                        and probe.goal_times[-1][1] >= PRE_ACTUATION + INTO_MOTION, 60)
        trajectory = stack.children['trajectory'].pid
        stalled_from = probe.states[-1][6]             # robot time; the probe lags: earlier
        os.kill(trajectory, signal.SIGSTOP)
        time.sleep(STALL_S)
        os.kill(trajectory, signal.SIGCONT)
        result = wait_result(goal, 60)
        end = probe.reference_end
    assert result is not None and result.result.success, result and result.result.message
    modes = collections.Counter(mode for _, mode, stamp in probe.status
                                if stalled_from <= stamp <= end - 0.01)
    report('trajectory SIGSTOP mid-path', stall_s=STALL_S, statuses=dict(modes),
           rms_error_mm=result.result.rms_error_mm)
    assert set(modes) == {ControllerStatus.MODE_TRACK}, modes


def test_a_cancel_mid_motion_stops_at_once_without_a_jump(running):
    """The operator's cancel in mid-motion (real time, the slow eight): the trajectory node
    ends the goal's references where the cancel found it (its chunk of PHASE_STOP, stamped at
    that instant of robot time) and the controller brings the sleds to rest from the desired
    state there; the goal returns CANCELED once they are at rest. Judged in robot time (the
    samples' counters and stamps): from one sample to the next the command changes by less
    than FORCE_STEP across the cancel; the sleds are slow once what was streamed ahead has run
    out and stop_time has passed (LOOKAHEAD + a chunk + STOP_TIME after the cancel's instant,
    however late the controller hears of it) and at rest seconds later. How soon the stop
    started is reported."""
    stack, probe = running
    commanded = probe.command_count
    goal = start_motion(probe)
    cancelled = time.time()     # robot time too: in real time the stamps are the wall clock
    assert probe.cancel()
    result = wait_result(goal, 30)
    assert result is not None and result.status == GoalStatus.STATUS_CANCELED, result
    assert result.result.message.startswith('cancelled: brought to rest'), result.result.message
    assert wait_for(lambda: probe.stop_start is not None, 10), 'no stop reference received'
    t_end = probe.stop_start
    latest = t_end + LOOKAHEAD + CHUNK_DURATION + STOP_TIME
    assert wait_for(lambda: probe.states[-1][6] > t_end + 8.0, 30)
    stamps = {c: stamp for _, c, *_, stamp in probe.states}
    window = [(c, f) for _, c, f in probe.commands[commanded:]
              if t_end - 0.5 <= stamps.get(c, -1.0) <= latest + 0.5]
    # consecutive samples only: a sample the loaded controller skipped is no step of its own
    steps = [max(abs(a - b) for a, b in zip(f, g))
             for (c, f), (d, g) in zip(window, window[1:]) if d == c + 1]

    def speed(t0, t1):
        """Largest sled speed (m/s) of the states stamped in [t0, t1] (0 if none)."""
        return max((abs(x) for *_, v, _, stamp in probe.states if t0 <= stamp <= t1
                    for x in v), default=0.0)
    moving, stopping = speed(t_end - 0.5, t_end), speed(latest + 0.1, latest + 0.5)
    resting = speed(t_end + 5.0, t_end + 7.0)
    hold = next((stamp for _, mode, stamp in probe.status
                 if mode == ControllerStatus.MODE_HOLD and stamp >= t_end - 0.01), None)
    report('cancel mid-motion', references_end_after_cancel_s=t_end - cancelled,
           stop_after_references_end_s=None if hold is None else hold - t_end,
           largest_command_step_n=max(steps), steps=len(steps),
           sled_speed_mm_s=1e3 * moving, speed_after_stop_mm_s=1e3 * stopping,
           speed_5_to_7_s_mm_s=1e3 * resting)
    assert moving > 0.05, 'the cancel came after the motion'
    assert len(steps) > 0.5 * (latest + 1.0 - t_end) / 0.001     # most of the window seen
    assert max(steps) < FORCE_STEP
    assert stopping < 0.25 * moving and resting < 0.005
    assert all(max(map(abs, f)) <= FORCE_LIMIT for _, _, f in probe.commands[commanded:])
    assert all(s[5] for s in probe.states)                        # never NaN


@pytest.fixture
def cpu_hog():
    """A busy process pinned to CPU 0 for the test's duration: the machine is loaded."""
    hog = subprocess.Popen([sys.executable, '-c', 'import os\nos.sched_setaffinity(0, {0})\n'
                            'while True:\n    pass'])
    yield hog
    hog.kill()
    hog.wait()


def test_in_process_loop_holds_without_a_stall_when_nodes_die(tmp_path, cpu_hog):
    """The default deployment, with a CPU hog beside it: the recorder and the trajectory node
    killed in mid-motion; no participant's death reaches the loop (no command crosses a
    topic), so the robot never sees the watchdog."""
    with running_stack(tmp_path) as (stack, probe):
        stack.start_node('control_loop', 'plant_model:=ffrf')
        stack.start_node('trajectory', f'cache_dir:={tmp_path}')
        stack.start_node('recorder', f"output:={tmp_path / 'run.mcap'}")
        assert wait_for(lambda: probe.connected(subscribers=(REFERENCE_TOPIC,
                                                             GROUND_TRUTH_MONITOR_TOPIC))
                        and len(probe.commands) > 100, 90), stack.log('control_loop')
        after = kill_trajectory_mid_path(stack, probe, 'recorder and trajectory SIGKILL, '
                                         'in-process loop, CPU hog on core 0',
                                         also_kill=('recorder',), loaded=True)
        statuses = collections.Counter(st for _, st in after)
        assert set(statuses) == {RobotState.STATUS_OK}, (statuses, stack.log('control_loop'))
        assert stack.children['control_loop'].poll() is None


def test_recorder_killed_loses_at_most_the_flush_interval(tmp_path):
    """Judged from the recordings' own counters and receive times (a probe's newest counter
    lags seconds under load): the killed recorder's file holds every sample up to its last
    without a hole, and it lacks at most the flush interval of what the other recorder had
    received by the kill."""
    from rclpy.serialization import deserialize_message
    killed_file, closed_file = tmp_path / 'killed.mcap', tmp_path / 'closed.mcap'
    with running_stack(tmp_path) as (stack, probe):
        stack.start_node('simulator')
        stack.start_node('recorder', f'output:={killed_file}')
        stack.start_node('closer', f'output:={closed_file}', kind='recorder')
        assert wait_for(lambda: probe.connected() and len(probe.states) > 3000, 60)
        stack.signal('recorder')
        killed_ns = time.time_ns()
        stack.signal('closer', signal.SIGTERM)
        assert stack.wait('closer') == 0
    partial = killed_file.with_name(killed_file.name + '.tmp')
    assert partial.exists() and not killed_file.exists()
    messages, error = read_messages(partial, topics=[GROUND_TRUTH_TOPIC])
    assert messages and error                            # readable up to the damage, reported

    def counters(records):
        return [(deserialize_message(m[4], RobotState).counter, m[3]) for m in records]
    recorded = [c for c, _ in counters(messages)]
    last, last_ns = counters(messages[-1:])[0]
    assert recorded == list(range(recorded[0], last + 1))     # no hole before the damage
    closed, closed_error = read_messages(closed_file, topics=[GROUND_TRUTH_TOPIC])
    assert not closed_error
    received = [c for c, t in counters(closed) if t <= killed_ns]
    newest = max(received)
    report('recorder SIGKILL', newest_received_by_the_other=newest, last_recorded=last,
           lost_samples=newest - last, last_write_before_kill_s=(killed_ns - last_ns) * 1e-9)
    assert newest - last <= 200 + 50                     # flush_period 0.2 s at 1 kHz + in flight
    with open(closed_file, 'rb') as f:                   # SIGTERM: complete and indexed
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.chunk_indexes and summary.statistics.message_count


@pytest.fixture
def small_disk(tmp_path):
    mount = tmp_path / 'disk'
    mount.mkdir()
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=256k', 'tmpfs', str(mount)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f'cannot mount a small tmpfs here (needs root): {done.stderr.strip()}')
    try:
        yield mount
    finally:
        subprocess.run(['umount', '-l', str(mount)], check=False)


def test_recorder_on_a_full_disk_stops_cleanly(tmp_path, small_disk):
    out = small_disk / 'run.mcap'
    with running_stack(tmp_path) as (stack, probe):
        stack.start_node('simulator')
        assert wait_for(probe.connected, 60)
        stack.start_node('recorder', f'output:={out}')
        code = stack.wait('recorder', 90)                 # never a hang
    log = stack.log('recorder')
    messages, _ = read_messages(out.with_name(out.name + '.tmp'))
    report('recorder disk full', exit_code=code, messages_readable=len(messages))
    assert code == 1 and 'No space left' in log and 'recorder stopping' in log
    assert len(messages) > 100                            # what was flushed stays readable


def test_recorder_with_an_unwritable_path_fails_at_start(tmp_path):
    blocker = tmp_path / 'not_a_directory'
    blocker.write_text('')
    done = ros2_run('lambda_recording', 'record', '--ros-args', '-p',
                    f'output:={blocker / "run.mcap"}')
    assert done.returncode == 2 and 'cannot write' in done.stderr


@pytest.mark.parametrize('stalled_s', [3.0, None])
def test_loop_stops_cleanly_while_its_publisher_process_is_stalled(stalled_s):
    """The control loop stopped while its publisher process takes nothing (SIGSTOP, as a
    starved or paused process): the forwarding thread is the pipe's only writer, so what was
    sent reaches a publisher that runs again intact and it ends with code 0 (with a second
    writer, the loop's final records written beside the forwarder's blocked batch, it failed
    on a corrupt batch: UnpicklingError); a publisher that never runs again is killed, and the
    loop still stops."""
    from lambda_common.topics import GROUND_TRUTH_TOPIC
    from lambda_control_loop.control_loop_node import ControlLoopNode
    from ros_helpers import make_node, ros_context
    with ros_context() as ctx:
        node = make_node(ControlLoopNode, ctx, plant_model='ffrf', gc_mode='default')
        publisher = node.publisher_process
        try:
            # its topics are up: it takes batches, then stops taking them and the pipe fills
            assert wait_for(lambda: node.count_publishers(GROUND_TRUTH_TOPIC) >= 1, 60)
            os.kill(publisher.pid, signal.SIGSTOP)
            time.sleep(0.5)
            stopping = threading.Thread(target=node.destroy_node)
            stopping.start()
            if stalled_s is not None:
                time.sleep(stalled_s)
                os.kill(publisher.pid, signal.SIGCONT)
            stopping.join(120)
            assert not stopping.is_alive()
        finally:
            if publisher.is_alive():
                publisher.kill()
    if stalled_s is None:
        assert publisher.exitcode == -signal.SIGKILL
    else:
        assert publisher.exitcode == 0


def truth_counters(ctx):
    """A node on ``ctx`` that takes the 1 kHz ground truth raw; (node, [counter received])."""
    import rclpy
    from rclpy.serialization import deserialize_message

    from lambda_common.topics import loop_qos
    reader = rclpy.create_node('truth_reader', context=ctx)
    counters = []
    reader.create_subscription(
        RobotState, GROUND_TRUTH_TOPIC,
        lambda data: counters.append(deserialize_message(data, RobotState).counter),
        loop_qos(), raw=True)
    return reader, counters


@pytest.mark.parametrize('start_timeout_s', [None, 3.0])
def test_a_publisher_process_slow_to_start_is_judged_from_its_start_up(start_timeout_s,
                                                                        monkeypatch):
    """A new publisher process that is not yet ready (stopped while it imports: as on a loaded
    machine, where its start-up takes longer than PUBLISHER_STALL_S) is not taken for a stalled
    one while the pipe fills: once it runs it publishes, and it was never replaced (the
    stall's timeout counted from its first pipe write killed it, then each replacement, in a
    row). One that is not ready within PUBLISHER_START_S (made 3 s here) is replaced."""

    import lambda_control_loop.control_loop_node as loop_node
    from ros_helpers import make_node, ros_context, spinning
    if start_timeout_s is not None:
        monkeypatch.setattr(loop_node, 'PUBLISHER_START_S', start_timeout_s)
    with ros_context() as ctx:
        node = make_node(loop_node.ControlLoopNode, ctx, plant_model='ffrf', gc_mode='default')
        first = node.publisher_process
        os.kill(first.pid, signal.SIGSTOP)
        ready_when_stopped = node.publisher_ready.is_set()
        reader, counters = truth_counters(ctx)
        try:
            with spinning(ctx, node, reader):
                if start_timeout_s is None:
                    time.sleep(loop_node.PUBLISHER_STALL_S + 3.0)
                    os.kill(first.pid, signal.SIGCONT)
                else:
                    assert wait_for(lambda: node.publisher_restarts == 1, 60)
                    # its replacement gets the real start-up time (on a loaded machine 3 s
                    # are too short for any)
                    monkeypatch.setattr(loop_node, 'PUBLISHER_START_S', 60.0)
                assert wait_for(lambda: len(counters) > 100, 60), 'the topics never came'
        finally:
            if first.is_alive():
                first.kill()
            reader.destroy_node()
            node.destroy_node()
    assert not ready_when_stopped        # stopped within its start-up
    if start_timeout_s is None:
        assert node.publisher_restarts == 0 and first.exitcode == 0
    else:
        assert first.exitcode == -signal.SIGKILL and node.publisher_process is not first


def test_a_stalled_publisher_process_is_replaced_and_the_topics_resume():
    """Real time: the loop's publisher process stuck (SIGSTOP: as a publish that blocks in the
    middleware, e.g. on the port of a reader that was killed) is killed once it has taken no
    records for PUBLISHER_STALL_S, and a new one publishes the robot's topics again; the loop
    itself never waited (the robot's clock went on: its sample counter kept counting)."""

    from lambda_control_loop.control_loop_node import PUBLISHER_STALL_S, ControlLoopNode
    from ros_helpers import make_node, ros_context, spinning
    with ros_context() as ctx:
        node = make_node(ControlLoopNode, ctx, plant_model='ffrf', gc_mode='default')
        reader, counters = truth_counters(ctx)
        first = node.publisher_process
        try:
            with spinning(ctx, node, reader):
                assert wait_for(lambda: len(counters) > 100, 60)
                os.kill(first.pid, signal.SIGSTOP)
                stopped_at, stopped_counter = time.monotonic(), node.loop.counter
                assert wait_for(lambda: node.publisher_restarts == 1, 60)
                replaced_after = time.monotonic() - stopped_at
                restarted_counter, seen = node.loop.counter, len(counters)
                assert wait_for(lambda: counters[-1] >= restarted_counter, 60), \
                    'the topics never resumed'
                resumed = counters[seen:]
        finally:
            if first.is_alive():
                first.kill()
            reader.destroy_node()
            node.destroy_node()
    report('publisher process stalled', replaced_after_s=replaced_after)
    assert first.exitcode == -signal.SIGKILL and node.publisher_process is not first
    assert replaced_after >= PUBLISHER_STALL_S
    # the loop went on while the old one stood (robot time: at least a second of samples
    # in those 5 s), and the new one publishes the samples since, in order (first the
    # outbox's oldest, up to outbox_size records back)
    assert restarted_counter > stopped_counter + 1000
    assert all(b > a for a, b in zip(resumed, resumed[1:]))
