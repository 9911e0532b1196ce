"""The command delay (robot.yaml, control.command_delay_samples) is one delay line, the command
supervisor's, and every deployment and study honours it: with a delay of two samples the
offline closed loop, the in-process loop's thread and the separate deployment (simulator and
controller nodes over topics, in lockstep) give the same run, sample for sample; one sample of
delay gives another run.

Ideal sensors: at rest before the path nothing moves the robot, so runs whose path starts at
different robot times (the offline loop starts right after the tare, the nodes after
discovery) agree to round-off from the path's start on (lambda_control.closed_loop)."""
import pytest
import yaml
from rclpy.qos import HistoryPolicy

from lambda_common.stamps import to_seconds
from lambda_common.topics import GROUND_TRUTH_TOPIC, REFERENCE_TOPIC, loop_qos, reference_qos
from lambda_control import assembly
from lambda_control.closed_loop import run_closed_loop
from lambda_control.control_loop import PostedReference
from lambda_control.inversion import compute_feedforward
from lambda_control.paths import make_path
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import simulated_robot
from lambda_hardware.supervisor import WATCHDOG_RAMP_TIME, WATCHDOG_TIMEOUT, CommandSupervisor

LAW, PLANT, PATH = 'pd', 'ffrf', 'line'
SAME = 1e-9           # m: round-off between rests of different lengths (test_experiment.py)


def robot(delay: int):
    return default_parameters().with_overrides({'sensors.ideal': True,
                                                'control.command_delay_samples': delay})


@pytest.fixture(scope='module')
def trajectory():
    built = assembly.build(robot(2), LAW)
    reduced = built.reduced
    return compute_feedforward(reduced, make_path(PATH, reduced.tip_position(reduced.home()[0]),
                                                  sample_rate=built.params.control_rate))


def by_ms(times, tips, t0: float, horizon: float) -> dict:
    """{ms since the path's start: tip (x, y) in m} over the path's horizon."""
    return {round(1000 * (t - t0)): (float(x), float(y)) for t, (x, y) in zip(times, tips)
            if -1e-9 <= t - t0 <= horizon + 1e-9}


def largest_difference(a: dict, b: dict) -> float:
    common = a.keys() & b.keys()
    assert len(common) > 0.95 * max(len(a), len(b)), (len(a), len(b), len(common))
    return max(abs(a[k][i] - b[k][i]) for k in common for i in (0, 1))


def offline(params, traj, controller_params=None) -> dict:
    """The offline closed loop on the robot ``params``, its controller built for
    ``controller_params`` (default: the same)."""
    run = run_closed_loop(simulated_robot(params, PLANT),
                          assembly.build(controller_params or params, LAW), traj)
    return by_ms(run.t, run.tip, 0.0, traj.t[-1])


def loop_thread(params, traj, t0: float = 1.0) -> dict:
    """The in-process loop as the control loop node runs it: its own thread in lockstep, the
    path posted ahead for robot time t0 (after the tare), the records taken by this thread."""
    built = assembly.build(params, LAW)
    loop = built.control_loop(simulated_robot(params, PLANT),
                              CommandSupervisor.for_robot(params, WATCHDOG_TIMEOUT,
                                                          WATCHDOG_RAMP_TIME),
                              clock_mode='lockstep', outbox_size=100)
    loop.post_reference(PostedReference('g', t0, traj.t, traj.q_i.ravel(), traj.qd_i.ravel(),
                                        traj.qdd_i.ravel(), traj.force.ravel(),
                                        traj.tip.ravel()))
    records = []
    loop.start()
    try:
        while not records or records[-1].time < t0 + traj.t[-1] + 0.01:
            records += loop.take_records(1.0)
            assert loop.error is None and loop.running
    finally:
        loop.stop()
    assert loop.references_rejected == loop.references_late == 0
    return by_ms([r.time for r in records], [r.sample.tip for r in records], t0, traj.t[-1])


