"""Simulator safety: the watchdog ramps the forces to zero when commands stop and recovers when
they return; malformed commands are rejected and counted; the state never holds NaN."""
import math

import pytest
import rclpy
from std_srvs.srv import Trigger

from lambda_common.topics import COMMAND_TOPIC, GROUND_TRUTH_TOPIC, loop_qos
from lambda_msgs.msg import ActuatorCommand, RobotState
from lambda_msgs.srv import ResetSimulator
from lambda_robot_sim.simulator_node import SimulatorNode
from ros_helpers import make_node, ros_context, spinning, wait_for
from stack import FORCE_LIMIT


class FakeController:
    """Answers every state with a constant force while `active`."""

    def __init__(self, ctx, force=(10.0, -5.0)):
        self.node = rclpy.create_node('fake_controller', context=ctx)
        self.pub = self.node.create_publisher(ActuatorCommand, COMMAND_TOPIC, loop_qos())
        self.states = []
        self.active = True
        self.force = list(force)
        self.node.create_subscription(RobotState, GROUND_TRUTH_TOPIC, self.on_state, loop_qos())

    def on_state(self, msg):
        self.states.append((msg.counter, tuple(msg.applied_force), msg.status,
                            tuple(msg.sled_position)))
        if self.active:
            self.pub.publish(ActuatorCommand(header=msg.header, state_counter=msg.counter,
                                             force=self.force))

    def send(self, counter, force):
        self.pub.publish(ActuatorCommand(state_counter=counter, force=force))


# samples the exact plant's drives need to follow a command to within their 0.01 N steps
# (1 ms lag: from the last ramp step, 0.5 N, to 0.005 N takes ln(100) = 4.6 lags)
DRIVE_SETTLE = {'ffrf': 0, 'exact': 8}


@pytest.mark.slow
@pytest.mark.parametrize('plant_model', ['ffrf', 'exact'])
def test_watchdog_ramps_to_zero_trips_and_recovers_after_the_acknowledge(plant_model):
    settle = DRIVE_SETTLE[plant_model]
    with ros_context() as ctx:
        # lockstep_timeout: the wall time the simulator waits for the fake's answer before it
        # steps without it; 5 ms let a loaded machine starve the fake (same executor) until its
        # answers were stale, so the watchdog fired while it was still answering
        sim = make_node(SimulatorNode, ctx, clock_mode='lockstep', watchdog_timeout=0.005,
                        watchdog_ramp_time=0.02, lockstep_timeout=0.05, gc_mode='default',
                        plant_model=plant_model)
        fake = FakeController(ctx)
        with spinning(ctx, sim, fake.node):
            assert wait_for(lambda: sim.counter > 100, 30)
            assert fake.states[-1][1] == (10.0, -5.0)
            fake.active = False
            stopped_at = sim.counter
            # timeout 5 steps + ramp 20 steps, + 5 steps for the command delay and the commands
            # still in flight when the fake controller stopped
            assert wait_for(lambda: sim.counter > stopped_at + 40 + settle, 30)
            after = [s for s in fake.states if s[0] > stopped_at + 5 + 20 + 5 + settle]
            assert after and all(f == (0.0, 0.0) for _, f, _, _ in after)
            # the ramp that reached zero tripped the drives, as a heartbeat monitor does
            assert all(st == RobotState.STATUS_FAULT for _, _, st, _ in after)
            assert sim.supervisor.trip.startswith('drive watchdog: no valid command for')
            ramp = [f[0] for c, f, _, _ in fake.states if stopped_at + 6 < c < stopped_at + 27]
            assert all(a >= b for a, b in zip(ramp, ramp[1:])) and any(0 < v < 10 for v in ramp)
            answer = sim.on_acknowledge(None, Trigger.Response())
            assert answer.success and 'drive watchdog' in answer.message
            assert not sim.supervisor.trip
            # malformed commands: rejected and counted, the plant keeps running
            before = sim.supervisor.counts.rejected
            fake.send(sim.counter - 1, [float('nan'), 1.0])
            fake.send(sim.counter - 1, [1.0, 2.0, 3.0])
            fake.send(0, [1.0, 1.0])                       # stale
            fake.send(sim.counter + 1000, [1.0, 1.0])      # answers no published state
            assert wait_for(lambda: sim.supervisor.counts.rejected >= before + 4, 10)
            c = sim.supervisor.counts
            assert c.rejected_non_finite >= 1 and c.rejected_length >= 1
            assert c.rejected_stale >= 1 and c.rejected_future >= 1
            # the non-finite one tripped the drives: the robot reports a fault, a reset (its
            # counter back to 0) keeps the trip, the acknowledge clears it, naming it
            assert 'non-finite force' in sim.supervisor.trip
            seen = len(fake.states)
            assert sim.on_reset(ResetSimulator.Request(use_home=True),
                                ResetSimulator.Response()).success
            assert wait_for(lambda: len(fake.states) > seen + 5, 10)
            after_reset = fake.states[seen + 1:]
            assert 'non-finite force' in sim.supervisor.trip
            assert max(c for c, *_ in after_reset) < min(c for c, *_ in fake.states[seen - 5:seen])
            assert all(st == RobotState.STATUS_FAULT and f == (0.0, 0.0)
                       for _, f, st, _ in after_reset)
            answer = sim.on_acknowledge(None, Trigger.Response())
            assert answer.success and 'non-finite force' in answer.message
            assert not sim.supervisor.trip
            # commands return: the watchdog clears and the force is applied again
            fake.active = True
            resumed_at = sim.counter
            assert wait_for(lambda: sim.counter > resumed_at + 20 + settle, 30)
            assert fake.states[-1][1] == (10.0, -5.0)
            assert fake.states[-1][2] == RobotState.STATUS_OK
        fake.node.destroy_node()
    for _, force, _, sleds in fake.states:
        assert all(math.isfinite(v) for v in force + sleds)


