"""Managed nodes: the simulator, the controller and the in-process control loop driven
through their lifecycle services (separate processes, real time, the ffrf plant), every
transition, a deactivation mid-motion, an activation while a goal runs, a failed configure
reported with its reason by the experiment runner."""
import signal
import time

import pytest

from lambda_common.topics import (
    COMMAND_TOPIC,
    GROUND_TRUTH_MONITOR_TOPIC,
    GROUND_TRUTH_TOPIC,
    REFERENCE_TOPIC,
    SENSOR_TOPIC,
)
from lambda_msgs.msg import ControllerStatus, RobotState
from ros_helpers import ros2_run, wait_for
from stack import FORCE_LIMIT, ROS2, report, running_stack, start_motion, wait_result

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(ROS2 is None, reason='no ros2 command (source tools/env.sh)')]

RAMP = 0.02                     # lambda.yaml: watchdog_ramp_time, the drives' ramp to zero
MANUAL = 'autostart:=false'


def states_after(probe, t):
    """(stamp, force, status) of the states received after monotonic time ``t``."""
    return [(stamp, f, st) for rx, _, f, st, _, _, stamp in probe.states if rx > t]


def from_first(probe, received: int, status: int):
    """(stamp, force, status) of the states from the first one in ``status`` among those
    received after the first ``received`` ([] until there is one)."""
    states = [(stamp, f, st) for _, _, f, st, _, _, stamp in probe.states[received:]]
    first = next((i for i, (_, _, st) in enumerate(states) if st == status), None)
    return [] if first is None else states[first:]


def quiet(series, seconds: float) -> bool:
    """Whether nothing was received (receive time first in each entry) for ``seconds``."""
    return not series or time.monotonic() - series[-1][0] > seconds


def grows(read, seconds: float = 0.5) -> bool:
    """Whether the list ``read()`` returns (e.g. the probe's commands) gets longer within
    ``seconds``."""
    n = len(read())
    return wait_for(lambda: len(read()) > n, seconds)


RESTING = (5.0, 7.0)     # s after a deactivation: the window in which the sleds must rest
                         # (2 s: a probe starved beside a CPU hog once received no sample
                         # stamped in a 1 s window)


def sled_speed(probe, t0: float, t1: float) -> float:
    """Largest sled speed (m/s) in the states stamped in [t0, t1] (robot time, s)."""
    speeds = [abs(v) for *_, st, vel, _, stamp in probe.states if t0 <= stamp <= t1
              for v in vel]
    assert speeds, f'no state stamped in [{t0:.3f}, {t1:.3f}] s received'
    return max(speeds)