def test_the_delay_line_is_the_supervisors_and_the_loop_honours_it(trajectory):
    two = offline(robot(2), trajectory)
    assert largest_difference(two, loop_thread(robot(2), trajectory)) < SAME
    # the comparison sees a delay line that is not honoured: a robot whose commands act one
    # sample earlier than its controller's feedforward lead assumes (a loop hard-coding one
    # sample of delay while the controller leads by 2.5 periods) is another run. (Delay and
    # lead agreeing, one sample or two give the same run: the lead compensates the delay.)
    early = offline(robot(1), trajectory, controller_params=robot(2))
    assert largest_difference(two, early) > 1000 * SAME


@pytest.mark.slow
def test_the_separate_deployment_honours_the_delay(tmp_path, trajectory):
    """Simulator and controller nodes over topics (lockstep, one process), the trajectory node
    streaming the path: the offline closed loop's run with the same two samples of delay."""
    import rclpy
    from rclpy.action import ActionClient

    from lambda_common.topics import FOLLOW_PATH_ACTION
    from lambda_controller.controller_node import ControllerNode
    from lambda_controller.trajectory_node import TrajectoryNode
    from lambda_msgs.action import FollowPath
    from lambda_msgs.msg import ReferenceChunk, RobotState
    from lambda_robot_sim.simulator_node import SimulatorNode
    from ros_helpers import make_node, ros_context, spinning, wait_for

    params = robot(2)
    robot_file = tmp_path / 'robot_delay2.yaml'
    robot_file.write_text(yaml.safe_dump(params.data))
    tips, starts = [], []
    with ros_context() as ctx:
        sim = make_node(SimulatorNode, ctx, clock_mode='lockstep', plant_model=PLANT,
                        robot_parameters=str(robot_file), gc_mode='default',
                        lockstep_timeout=1.0)
        ctl = make_node(ControllerNode, ctx, control_law=LAW, use_sim_time=True,
                        robot_parameters=str(robot_file), gc_mode='default', state_timeout=2.0)
        trj = make_node(TrajectoryNode, ctx, use_sim_time=True, cache_dir=str(tmp_path),
                        robot_parameters=str(robot_file), gc_mode='default', state_timeout=5.0)
        probe = rclpy.create_node('probe', context=ctx)
        # every sample, as the recorder takes them: a reliable reader that keeps all it has not
        # taken holds the lockstep simulator back (lambda_common.pacing); one that keeps the
        # last 10 lost 5 % of them when this process's threads fell behind
        every_sample = loop_qos(simulated_time=True)
        every_sample.history = HistoryPolicy.KEEP_ALL
        probe.create_subscription(
            RobotState, GROUND_TRUTH_TOPIC,
            lambda m: tips.append((to_seconds(m.header.stamp), (m.tip_position.x,
                                                                 m.tip_position.y))),
            every_sample)
        probe.create_subscription(ReferenceChunk, REFERENCE_TOPIC,
                                  lambda m: starts.append(to_seconds(m.header.stamp)),
                                  reference_qos())
        client = ActionClient(probe, FollowPath, FOLLOW_PATH_ACTION)
        with spinning(ctx, sim, ctl, trj, probe):
            assert client.wait_for_server(timeout_sec=20)
            assert wait_for(lambda: sim.counter > 10, 20), 'lockstep did not start'
            goal = client.send_goal_async(FollowPath.Goal(path_name=PATH))
            assert wait_for(goal.done, 30) and goal.result().accepted
            result = goal.result().get_result_async()
            assert wait_for(result.done, 300), 'the goal did not finish'
            assert result.result().result.success, result.result().result.message
    assert ctl.late_references == 0 and ctl.rejected_references == 0
    assert sim.supervisor.delay_samples == 2
    separate = by_ms([t for t, _ in tips], [tip for _, tip in tips], min(starts),
                     trajectory.t[-1])
    assert largest_difference(offline(params, trajectory), separate) < SAME