@pytest.mark.slow
def test_real_controller_stopped_and_restarted(tmp_path):
    """Stop the controller mid-run: the forces reach zero within the timeout plus the ramp and
    the drives trip; acknowledged and restarted, its commands are accepted again and it holds
    the robot again (in-plane gravity along the rail makes the holding force non-zero)."""
    import yaml

    from lambda_controller.controller_node import ControllerNode
    from lambda_dynamics.parameters import DEFAULT_PATH
    data = yaml.safe_load(DEFAULT_PATH.read_text())
    data['gravity'] = [2.0, 0.0]
    robot = tmp_path / 'robot.yaml'
    robot.write_text(yaml.safe_dump(data))
    with ros_context() as ctx:
        # lockstep_timeout 50 ms: the real controller shares this process's GIL with the
        # simulator and the probe; with 5 ms a loaded machine made it miss its turn for > 50
        # samples, its commands were then refused as stale and the watchdog let go of the robot
        sim = make_node(SimulatorNode, ctx, clock_mode='lockstep', watchdog_timeout=0.005,
                        watchdog_ramp_time=0.02, lockstep_timeout=0.05, gc_mode='default',
                        robot_parameters=str(robot), plant_model='ffrf')
        seen = []
        probe = rclpy.create_node('probe', context=ctx)
        probe.create_subscription(RobotState, GROUND_TRUTH_TOPIC, lambda m: seen.append(
            (m.counter, tuple(m.applied_force), m.status)), loop_qos())
        with spinning(ctx, sim, probe):
            with spinning(ctx, make_node(ControllerNode, ctx, use_sim_time=True,
                                         gc_mode='default', state_timeout=5.0,
                                         robot_parameters=str(robot))):
                # (in-process lockstep through two multi-threaded executors runs at a few
                # steps per second on a small machine: the waits are generous)
                assert wait_for(lambda: sim.counter > 300, 180)
                holding = sim.sample.applied_force
                assert abs(holding[0]) > 1.0        # pushing against gravity
            stopped_at = sim.counter                # controller gone
            assert wait_for(lambda: sim.counter > stopped_at + 60, 120)
            late = [f for c, f, st in seen if c > stopped_at + 5 + 20 + 5]
            assert late and all(f == (0.0, 0.0) for f in late)
            # the drives tripped: the operator acknowledges before the new controller
            assert 'drive watchdog' in sim.on_acknowledge(None, Trigger.Response()).message
            accepted = sim.supervisor.counts.accepted
            with spinning(ctx, make_node(ControllerNode, ctx, use_sim_time=True,
                                         gc_mode='default', state_timeout=5.0,
                                         robot_parameters=str(robot))):
                assert wait_for(lambda: sim.supervisor.counts.accepted > accepted + 200, 180)
                assert wait_for(lambda: seen[-1][2] == RobotState.STATUS_OK, 20)
                assert abs(sim.sample.applied_force[0]) > 1.0
                assert max(abs(f) for _, force, _ in seen for f in force) <= FORCE_LIMIT
        probe.destroy_node()


@pytest.mark.slow
def test_numerical_failure_stops_the_plant_safely():
    """Forces that tear the ffrf plant's loop open: the plant stops with the reason, forces
    zero, no NaN (the exact plant's beams stretch instead; its solver failure is the same
    PlantFault path)."""
    with ros_context() as ctx:
        sim = make_node(SimulatorNode, ctx, clock_mode='lockstep', lockstep_timeout=0.005,
                        gc_mode='default', plant_model='ffrf')
        fake = FakeController(ctx, force=(-60.0, 60.0))
        with spinning(ctx, sim, fake.node):
            assert wait_for(lambda: sim.fault != '', 60), 'the loop never opened'
            assert 'loop' in sim.fault
            at = sim.counter
            assert wait_for(lambda: sim.counter > at + 20, 30)
            last = fake.states[-1]
            assert last[2] == RobotState.STATUS_FAULT and last[1] == (0.0, 0.0)
        fake.node.destroy_node()
    assert all(math.isfinite(v) for _, f, _, s in fake.states for v in f + s)