def test_simulator_and_controller_through_every_transition(tmp_path):
    with running_stack(tmp_path) as (stack, probe):
        lc = probe.lifecycle
        stack.start_node('simulator', 'plant_model:=ffrf', MANUAL)
        stack.start_node('controller', MANUAL)
        assert wait_for(lambda: probe.node.count_publishers(GROUND_TRUTH_TOPIC) == 0
                        and lc.state('simulator') == 'unconfigured'
                        and lc.state('controller') == 'unconfigured', 30)
        assert not probe.states and not probe.commands      # unconfigured: nothing published

        # configure the robot: its sensors report, its drives are off
        assert lc.change('simulator', 'configure') and lc.state('simulator') == 'inactive'
        assert wait_for(lambda: len(probe.states) > 50, 30)
        assert all(st == RobotState.STATUS_DRIVES_OFF and f == (0.0, 0.0)
                   for _, _, f, st, *_ in probe.states)

        # configure the controller: it estimates and reports, but sends no command
        assert lc.change('controller', 'configure') and lc.state('controller') == 'inactive'
        configured = time.monotonic()
        assert wait_for(lambda: sum(s[0] > configured for s in probe.status) > 20, 30)
        assert all(s[1] == ControllerStatus.MODE_INACTIVE for s in probe.status)
        assert not probe.commands

        # activate the controller while the drives are off: commands, not applied
        assert lc.change('controller', 'activate') and lc.state('controller') == 'active'
        assert wait_for(lambda: len(probe.commands) > 50, 30)
        activated = time.monotonic()
        assert wait_for(lambda: len(states_after(probe, activated)) > 50, 30)
        assert all(st == RobotState.STATUS_DRIVES_OFF and f == (0.0, 0.0)
                   for _, f, st in states_after(probe, activated))

        # activate the robot: drives on, the controller's commands act (judged from the
        # first sample with the drives on: a loaded probe receives late, in bursts)
        received = probe.state_count
        assert lc.change('simulator', 'activate') and lc.state('simulator') == 'active'
        assert wait_for(lambda: len(from_first(probe, received, RobotState.STATUS_OK)) > 200,
                        30)
        late = from_first(probe, received, RobotState.STATUS_OK)[100:]
        assert sum(st == RobotState.STATUS_OK for _, _, st in late) > 0.9 * len(late)
        # a second activation is not a transition of an active node: refused, nothing changes
        assert not lc.change('controller', 'activate') and lc.state('controller') == 'active'
        assert not lc.change('simulator', 'activate') and lc.state('simulator') == 'active'

        # deactivate the robot: the force ramps to zero, commands are answered, not applied
        received = probe.state_count
        assert lc.change('simulator', 'deactivate') and lc.state('simulator') == 'inactive'
        assert wait_for(lambda: len(from_first(probe, received, RobotState.STATUS_DRIVES_OFF))
                        > 100, 30)
        after = from_first(probe, received, RobotState.STATUS_DRIVES_OFF)
        first_off = after[0][0]
        assert all(st == RobotState.STATUS_DRIVES_OFF for stamp, _, st in after
                   if stamp >= first_off)
        assert all(f == (0.0, 0.0) for stamp, f, _ in after if stamp > first_off + RAMP + 0.002)
        assert grows(lambda: probe.commands)
        assert lc.change('simulator', 'activate')
        on_again = time.monotonic()
        assert wait_for(lambda: sum(st == RobotState.STATUS_OK for _, _, st in
                                    states_after(probe, on_again)) > 50, 30)

        # deactivate the controller: it holds the robot (commands go on), status INACTIVE
        assert lc.change('controller', 'deactivate') and lc.state('controller') == 'inactive'
        held = time.monotonic()
        assert probe.first_status(ControllerStatus.MODE_INACTIVE, held, 10) is not None
        assert grows(lambda: probe.commands)
        # clean it up: no more commands; the robot's watchdog takes over
        assert lc.change('controller', 'cleanup') and lc.state('controller') == 'unconfigured'
        cleaned = time.monotonic()
        assert wait_for(lambda: any(st == RobotState.STATUS_WATCHDOG
                                    for _, _, st in states_after(probe, cleaned)), 30)
        assert wait_for(lambda: quiet(probe.commands, 0.5), 30)
        # configured and activated again, it commands again
        assert lc.change('controller', 'configure') and lc.change('controller', 'activate')
        assert grows(lambda: probe.commands, 30)

        # the robot: cleanup needs it inactive; then nothing is published
        assert not lc.change('simulator', 'cleanup')
        assert lc.change('simulator', 'deactivate') and lc.change('simulator', 'cleanup')
        assert lc.state('simulator') == 'unconfigured'
        assert wait_for(lambda: probe.node.count_publishers(GROUND_TRUTH_TOPIC) == 0, 10)
        assert wait_for(lambda: quiet(probe.states, 0.5), 30)
        n = len(probe.states)
        # and it comes back from the start
        assert lc.change('simulator', 'configure') and lc.change('simulator', 'activate')
        assert wait_for(lambda: len(probe.states) > n + 100, 30)

        for name in ('controller', 'simulator'):
            assert lc.change(name, 'shutdown') and lc.state(name) == 'finalized'
        codes = stack.stop()
        assert codes == {'simulator': 0, 'controller': 0}, codes


