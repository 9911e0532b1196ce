"""Closed loop through the real topics, in lockstep: simulator, controller and trajectory nodes
in one process (private context, isolated domain) follow the line path; the tip RMS error agrees
with the offline closed loop of the same configuration."""
import re

import numpy as np
import pytest
import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient

from lambda_common.topics import FOLLOW_PATH_ACTION
from lambda_control.controller import Mode
from lambda_controller.controller_node import ControllerNode
from lambda_controller.trajectory_node import TrajectoryNode
from lambda_msgs.action import FollowPath
from lambda_robot_sim.simulator_node import SimulatorNode
from offline import offline_metrics
from ros_helpers import make_node, ros_context, spinning, wait_for
from stack import FORCE_LIMIT, report


def action_client(ctx):
    """A node with a FollowPath action client."""
    client_node = rclpy.create_node('test_client', context=ctx)
    return client_node, ActionClient(client_node, FollowPath, FOLLOW_PATH_ACTION)


def ffrf_lockstep_nodes(ctx, tmp_path, **trajectory):
    """Simulator (ffrf plant), r-nlc controller and trajectory node (``trajectory``: its
    parameters) in lockstep on the context ``ctx``."""
    sim = make_node(SimulatorNode, ctx, clock_mode='lockstep', gc_mode='default',
                    lockstep_timeout=1.0, plant_model='ffrf')
    ctl = make_node(ControllerNode, ctx, control_law='r-nlc', use_sim_time=True,
                    gc_mode='default', state_timeout=2.0)
    trj = make_node(TrajectoryNode, ctx, use_sim_time=True, cache_dir=str(tmp_path),
                    gc_mode='default', state_timeout=5.0, **trajectory)
    return sim, ctl, trj


@pytest.mark.slow
def test_lockstep_line_matches_offline(tmp_path):
    law = 'r-nlc'
    with ros_context() as ctx:
        sim = make_node(SimulatorNode, ctx, clock_mode='lockstep', gc_mode='default',
                        lockstep_timeout=1.0)
        ctl = make_node(ControllerNode, ctx, control_law=law, use_sim_time=True,
                        gc_mode='default', state_timeout=2.0)
        trj = make_node(TrajectoryNode, ctx, use_sim_time=True, cache_dir=str(tmp_path),
                        gc_mode='default', state_timeout=5.0)
        client_node, client = action_client(ctx)
        with spinning(ctx, sim, ctl, trj, client_node):
            assert client.wait_for_server(timeout_sec=20)
            assert wait_for(lambda: sim.counter > 10, 20), 'lockstep did not start'
            goal = client.send_goal_async(FollowPath.Goal(path_name='line'))
            assert wait_for(goal.done, 30)
            handle = goal.result()
            assert handle.accepted

            # on simulated time the whole 3 s line is streamed at once (10 s lookahead), long
            # before the robot gets there: the simulator does not wait for references
            def buffered_s():
                return ctl.core.refs.end_time - ctl.core.refs.times[0] if ctl.core.refs else 0.0
            assert wait_for(lambda: buffered_s() >= 3.0 - 1e-6, 20)
            assert ctl.core.last_time < ctl.core.refs.end_time - 2.0
            result = handle.get_result_async()
            assert wait_for(result.done, 180), 'the goal did not finish'
            res = result.result().result
    assert res.success, res.message
    assert res.error_code == FollowPath.Result.SUCCESSFUL
    # paths.yaml's default tolerances applied, the robot at rest near the path's end
    assert (res.path_tolerance_mm, res.goal_tolerance_mm) == (50.0, 10.0)
    assert 0.0 <= res.final_error_mm < 1.0
    assert ctl.late_references == 0
    # the same loop as the offline closed loop (one-sample delay, same lead); the action's RMS
    # is taken over the 100 Hz monitor samples, the offline one over every sample
    offline = offline_metrics('line', law)['rms_error_mm']
    assert res.rms_error_mm == pytest.approx(offline, rel=0.10)
    assert res.peak_force_n < FORCE_LIMIT


# m/s per sample (1 ms): above the eight's own largest change of the desired sled speed
# (25 m/s^2 at its sharpest turn), below any jump onto another trajectory
SPEED_STEP = 0.03


