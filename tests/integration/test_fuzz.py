"""Property-based fuzzing of the command and reference inputs (hypothesis): NaN, inf, huge
values, wrong array lengths, stale, future and wrapped-around counters, stamps far ahead. The
simulator and the controller never raise, never publish a non-finite number, and count every
message they reject; corrupted sensor samples never make the controller command a NaN. The
callbacks are driven directly (no transport), thousands of cases."""
import collections
import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from std_srvs.srv import Trigger

from lambda_common.cdr import decode_actuator_command, decode_sensor_sample
from lambda_controller.controller_node import ControllerNode
from lambda_hardware.supervisor import IMPLAUSIBLE
from lambda_msgs.msg import ActuatorCommand, ReferenceChunk, SensorSample
from lambda_robot_sim.simulator_node import SimulatorNode
from ros_helpers import make_node, ros_context
from stack import report

LIMIT = 60.0
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
wild = st.one_of(floats, st.sampled_from([0.0, 1e308, -1e308, 5e-324, 1e9]))
SETTINGS = settings(max_examples=400, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])


@pytest.fixture(scope='module')
def nodes():
    with ros_context() as ctx:
        sim = make_node(SimulatorNode, ctx, gc_mode='default')
        ctl = make_node(ControllerNode, ctx, gc_mode='default')
        published = []
        ctl.command_pub.publish = published.append      # capture, do not send
        yield sim, ctl, published
        sim.destroy_node()
        ctl.destroy_node()


def finite_state(sim) -> bool:
    s = sim.sample
    return bool(np.all(np.isfinite(s.q)) and np.all(np.isfinite(s.qd))
                and all(math.isfinite(f) for f in s.applied_force))


@SETTINGS
@given(force=st.lists(wild, min_size=0, max_size=5),
       counter=st.one_of(st.integers(-60, 5), st.sampled_from([2 ** 63, 2 ** 64 - 1])))
def test_simulator_survives_any_command(nodes, force, counter):
    sim, _, _ = nodes
    c = sim.supervisor.counts
    before = (c.accepted, c.rejected)
    msg = ActuatorCommand(state_counter=max(0, min(2 ** 64 - 1, sim.counter + counter)
                                            if counter < 2 ** 63 else counter), force=force)
    sim.on_command(serialize_message(msg))
    assert (c.accepted + c.rejected) - sum(before) == 1           # every message counted
    plausible = len(force) == 2 and all(math.isfinite(f) and abs(f) <= IMPLAUSIBLE * LIMIT
                                        for f in force)
    valid = plausible and msg.state_counter <= sim.counter
    if not valid:
        assert c.rejected == before[1] + 1
    # refused, not clamped: a non-finite or implausible force trips the drives
    assert bool(sim.supervisor.trip) == (len(force) == 2 and not plausible)
    sim.clock.tick()                                               # latch, integrate, publish
    assert all(math.isfinite(f) and abs(f) <= LIMIT for f in sim.clock.latched)
    assert finite_state(sim) or sim.fault                          # a fault stops the plant
    if sim.fault:                                                  # e.g. 60 N held too long:
        sim.on_reset(type('R', (), {'use_home': True})(), type('S', (), {})())
    if sim.supervisor.trip:                      # a reset keeps it: only the acknowledge
        assert sim.on_acknowledge(None, Trigger.Response()).success


@SETTINGS
@given(data=st.binary(max_size=300))
def test_bytes_that_are_no_message_are_refused_and_counted(nodes, data):
    """The loop topics are taken as raw CDR bytes: anything that is not a well-formed message
    is refused and counted, and never reaches the plant or the estimator."""
    sim, ctl, published = nodes
    c = sim.supervisor.counts
    accepted, rejected = c.accepted, c.rejected
    states = ctl.rejected_states
    del published[:]
    sim.on_command(data)
    ctl.on_sensors(data)
    if len(data) < 12 or data[:2] != b'\x00\x01':       # not even the CDR header
        assert c.rejected == rejected + 1 and c.rejected_malformed >= 1
        assert c.accepted == accepted
        assert ctl.rejected_states == states + 1 and not published
    else:                     # counted either way: accepted, or refused with a reason
        assert (c.accepted + c.rejected) - (accepted + rejected) == 1
        for command in published:         # bytes that happen to decode: a bounded answer
            assert all(math.isfinite(f) and abs(f) <= LIMIT
                       for f in decode_actuator_command(command).force)
    sim.clock.tick()
    assert all(math.isfinite(f) and abs(f) <= LIMIT for f in sim.clock.latched)
    assert finite_state(sim) or sim.fault
    if sim.fault:
        sim.on_reset(type('R', (), {'use_home': True})(), type('S', (), {})())