def test_deactivate_mid_motion_stops_smoothly_and_holds_then_activate_during_a_goal(tmp_path):
    with running_stack(tmp_path) as (stack, probe):
        lc = probe.lifecycle
        stack.start_node('simulator', 'plant_model:=ffrf')
        stack.start_node('controller')                     # autostart: active at once
        stack.start_node('trajectory', f'cache_dir:={tmp_path}')
        assert wait_for(lambda: probe.connected(subscribers=(SENSOR_TOPIC, REFERENCE_TOPIC,
                                                             GROUND_TRUTH_MONITOR_TOPIC))
                        and len(probe.commands) > 100, 90), stack.log('controller')
        assert lc.state('controller') == 'active' and lc.state('simulator') == 'active'
        assert lc.connect('controller')          # the deactivation must come in mid-motion

        first_command = probe.command_count      # every attempt's commands are judged
        attempts = 0
        # a retry of the set-up (the deactivation landing in motion); no assertion is retried
        for _ in range(3):
            attempts += 1
            goal = start_motion(probe)
            commanded = probe.command_count
            # the first INACTIVE status since the request (a loaded machine can take seconds
            # to confirm the transition; statuses received by then are not the switch), and not
            # one of an earlier attempt that a lagging probe receives late
            requested, requested_wall = time.monotonic(), time.time()
            assert lc.change('controller', 'deactivate')
            result = wait_result(goal, 20)
            inactive = probe.first_status(ControllerStatus.MODE_INACTIVE, requested, 10,
                                          stamped_after=requested_wall - 1.0)
            assert result is not None and inactive is not None
            t_off = inactive[2]
            assert wait_for(lambda t_off=t_off: probe.states[-1][6] > t_off + RESTING[1], 20)
            moving = sled_speed(probe, t_off - 0.5, t_off)
            if moving > 0.05:                  # it came in motion, as it must for this test
                break
            # a loaded machine can answer the lifecycle requests seconds late, after the
            # motion: again, from home
            assert lc.change('controller', 'activate') and probe.reset()
            time.sleep(0.5)
        stopping = sled_speed(probe, t_off + 0.6, t_off + 1.0)     # stop_time 0.5 s
        resting = sled_speed(probe, t_off + RESTING[0], t_off + RESTING[1])
        after = [(f, st) for *_, f, st, _, _, stamp in probe.states if stamp > t_off]
        watchdog = sum(st == RobotState.STATUS_WATCHDOG for _, st in after)
        report('controller deactivated mid-motion', sled_speed_mm_s=1e3 * moving,
               speed_0_6_to_1_s_mm_s=1e3 * stopping, speed_5_to_7_s_mm_s=1e3 * resting,
               watchdog_samples=watchdog, samples=len(after), attempts=attempts)
        assert moving > 0.05, 'no deactivation came in motion in 3 goals'
        assert not result.result.success and 'deactivated' in result.result.message
        # stopped: the sleds at rest after stop_time, held there (commands went on)
        assert stopping < 0.25 * moving and resting < 0.005
        assert len(probe.commands) > commanded + 3000
        # the stop asked for no more than the drives give (the requested force: the robot's
        # saturation would hide more in the applied one)
        assert all(max(map(abs, f)) <= FORCE_LIMIT for _, _, f in probe.commands[first_command:])
        assert all(max(map(abs, f)) <= FORCE_LIMIT for f, _ in after)
        assert all(st in (RobotState.STATUS_OK, RobotState.STATUS_WATCHDOG) for _, st in after)
        assert watchdog < 0.1 * len(after)     # over topics a stall may ramp a few samples
        assert all(ok for *_, ok, _ in probe.states)

        # active again, holding where it stopped; back home, then a goal runs while the
        # controller is told to activate again: refused (already active), the goal unharmed
        assert lc.change('controller', 'activate')
        assert probe.reset()
        time.sleep(0.5)
        seen = len(probe.status)
        goal = probe.send_goal('line')
        assert goal is not None
        assert wait_for(lambda: any(s[1] == ControllerStatus.MODE_TRACK
                                    for s in probe.status[seen:]), 30)
        assert not lc.change('controller', 'activate') and lc.state('controller') == 'active'
        result = wait_result(goal, 60)
        assert result is not None and result.result.success, result.result.message
        assert result.result.rms_error_mm < 5.0