@pytest.mark.slow
def test_cancel_stops_at_once_without_a_jump_and_reset_restarts(tmp_path):
    """A cancel of the eight at full speed: the goal's references end where the cancel found
    them and the controller brings the sleds to rest from that desired state (SledStop), so
    the desired sled speed goes on without a jump and no reference arrives late; the goal
    returns CANCELED once the robot is at rest. Judged from the controller's own decisions,
    sample by sample in robot time (the stop planned after the cancel used to be joined part
    way: a jump of the desired speed, a reference counted late). Then a new goal away from
    the path's start is refused, and a reset restarts."""
    from lambda_common.topics import RESET_SERVICE
    from lambda_msgs.srv import ResetSimulator
    with ros_context() as ctx:
        # the ffrf plant: the stop is the controller's, and this test runs 7 s of robot time
        # in one process (the exact plant: the lockstep line test)
        sim, ctl, trj = ffrf_lockstep_nodes(ctx, tmp_path, stop_time=0.5)
        client_node, client = action_client(ctx)
        reset = client_node.create_client(ResetSimulator, RESET_SERVICE)
        speeds = []
        from lambda_common.topics import GROUND_TRUTH_TOPIC, loop_qos
        from lambda_msgs.msg import RobotState
        statuses = []

        def on_state(m):
            speeds.append((m.counter, max(abs(v) for v in m.sled_velocity),
                           max(map(abs, m.applied_force))))
            statuses.append(m.status)
        client_node.create_subscription(RobotState, GROUND_TRUTH_TOPIC, on_state, loop_qos())
        # every decision of the controller: (robot time s, mode, desired sled velocity m/s,
        # commanded force N)
        decisions = []
        decide = ctl.core.decide

        def recorded(t, estimate):
            d = decide(t, estimate)
            decisions.append((t, d.mode, None if d.ref is None else d.ref.qd[:2].copy(),
                              d.force))
            return d
        ctl.core.decide = recorded
        with spinning(ctx, sim, ctl, trj, client_node):
            assert client.wait_for_server(timeout_sec=20)
            assert wait_for(lambda: sim.counter > 10, 20)
            progress = [0.0]
            goal = client.send_goal_async(
                FollowPath.Goal(path_name='eight'),
                feedback_callback=lambda fb: progress.append(fb.feedback.progress))
            assert wait_for(goal.done, 30) and goal.result().accepted
            # cancel in the middle of the motion (horizon 4 s: pre 1 s, figure 2 s, post 1 s)
            assert wait_for(lambda: progress[-1] > 0.5, 120)
            cancel_at, decided = sim.counter, len(decisions)
            cancel = goal.result().cancel_goal_async()
            assert wait_for(cancel.done, 30)
            result = goal.result().get_result_async()
            assert wait_for(result.done, 60)
            res = result.result()
            assert res.status == GoalStatus.STATUS_CANCELED, res.result.message
            assert res.result.message.startswith('cancelled: brought to rest'), \
                res.result.message
            stopped = sim.counter
            # (in-process lockstep after a cancel runs at 20-30 steps/s on a small machine)
            assert wait_for(lambda: sim.counter > stopped + 3000, 300)
            after = decisions[decided:]
            # in robot time: the decision the stop started on, and the cancel's
            first_stop = next(i for i, d in enumerate(after) if d[1] != Mode.TRACK)
            t_cancel, t_stop = after[0][0], after[first_stop][0]
            tracked = [d for d in decisions[:decided] if d[1] == Mode.TRACK]
            moving = np.abs(after[first_stop - 1][2]).max()
            steps = [np.abs(b[2] - a[2]).max() for a, b in zip(after, after[1:])]
            force_steps = [np.abs(np.subtract(b[3], a[3])).max() for a, b in
                           zip(after, after[1:])]
            before = [np.abs(np.subtract(b[3], a[3])).max()
                      for a, b in zip(tracked[-500:], tracked[-499:])]
            at_rest = [d for d in after if d[0] >= t_stop + trj.v['stop_time']]
            report('cancel in lockstep (eight)', stop_after_cancel_s=t_stop - t_cancel,
                   desired_sled_speed_m_s=moving, largest_speed_step_m_s=max(steps),
                   largest_command_step_n=max(force_steps),
                   largest_command_step_before_n=max(before),
                   late_references=ctl.late_references)
            assert max(steps) < SPEED_STEP
            assert ctl.late_references == 0
            assert moving > 0.2                           # m/s: the cancel came in motion
            # at rest after stop_time: the desired sleds still, the robot held there
            assert at_rest and all(np.abs(d[2]).max() < 1e-9 for d in at_rest)
            # what still moves the sleds afterwards is the decaying vibration of the arm (the
            # cancel came in full motion), a small fraction of the speed they had (the phase
            # of that vibration varies between runs, so no finer comparison is made)
            def peak(a, b):
                return max(v for c, v, _ in speeds if a < c < b)
            measured = peak(cancel_at - 300, cancel_at)
            assert measured > 0.05
            assert peak(stopped + 2000, stopped + 3000) < 0.1 * measured
            # stopping the eight from full speed may touch the force limit briefly; never beyond
            assert max(f for c, _, f in speeds if c > cancel_at) <= FORCE_LIMIT
            assert all(st != RobotState.STATUS_FAULT for st in statuses)
            # stopped away from the start of the path: a new goal is refused, nothing moves
            again = client.send_goal_async(FollowPath.Goal(path_name='eight'))
            assert wait_for(again.done, 30) and again.result().accepted
            refused = again.result().get_result_async()
            assert wait_for(refused.done, 60)
            assert not refused.result().result.success
            assert 'from the start of path' in refused.result().result.message
            assert reset.wait_for_service(timeout_sec=10)
            done = reset.call_async(ResetSimulator.Request(use_home=True))
            assert wait_for(done.done, 20) and done.result().success
            # the controller notices the reset (counter went back) and holds the new pose
            assert wait_for(lambda: sim.counter > 200, 30)
            assert abs(sim.sample.q[0]) < 1e-4 and abs(sim.sample.q[1] - 0.35) < 1e-4
            bad = reset.call_async(ResetSimulator.Request(use_home=False,
                                                          sled_position=[0.0, 2.0]))
            assert wait_for(bad.done, 20)
            assert not bad.result().success and 'rail travel' in bad.result().message