def chunk(n_samples, n_coordinates, values, offsets, sec, goal_id, lengths_off):
    m = ReferenceChunk(goal_id=goal_id, n_coordinates=n_coordinates)
    m.header.stamp.sec, m.header.stamp.nanosec = sec, 0
    m.time_offset = offsets[:n_samples]
    m.phase = [1] * max(0, n_samples + lengths_off[0])
    take = itertools.cycle(values)
    for name, width in (('q', n_coordinates), ('qd', n_coordinates), ('qdd', n_coordinates),
                        ('joint_angle', 2), ('force_ff', 2), ('tip_position', 2),
                        ('tip_velocity', 2)):
        size = max(0, n_samples * width + (lengths_off[1] if name == 'qd' else 0))
        setattr(m, name, [next(take) for _ in range(size)])
    return m


@SETTINGS
@given(n_samples=st.integers(0, 6), n_coordinates=st.integers(0, 5),
       values=st.lists(wild, min_size=1, max_size=8),
       offsets=st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=6, max_size=6),
       sec=st.integers(0, 2 ** 31 - 1), goal_id=st.integers(0, 3),
       lengths_off=st.tuples(st.integers(-1, 1), st.integers(-1, 1)))
def test_controller_survives_any_reference(nodes, n_samples, n_coordinates, values, offsets,
                                           sec, goal_id, lengths_off):
    sim, ctl, published = nodes
    rejected, held = ctl.rejected_references, len(ctl.core.refs)
    ctl.on_reference(chunk(n_samples, n_coordinates, values, offsets, sec, goal_id,
                           lengths_off))
    accepted = ctl.rejected_references == rejected
    if accepted:      # only well-formed, finite, increasing samples get into the buffer
        assert n_coordinates == 3 and n_samples > 0 and lengths_off == (0, 0)
        assert all(math.isfinite(v) for row in ctl.core.refs.rows for v in row)
    else:
        assert ctl.rejected_references == rejected + 1 and len(ctl.core.refs) <= held
    del published[:]
    sim.clock.tick()                               # a new, good sample is still answered
    ctl.on_sensors(sim.messages.last_sensors)
    assert len(published) == 1
    assert all(math.isfinite(f) and abs(f) <= LIMIT
               for f in decode_actuator_command(published[0]).force)


def test_controller_never_answers_a_sample_with_nan(nodes):
    """Any encoder and strain values (NaN, inf, huge), any number of gauges, any counter: the
    controller answers with finite forces within the limit or not at all, and then because
    its estimator cannot go on: it stops the commands and says why. Each case starts with a
    robot reset (good samples, counters 0 and 1), which is answered: a controller left stopped by
    the case before would answer nothing, and nothing would be checked. Both outcomes must
    occur often (fixed seed)."""
    sim, ctl, published = nodes
    good = decode_sensor_sample(sim.messages.last_sensors)
    outcomes = collections.Counter()

    def sample(counter, periods, sled_position, strain):
        m = SensorSample(counter=counter, sled_position=sled_position, strain=strain,
                         strain_arm=good.strain_arm.tolist(),
                         strain_position=good.strain_position.tolist(),
                         drive_force=good.drive_force)
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(
            good.sec * 10 ** 9 + good.nanosec + periods * 1_000_000, 10 ** 9)
        del published[:]
        ctl.on_sensors(serialize_message(m))
        return [decode_actuator_command(c).force for c in published]

    def reset():
        """A reset of the robot as the controller sees it: the counter back to 0, confirmed by
        the next sample (a single lower counter changes nothing); the answers."""
        sample(0, 0, good.sled_position, good.strain)
        return sample(1, 1, good.sled_position, good.strain)

    @settings(SETTINGS, derandomize=True)
    @given(values=st.lists(wild, min_size=6, max_size=6),
           gauges=st.one_of(st.just(len(good.strain)), st.integers(0, 6)),
           counter=st.integers(2, 2 ** 64 - 1))
    def check(values, gauges, counter):
        assert len(reset()) == 1
        assert not ctl.core.stop_reason
        answers = sample(counter, 2, values[0:2], (values[2:6] * 2)[:gauges])
        # every answer finite and within the limit: the law's, or the controlled stop's on
        # the encoders when the estimator stopped (none where they read nothing plausible)
        assert len(answers) <= 1
        assert all(math.isfinite(f) and abs(f) <= LIMIT for force in answers for f in force)
        stopped = bool(ctl.core.stop_reason)
        if stopped:
            assert not ctl.observer.healthy and ctl.observer.reason
            assert ctl.core.stop_reason == f'estimator unhealthy: {ctl.observer.reason}'
        else:
            assert len(answers) == 1
        outcomes['stopped' if stopped else 'answered'] += 1

    check()
    report('fuzzed states', **outcomes)
    assert min(outcomes['answered'], outcomes['stopped']) >= 0.25 * sum(outcomes.values()), \
        outcomes