def test_control_loop_through_its_transitions(tmp_path):
    """The in-process loop: configure (loop runs, drives off, controller inactive), activate,
    deactivate mid-motion (smooth stop and hold), cleanup and configure again."""
    with running_stack(tmp_path) as (stack, probe):
        lc = probe.lifecycle
        stack.start_node('control_loop', 'plant_model:=ffrf', MANUAL)
        stack.start_node('trajectory', f'cache_dir:={tmp_path}')
        assert wait_for(lambda: lc.state('control_loop') == 'unconfigured', 30)
        assert lc.change('control_loop', 'configure')
        assert wait_for(lambda: len(probe.states) > 100 and len(probe.status) > 10, 30)
        assert all(st == RobotState.STATUS_DRIVES_OFF and f == (0.0, 0.0)
                   for _, _, f, st, *_ in probe.states)
        assert all(s[1] == ControllerStatus.MODE_INACTIVE for s in probe.status)
        assert not probe.commands
        assert lc.change('control_loop', 'activate')
        assert grows(lambda: probe.commands, 10)
        assert wait_for(lambda: probe.connected(subscribers=(REFERENCE_TOPIC,
                                                             GROUND_TRUTH_MONITOR_TOPIC)), 30)

        assert lc.connect('control_loop')
        goal = start_motion(probe)
        requested = time.monotonic()           # the first INACTIVE since the request
        assert lc.change('control_loop', 'deactivate')
        result = wait_result(goal, 20)
        assert result is not None and 'deactivated' in result.result.message
        t_off = probe.first_status(ControllerStatus.MODE_INACTIVE, requested, 10)[2]
        assert wait_for(lambda: probe.states[-1][6] > t_off + RESTING[1], 20)
        moving = sled_speed(probe, t_off - 0.5, t_off)
        resting = sled_speed(probe, t_off + RESTING[0], t_off + RESTING[1])
        after = [(f, st) for *_, f, st, _, _, stamp in probe.states if stamp > t_off]
        report('control loop deactivated mid-motion', sled_speed_mm_s=1e3 * moving,
               speed_5_to_7_s_mm_s=1e3 * resting, samples=len(after))
        assert moving > 0.05 and resting < 0.005
        # held by its own commands: no watchdog sample at all in the in-process loop
        assert all(st == RobotState.STATUS_OK and max(map(abs, f)) <= FORCE_LIMIT
                   for f, st in after)

        assert lc.change('control_loop', 'cleanup')
        assert wait_for(lambda: probe.node.count_publishers(COMMAND_TOPIC) == 0, 20)
        n = len(probe.states)
        time.sleep(0.5)
        assert len(probe.states) == n
        assert lc.change('control_loop', 'configure') and lc.change('control_loop', 'activate')
        assert wait_for(lambda: len(probe.states) > n + 200, 30)
        assert grows(lambda: probe.commands, 10)
        codes = stack.stop()
        assert codes['control_loop'] == 0, stack.log('control_loop')


def test_the_runner_reports_a_node_that_fails_to_configure_with_its_reason(tmp_path):
    import yaml

    from lambda_bringup.experiment import default_params_file
    from lambda_dynamics.parameters import DEFAULT_PATH
    robot = yaml.safe_load(DEFAULT_PATH.read_text())
    robot['arm1']['tip_mass'] = -0.1
    robot_file = tmp_path / 'robot.yaml'
    robot_file.write_text(yaml.safe_dump(robot))
    params = yaml.safe_load(default_params_file().read_text())
    params['control_loop']['ros__parameters']['robot_parameters'] = str(robot_file)
    params_file = tmp_path / 'params.yaml'
    params_file.write_text(yaml.safe_dump(params))
    result = ros2_run('lambda_bringup', 'experiment', '--path', 'line', '--lockstep',
                      '--params', str(params_file), '--record', str(tmp_path / 'run.mcap'),
                      timeout=180)
    assert result.returncode == 1, result.stdout + result.stderr
    assert 'control_loop failed to configure' in result.stderr, result.stderr
    assert 'arm1.tip_mass' in result.stderr
    assert 'Traceback' not in result.stderr