def run_goal(client, goal, timeout=180):
    """Send ``goal`` and return its result (the FollowPath result message)."""
    sent = client.send_goal_async(goal)
    assert wait_for(sent.done, 30) and sent.result().accepted
    result = sent.result().get_result_async()
    assert wait_for(result.done, timeout), 'the goal did not finish'
    return result.result().result


@pytest.mark.slow
def test_a_goal_out_of_its_tolerances_aborts(tmp_path):
    """As joint_trajectory_controller's goals: a tip error beyond the goal tolerance at the end
    of the horizon aborts the goal with its metrics; a robot that does not follow (its drives
    off) leaves the default path tolerance and the goal aborts mid-path, where the eight or the
    line would otherwise "succeed" with the robot standing still."""
    from lambda_common.topics import RESET_SERVICE
    from lambda_msgs.srv import ResetSimulator
    with ros_context() as ctx:
        sim, ctl, trj = ffrf_lockstep_nodes(ctx, tmp_path)
        client_node, client = action_client(ctx)
        reset = client_node.create_client(ResetSimulator, RESET_SERVICE)
        with spinning(ctx, sim, ctl, trj, client_node):
            assert client.wait_for_server(timeout_sec=20)
            assert wait_for(lambda: sim.counter > 10, 20)
            # 0.1 um at the end: the ffrf robot tracks to microns, not to that
            res = run_goal(client, FollowPath.Goal(path_name='line', goal_tolerance_mm=1e-4))
            assert not res.success and res.error_code == \
                FollowPath.Result.GOAL_TOLERANCE_VIOLATED, res.message
            assert 'goal tolerance violated' in res.message and '(tolerance 0.0 mm)' in res.message
            assert res.goal_tolerance_mm == 1e-4 and res.path_tolerance_mm == 50.0
            assert 1e-4 < res.final_error_mm < 1.0 and 0.0 < res.rms_error_mm < 1.0
            assert reset.wait_for_service(timeout_sec=10)
            done = reset.call_async(ResetSimulator.Request(use_home=True))
            assert wait_for(done.done, 20) and done.result().success
            # the drives off: the controller commands, the robot stays where it is
            assert sim.trigger_deactivate() is not None and not sim.supervisor.enabled
            res = run_goal(client, FollowPath.Goal(path_name='line'))
            assert not res.success and res.error_code == \
                FollowPath.Result.PATH_TOLERANCE_VIOLATED, res.message
            seen = re.match(r'path tolerance violated: tip error ([\d.]+) mm', res.message)
            assert seen and float(seen.group(1)) >= 50.0, res.message
            assert np.isnan(res.final_error_mm)
            # it did not follow the 150 mm line (on the frictionless ffrf rail the sleds drift a
            # little after the drives ramped off the hold force)
            assert np.hypot(*(sim.sample.tip - trj.home_tip)) < 0.01