def test_controller_counts_a_reference_that_arrives_after_its_time(nodes):
    sim, ctl, _ = nodes
    sim.clock.tick()
    ctl.on_sensors(sim.messages.last_sensors)
    latest = decode_sensor_sample(sim.messages.last_sensors)
    now = latest.sec + latest.nanosec * 1e-9
    late, rejected = ctl.late_references, ctl.rejected_references
    pose = [0.0, 0.35, 0.0]                         # the sleds at home: a reachable pose
    ahead = chunk(2, 3, pose, [0.0, 0.001], int(now) + 2, 7, (0, 0))
    ctl.on_reference(ahead)                         # streamed ahead, as it should be
    assert ctl.late_references == late and ctl.rejected_references == rejected
    behind = chunk(2, 3, pose, [0.0, 0.001], int(now) - 1, 8, (0, 0))   # a new goal
    ctl.on_reference(behind)
    assert ctl.late_references == late + 1


def test_structured_mutations_are_refused_and_counted_by_the_nodes(nodes):
    """The structured mutations of tests/cdr_mutations.py (valid messages with a length, the
    frame_id, the size or bytes mutated; fixed seed) fed to the nodes' raw callbacks: the
    simulator counts every command, a malformed one as malformed; the controller counts every
    sensor sample its decoder refuses and answers the others with finite forces within the
    limit or not at all; no callback raises."""
    from cdr_mutations import cases

    from lambda_common.cdr import CdrError
    sim, ctl, published = nodes
    c = sim.supervisor.counts
    malformed_commands = 0
    for _, data in cases('ActuatorCommand', 2000):
        counted, malformed = c.accepted + c.rejected, c.rejected_malformed
        sim.on_command(data)
        try:
            decode_actuator_command(data)
            refused = 0
        except CdrError:
            refused = 1
        malformed_commands += refused
        assert c.accepted + c.rejected == counted + 1
        assert c.rejected_malformed == malformed + refused
    if sim.supervisor.trip:                    # an implausible force among them: acknowledged
        assert sim.on_acknowledge(None, Trigger.Response()).success
    malformed_samples = 0
    for _, data in cases('SensorSample', 2000):
        rejected = ctl.rejected_states
        del published[:]
        ctl.on_sensors(data)
        try:
            decode_sensor_sample(data)
            refused = 0
        except CdrError:
            refused = 1
        malformed_samples += refused
        assert ctl.rejected_states >= rejected + refused
        assert not (refused and published)
        for command in published:
            assert all(math.isfinite(f) and abs(f) <= LIMIT
                       for f in decode_actuator_command(command).force)
    report('structured CDR mutations fed to the nodes', commands=2000,
           malformed_commands=malformed_commands, samples=2000,
           malformed_samples=malformed_samples)
    assert malformed_commands > 200 and malformed_samples > 200


def test_a_latched_stop_survives_a_lower_sensor_counter(nodes):
    """The estimator's latched stop is cleared by a reset of the robot only: one sample with a
    lower counter (reordered, corrupted) is skipped and the stop stays; a reset (the counter
    back, confirmed by the next sample) clears it."""
    sim, ctl, published = nodes
    good = decode_sensor_sample(sim.messages.last_sensors)

    def sample(counter):
        m = SensorSample(counter=counter, sled_position=good.sled_position, strain=good.strain,
                         strain_arm=good.strain_arm.tolist(),
                         strain_position=good.strain_position.tolist(),
                         drive_force=good.drive_force)
        m.header.stamp.sec = good.sec + counter // 1000
        m.header.stamp.nanosec = (counter % 1000) * 1_000_000
        del published[:]
        ctl.on_sensors(serialize_message(m))
        return list(published)
    sample(0)
    assert sample(1) and sample(500)
    ctl.core.stop_reason = 'estimator unhealthy: latched for this test'
    assert not sample(501)                                   # stopped: no answer
    assert not sample(7) and ctl.core.stop_reason            # one lower counter: skipped
    assert not sample(502) and ctl.core.stop_reason          # the old stream goes on: stopped
    assert not sample(0)                                     # a reset, not yet confirmed
    assert sample(1) and not ctl.core.stop_reason            # confirmed: cleared, answered