def test_an_unexpected_error_in_configure_releases_what_was_built_and_says_why(monkeypatch):
    """In-process: a failure late in configure (after the publishers exist) leaves the node
    unconfigured with nothing of it left, the reason kept; a later configure works."""
    from rclpy.lifecycle import TransitionCallbackReturn

    from lambda_common.topics import SENSOR_TOPIC as SENSORS
    from lambda_robot_sim import simulator_node
    from lambda_robot_sim.simulator_node import SimulatorNode
    from ros_helpers import make_node, ros_context

    def broken(*_args, **_kwargs):
        raise RuntimeError('test: messages cannot be built')
    with ros_context() as ctx:
        node = make_node(SimulatorNode, ctx, plant_model='ffrf', autostart=False,
                         gc_mode='default')
        try:
            with monkeypatch.context() as patch:
                patch.setattr(simulator_node.RobotMessages, 'for_robot', broken)
                assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
            assert 'messages cannot be built' in node.transition_error and not node.configured
            assert SENSORS not in [p.topic_name for p in node.publishers]
            assert node.robot is None                    # the plant was released too
            assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
            assert SENSORS in [p.topic_name for p in node.publishers]
        finally:
            node.destroy_node()


@pytest.mark.parametrize('deployment', ['separate', 'loop'])
def test_sigint_mid_motion_ends_at_rest(tmp_path, deployment):
    """SIGINT to the node that controls the robot, in mid-motion: it deactivates (the robot is
    brought to rest within stop_time and held), and only then does its process end, with exit
    code 0. Judged in robot time from the states' stamps, from the stop's INACTIVE status to
    the end of control: separate, the first state of the simulator's watchdog (the
    controller's commands ended with its process); in-process, the last state the loop
    published. The sleds moved before, are slow after stop_time and at rest at the end."""
    name = 'controller' if deployment == 'separate' else 'control_loop'
    with running_stack(tmp_path) as (stack, probe):
        if deployment == 'separate':
            stack.start_node('simulator', 'plant_model:=ffrf')
        stack.start_node(name, *(('plant_model:=ffrf',) if deployment == 'loop' else ()))
        stack.start_node('trajectory', f'cache_dir:={tmp_path}')
        assert wait_for(lambda: probe.connected(subscribers=(REFERENCE_TOPIC,
                                                             GROUND_TRUTH_MONITOR_TOPIC))
                        and len(probe.states) > 1000, 90), stack.log(name)
        goal = start_motion(probe)
        signalled, signalled_wall = stack.signal(name, signal.SIGINT), time.time()
        inactive = probe.first_status(ControllerStatus.MODE_INACTIVE, signalled, 20,
                                      stamped_after=signalled_wall - 1.0)
        assert inactive is not None, stack.log(name)
        assert stack.wait(name, 20) == 0, stack.log(name)
        result = wait_result(goal, 20)
        assert result is not None and not result.result.success
        assert 'deactivated' in result.result.message, result.result.message
        t_off = inactive[2]

        def watchdog_from():
            return min((stamp for _, _, _, st, _, _, stamp in probe.states
                        if st == RobotState.STATUS_WATCHDOG and stamp > t_off), default=None)
        if deployment == 'separate':
            assert wait_for(lambda: watchdog_from() is not None, 20)
        else:
            assert wait_for(lambda: quiet(probe.states, 1.0), 20)
    end = watchdog_from() if deployment == 'separate' else probe.states[-1][6]
    moving = sled_speed(probe, t_off - 0.5, t_off)
    stopped = sled_speed(probe, t_off + 0.6, t_off + 0.7)          # stop_time 0.5 s
    resting = sled_speed(probe, end - 0.05, end)
    report(f'SIGINT mid-motion ({deployment})', sled_speed_mm_s=1e3 * moving,
           speed_0_6_to_0_7_s_mm_s=1e3 * stopped, speed_at_the_end_mm_s=1e3 * resting,
           controlled_after_inactive_s=end - t_off)
    assert moving > 0.05, 'the signal came after the motion'
    assert stopped < 0.25 * moving and resting < 0.01
    assert end - t_off >= 0.5                       # controlled through the stop
    assert 'stop requested: bringing the robot to rest first' in stack.log(name)
