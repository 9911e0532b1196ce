"""The in-process control loop (ROS-free): the tare, tracking from posted references, the
watchdog when the controller stops commanding, resets, and the real-time thread's invariants
(every period recorded or its drop counted, forces within limits, no NaN; never timing)."""
import dataclasses
import math
import os
import threading
import time

import numpy as np
import pytest

from lambda_control import assembly
from lambda_control.control_loop import PostedReference, trajectory_chunks
from lambda_control.controller import ENCODER_STOP_HOLD, FADE_TIME, Mode
from lambda_control.estimation import make_estimator
from lambda_control.settings import load_controller_config
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import simulated_robot
from lambda_hardware.supervisor import CommandSupervisor

PARAMS = default_parameters()


def make_loop(reduced, clock_mode='lockstep', estimator='ekf', plant='ffrf', robot=PARAMS,
              **kwargs):
    """r-nlc on the ffrf plant (fast), the loop's robot with the robot.yaml defaults (the
    simulated robot's: ``robot``)."""
    built = assembly.build(PARAMS, 'r-nlc', estimator, load_controller_config(),
                           reduced=reduced)
    supervisor = CommandSupervisor.for_robot(PARAMS, 0.005, 0.02, max_age=5)
    return built.control_loop(simulated_robot(robot, plant), supervisor,
                              clock_mode=clock_mode, **kwargs)


def post(loop, traj, t0, goal='g'):
    """The trajectory as the trajectory node streams it: 20-sample chunks from t0 on."""
    for chunk in trajectory_chunks(goal, t0, traj):
        loop.post_reference(chunk)


@pytest.mark.slow
def test_tare_then_tracking_the_line_from_posted_references(reduced, line):
    loop = make_loop(reduced, outbox_size=100000)
    records = [loop.step() for _ in range(400)]
    modes = [r.decision.mode for r in records]
    assert modes[0] == Mode.CALIBRATE and modes[-1] == Mode.HOLD     # the tare ended at rest
    t0 = (loop.counter + 100) * loop.period
    post(loop, line, t0)
    for _ in range(len(line) + 200):
        records.append(loop.step())
    assert loop.references_rejected == 0 and loop.references_late == 0
    track = [r for r in records if r.decision.mode == Mode.TRACK]
    assert len(track) >= len(line) - 1
    error = np.array([np.hypot(*(r.sample.tip - r.decision.tip_desired)) for r in track])
    # the same law, observer and plant as the offline loop: sub-millimetre on the line
    assert 1e3 * np.sqrt(np.mean(error ** 2)) < 1.0
    # the status's estimated tip: the completed configuration's tip, near the true one
    for r in track[::50]:
        tip = loop.controller.estimated_tip(r.estimate)
        q, _ = reduced.complete(r.estimate.q, r.estimate.qd)
        assert tip == pytest.approx(reduced.tip_position(q).tolist(), abs=1e-12)
        assert np.hypot(*(np.array(tip) - r.sample.tip)) < 1e-3
    forces = np.array([r.applied_force for r in records])
    assert np.all(np.isfinite(forces)) and np.max(np.abs(forces)) <= PARAMS.force_limit
    assert records[-1].decision.mode == Mode.HOLD                    # the references ended
    # every record hands the publisher the period it describes, in order
    taken = loop.take_records(0.0)
    assert [r.counter for r in taken] == list(range(loop.counter))
    # one sample of delay: the force over [t_k, t_k+1] is the command answering k - 1
    cmds = [r.decision.force for r in taken]
    assert all(taken[k].applied_force == cmds[k - 1] for k in range(1, len(taken))
               if cmds[k - 1] is not None and not taken[k].watchdog_active)


@dataclasses.dataclass
class Shifted:
    """A trajectory moved along the rail by ``shift`` m (both sleds and the tip)."""

    t: np.ndarray
    q_i: np.ndarray
    qd_i: np.ndarray
    qdd_i: np.ndarray
    force: np.ndarray
    tip: np.ndarray

    @classmethod
    def of(cls, traj, shift: float):
        q, tip = traj.q_i.copy(), traj.tip.copy()
        q[:, :2] += shift
        tip[:, 0] += shift
        return cls(traj.t, q, traj.qd_i, traj.qdd_i, traj.force, tip)

    def __len__(self):
        return len(self.t)


def test_a_reference_past_the_rail_end_is_refused_at_the_edge(reduced, line):
    """The controller checks every reference chunk against the rail's travel. A line that ends
    3 mm past the rail's end, streamed 0.3 s ahead as the trajectory node does: the robot tracks
    it until the first chunk past the end comes; that chunk and the rest of the goal are
    refused (counted, the reason named), and the sleds are brought to rest from the desired
    state within stop_time and held, inside the travel: no limit switch, no fault."""
    hi = PARAMS.travel[1]
    shift = hi - float(line.q_i[:, 1].max()) + 0.003
    loop = make_loop(reduced, estimator='oracle', outbox_size=100000)
    done = loop.request_reset(line.q_i[0, :2] + shift)
    loop.step()
    assert done.is_set() and loop.reset_error == ''
    for _ in range(100):
        loop.step()
    t0 = (loop.counter + 100) * loop.period
    chunks = trajectory_chunks('g', t0, Shifted.of(line, shift))
    for _ in range(len(line) + 1500):
        while chunks and chunks[0].t0 <= loop.counter * loop.period + 0.3:
            loop.post_reference(chunks.pop(0))
        loop.step()
    records = loop.take_records(0.0)
    assert loop.references_out_of_travel > 1 and loop.references_rejected == 0   # the rest too
    assert loop.controller.reference_error.startswith('reference of goal g: sled 2 at')
    assert f'outside the rail travel [{PARAMS.travel[0]}, {hi}] m' \
        in loop.controller.reference_error
    track = [r for r in records if r.decision.mode == Mode.TRACK]
    assert track, 'the line inside the travel was not tracked'
    after = [r for r in records if r.counter > track[-1].counter]
    speeds = np.array([np.abs(r.sample.qd[:2]).max() for r in records])
    moving = speeds[track[-1].counter - records[0].counter]
    assert moving > 0.05                                  # refused in motion
    # at rest after stop_time (0.5 s) and a little, held, never past the end nor faulted
    assert all(r.decision.mode == Mode.HOLD for r in after)
    assert max(np.abs(r.sample.qd[:2]).max() for r in after[700:]) < 0.05 * moving
    assert not any(r.fault for r in records) and max(r.sample.q[1] for r in records) < hi
    forces = np.array([r.applied_force for r in records])
    assert np.all(np.isfinite(forces)) and np.max(np.abs(forces)) <= PARAMS.force_limit


def test_a_sled_past_the_limit_switch_stops_the_plant(reduced, line):
    """A rail whose limit switches sit 50 mm inside the travel the controller knows: a line
    that ends 3 mm past the switch drives sled 2 there, and the switch stops the plant in the
    period it crosses; from then on the plant stays where it stopped and applies no force."""
    lo, hi = PARAMS.travel
    switch = hi - 0.05
    robot = PARAMS.with_overrides({'rail.travel': [lo, switch]})
    shift = switch - float(line.q_i[:, 1].max()) + 0.003
    loop = make_loop(reduced, estimator='oracle', outbox_size=100000, robot=robot)
    done = loop.request_reset(line.q_i[0, :2] + shift)
    loop.step()
    assert done.is_set() and loop.reset_error == ''
    for _ in range(100):
        loop.step()
    post(loop, Shifted.of(line, shift), (loop.counter + 100) * loop.period)
    for _ in range(len(line) + 300):
        loop.step()
    records = loop.take_records(0.0)
    assert loop.references_out_of_travel == 0
    faulted = [r for r in records if r.fault]
    assert faulted, 'the sled never reached the limit switch'
    assert faulted[0].fault.startswith('limit switch: sled 2 at')
    # the record of a period holds the sample at its start: the first faulted period started
    # inside the travel and crossed the switch
    assert all(r.sample.q[1] <= switch for r in records if r.counter <= faulted[0].counter)
    stopped_at = faulted[1].sample.q[1]
    assert switch < stopped_at < switch + 1e-3
    assert all(r.sample.q[1] == stopped_at for r in faulted[1:])
    assert all(r.applied_force == (0.0, 0.0) for r in faulted)
    forces = np.array([r.applied_force for r in records])
    assert np.all(np.isfinite(forces)) and np.max(np.abs(forces)) <= PARAMS.force_limit
    assert all(np.all(np.isfinite(r.sample.q)) for r in records)


class Failing:
    """An estimator that turns unhealthy from sample ``at`` on."""

    def __init__(self, inner, at):
        self.inner, self.at, self.k = inner, at, 0

    def __call__(self, *sample):
        self.k += 1
        est = self.inner(*sample)
        if self.k > self.at:
            est = dataclasses.replace(est, healthy=False, reason='test: failed')
        return est

    def reset(self):
        self.k = 0
        self.inner.reset()


def test_a_drive_trip_is_reported_survives_a_reset_and_ends_with_the_acknowledge(reduced):
    """A command the loop's supervisor refuses as implausible (here offered to it directly:
    the laws saturate at the limit) trips the drives: the records report the fault and the
    applied force ramps to zero; a reset keeps it; the acknowledge, through the loop's inbox,
    clears it and the controller's commands act again."""
    loop = make_loop(reduced, estimator='oracle')
    for _ in range(50):
        loop.step()
    assert loop.supervisor.offer(loop.counter, (1e308, 0.0), loop.counter, 0.05)
    records = [loop.step() for _ in range(40)]
    assert all(r.fault.startswith('drives tripped: force (1e+308, 0) N beyond 2 x')
               for r in records)
    assert records[-1].applied_force == (0.0, 0.0)
    loop.request_reset()
    records = [loop.step() for _ in range(5)]
    assert records[-1].counter < 5 and all(r.fault.startswith('drives tripped') for r in records)
    done = loop.request_acknowledge()
    loop.step()
    assert done.is_set() and 'beyond 2 x' in loop.acknowledged
    accepted = loop.supervisor.counts.accepted
    records = [loop.step() for _ in range(10)]
    assert not any(r.fault for r in records)
    # the hold's commands are applied again (not only answers), and nothing times out
    assert loop.supervisor.counts.accepted == accepted + 10
    assert not any(r.watchdog_active for r in records)


def test_an_unhealthy_estimator_stops_the_sleds_on_the_encoders_then_the_drives_trip(
        reduced, trajectories):
    """The estimator fails mid-eight: the controller stops the sleds on the encoder-only law
    (the sleds' PD on a stop to rest within stop_time), holds them ENCODER_STOP_HOLD s, then
    commands nothing: the watchdog ramps the force to zero and trips the drives."""
    loop = make_loop(reduced, estimator='oracle', outbox_size=100000)
    records = [loop.step() for _ in range(300)]
    post(loop, trajectories['eight'], (loop.counter + 10) * loop.period)
    fail_at = loop.counter + 10 + 1500          # 1.5 s into the eight
    loop.estimator = Failing(loop.estimator, fail_at - loop.counter)
    loop.reset_estimator = loop.estimator.reset
    stop_s = loop.controller.stop_time + ENCODER_STOP_HOLD
    records = [loop.step() for _ in range(fail_at + round(stop_s / loop.period) + 100
                                          - loop.counter)]
    stopped = [r for r in records if r.decision.mode == Mode.STOPPED]
    assert stopped[0].counter == fail_at and stopped[0].decision.stopped_now
    assert 'estimator unhealthy: test: failed' in loop.controller.stop_reason
    speed = [max(map(abs, r.sample.qd[:2])) for r in stopped]
    assert speed[0] > 0.1                        # m/s: in motion when it failed
    stop_end = fail_at + round(loop.controller.stop_time / loop.period)
    commanded = [r for r in stopped if r.decision.force is not None]
    # commands on the encoders until at rest and held, none after
    assert commanded[-1].counter == fail_at + round(stop_s / loop.period)
    assert all(r.decision.force is not None for r in stopped if r.counter <= commanded[-1].counter)
    assert all(r.decision.force is None for r in stopped if r.counter > commanded[-1].counter)
    assert all(max(map(abs, r.decision.force)) <= PARAMS.force_limit for r in commanded)
    at_rest = [r for r in stopped if stop_end <= r.counter <= commanded[-1].counter]
    assert max(max(map(abs, r.sample.qd[:2])) for r in at_rest) < 0.02 * speed[0]
    # then the watchdog: zero force from timeout + ramp on, the trip latched
    last = commanded[-1].counter
    assert all(r.applied_force == (0.0, 0.0) for r in records if r.counter > last + 5 + 20 + 2)
    assert loop.supervisor.trip.startswith('drive watchdog')
    # a reset brings the robot home and the controller back
    done = loop.request_reset()
    loop.step()
    assert done.is_set() and loop.reset_error == ''
    assert loop.counter == 1 and not loop.controller.stop_reason


@pytest.mark.slow
def test_bad_requests_are_refused_and_the_loop_goes_on(reduced, line):
    loop = make_loop(reduced)
    for _ in range(5):
        loop.step()
    done = loop.request_reset([5.0, 6.0])            # outside the rail travel
    loop.step()
    assert done.is_set() and 'outside the rail travel' in loop.reset_error
    assert loop.counter == 6                         # not reset
    bad = PostedReference('g', 0.1, [0.0, 0.001], [math.nan] * 6, [0.0] * 6, [0.0] * 6,
                          [0.0] * 4, [0.0] * 4)
    short = PostedReference('g', 0.1, [0.0, 0.001], [0.0] * 5, [0.0] * 6, [0.0] * 6,
                            [0.0] * 4, [0.0] * 4)
    loop.post_reference(bad)
    loop.post_reference(short)
    record = loop.step()
    assert loop.references_rejected == 2 and record.decision.mode == Mode.CALIBRATE
    with pytest.raises(ValueError, match='unknown clock mode'):
        make_loop(reduced, clock_mode='fast')
    with pytest.raises(ValueError, match='unknown estimator'):
        make_estimator('ukf', reduced)


def test_statistics_windows_outlive_the_periods_dropped_with_them(reduced):
    """A window every period and an outbox of 5 nobody empties: every record kept carries a
    window, the dropped ones' windows are merged into the newest, so the windows taken still
    cover every period before the newest, back to back."""
    loop = make_loop(reduced, clock_mode='realtime', statistics_every=1, outbox_size=5)
    loop.start()
    give_up = time.monotonic() + 60.0
    while loop.counter < 60 and loop.running and time.monotonic() < give_up:
        time.sleep(0.01)
    loop.stop()
    taken = loop.take_records(0.0)
    assert loop.error is None and len(taken) == 5 and loop.monitor.total_dropped > 0
    windows = [r.window for r in taken]
    assert all(w is not None for w in windows)
    assert all(a.last_counter + 1 == b.first_counter for a, b in zip(windows, windows[1:]))
    assert windows[0].first_counter == 0 and windows[-1].last_counter == taken[-1].counter - 1
    assert sum(len(w.step_time_us) for w in windows) == taken[-1].counter


def test_a_hung_loop_is_stopped_by_the_drives_watchdog_while_the_robot_goes_on(reduced,
                                                                            trajectories):
    """The law blocks for 100 ms in mid-motion: the drives' own clock goes on integrating the
    robot on the held command, then the watchdog ramps the force to zero within
    watchdog_timeout + the ramp (robot time) and latches a trip; the loop that comes back
    reads the coasted state, its commands are answers, not applied, until the acknowledge."""
    loop = make_loop(reduced, clock_mode='realtime', estimator='oracle', outbox_size=100000)
    sup, robot = loop.supervisor, loop.robot_period
    log = []                     # (robot time s, force, thread) of every integrated period
    integrate = loop.driver.step

    def logged(force, dt):
        log.append((robot.now, tuple(force), threading.current_thread().name))
        return integrate(force, dt)
    loop.driver.step = logged
    hang, decide = threading.Event(), loop.controller.decide

    def hanging(t, estimate):
        if hang.is_set():
            hang.clear()
            time.sleep(0.1)
        return decide(t, estimate)
    loop.controller.decide = hanging
    loop.start()
    give_up = time.monotonic() + 60.0
    while loop.counter < 300 and loop.running and time.monotonic() < give_up:
        time.sleep(0.01)
    # streamed 0.1 s ahead as the trajectory node streams it (all at once, the first period
    # would take them all and be the hang)
    chunks = trajectory_chunks('g', loop.time_base + robot.time + 0.1, trajectories['eight'])

    def stream():
        for chunk in chunks:
            while chunk.t0 - loop.time_base > robot.time + 0.1 and loop.running:
                time.sleep(0.002)
            loop.post_reference(chunk)
    feeder = threading.Thread(target=stream, daemon=True)
    feeder.start()
    while max(map(abs, sup.held)) < 2.0 and loop.running and time.monotonic() < give_up:
        time.sleep(0.001)          # in motion: the drives hold a force worth ramping
    hang.set()
    while (hang.is_set() or not sup.trip) and loop.running and time.monotonic() < give_up:
        time.sleep(0.01)
    back = loop.counter
    while loop.counter < back + 50 and loop.running and time.monotonic() < give_up:
        time.sleep(0.01)
    assert loop.error is None and loop.running
    last = sup.last_valid_time            # robot time of the last command applied
    assert robot.coasted == sum(name == 'drive_clock' for *_, name in log)
    coasted = [(t, f) for t, f, name in log if name == 'drive_clock' and t > last]
    # the robot went on by itself, from the last command on, past the timeout and the ramp
    assert coasted and coasted[0][0] - last <= 0.005 and coasted[-1][0] - last >= 0.005 + 0.02
    assert sup.trip.startswith('drive watchdog: no valid command for')
    held = [f for t, f in coasted if last < t <= last + 0.005]
    assert held and all(f == held[0] for f in held) and max(map(abs, held[0])) > 1.0
    zero_from = last + 0.005 + 0.02 + loop.period
    assert all(f == (0.0, 0.0) for t, f, _ in log if t >= zero_from)
    ramp = [max(map(abs, f)) for t, f in coasted if last + 0.005 < t < zero_from]
    assert ramp and all(a >= b for a, b in zip(ramp, ramp[1:]))
    records = loop.take_records(0.0)
    after = [r for r in records if r.counter > back]
    assert after and all(r.fault.startswith('drives tripped: drive watchdog') for r in after)
    # the coasted periods are the loop's misses and overruns, no counter is skipped
    counters = [r.counter for r in records]
    assert counters == list(range(counters[0], counters[0] + len(counters)))
    assert loop.monitor.total_overruns >= len(coasted) - 1
    done = loop.request_acknowledge()
    assert done.wait(10.0) and 'drive watchdog' in loop.acknowledged
    accepted = sup.counts.accepted
    while sup.counts.accepted < accepted + 20 and loop.running \
            and time.monotonic() < give_up:
        time.sleep(0.01)
    loop.stop()
    assert sup.counts.accepted >= accepted + 20 and not sup.trip


@pytest.mark.parametrize('drain', [True, False])
def test_realtime_thread_records_every_period_or_counts_its_drop(reduced, drain):
    """Real time on the ffrf plant for 120 periods or more: invariants only (a loaded machine
    may miss deadlines; what is timing goes to bench/loop.py)."""
    loop = make_loop(reduced, clock_mode='realtime', statistics_every=100, outbox_size=50)
    taken, stop = [], threading.Event()

    def publisher():
        while not stop.is_set():
            taken.extend(loop.take_records(0.01))
    consumer = threading.Thread(target=publisher) if drain else None
    if consumer:
        consumer.start()
    loop.start()
    # at least 120 periods, however long a loaded machine takes for them
    give_up = time.monotonic() + 60.0
    while loop.counter < 120 and loop.running and time.monotonic() < give_up:
        time.sleep(0.05)
    loop.stop()
    stop.set()
    if consumer:
        consumer.join()
    taken.extend(loop.take_records(0.0))
    assert loop.error is None and not loop.running
    counters = [r.counter for r in taken]
    assert counters == sorted(counters) and len(set(counters)) == len(counters)
    # nothing lost silently: every period is a record taken or a drop counted
    assert len(taken) + loop.monitor.total_dropped == loop.counter >= 120
    if not drain:
        assert len(taken) == 50 and counters[-1] == loop.counter - 1     # the newest kept
    forces = np.array([r.applied_force for r in taken])
    assert np.all(np.isfinite(forces)) and np.max(np.abs(forces)) <= PARAMS.force_limit
    windows = [r.window for r in taken if r.window is not None]
    # every statistics window reaches the publisher, also when its period was dropped (here:
    # without a publisher the outbox keeps the newest 50 periods only): one per 100 periods,
    # back to back
    assert len(windows) == (loop.counter - 1) // 100 >= 1
    assert all(a.last_counter + 1 == b.first_counter for a, b in zip(windows, windows[1:]))
    for w in windows:
        assert list(w.phase_us) == ['read', 'estimate', 'law', 'write', 'integrate', 'handoff']
        assert all(len(v) == w.last_counter - w.first_counter + 1 for v in w.phase_us.values())
        # the thread's own CPU over the window: it worked, and one thread uses one core at most
        assert 0.0 < w.thread_cpu_percent <= 100.5


def test_lockstep_thread_at_fifo_priority_hands_every_record_to_a_normal_consumer(reduced):
    """Lockstep applies the loop's SCHED_FIFO priority too (or says why it could not); the loop
    waits whenever its outbox is full, so a consumer at normal priority gets every period, in
    order, none dropped."""
    loop = make_loop(reduced, clock_mode='lockstep', priority=10, outbox_size=5)
    policy, taken, stop = [], [], threading.Event()

    def consumer():
        while not stop.is_set():
            taken.extend(loop.take_records(0.01))
    thread = threading.Thread(target=consumer)
    thread.start()
    loop.start()
    give_up = time.monotonic() + 60.0
    while loop.counter < 300 and loop.running and time.monotonic() < give_up:
        if not policy and loop.counter > 0:     # after the thread set its policy
            policy.append(os.sched_getscheduler(loop.native_id))
        time.sleep(0.01)
    loop.stop()
    stop.set()
    thread.join()
    taken.extend(loop.take_records(0.0))
    assert loop.error is None and loop.counter >= 300
    if loop.priority_error:          # no CAP_SYS_NICE: normal scheduling, and it says so
        assert 'SCHED_FIFO 10 not applied' in loop.priority_error
    else:
        assert policy == [os.SCHED_FIFO]
    assert [r.counter for r in taken] == list(range(loop.counter))
    assert loop.monitor.total_dropped == 0


@pytest.mark.slow
def test_managed_loop_inactive_active_and_a_smooth_stop_mid_motion(reduced, line):
    """Inactive (drives off, controller inactive): the observer tares, no command, zero force;
    activated: it holds and tracks; deactivated mid-motion: references refused, the sleds
    decelerate within the stop time (no jump in the desired state) and are held there."""
    loop = make_loop(reduced, outbox_size=100000)
    loop.controller.active = loop.controller.commanding = False     # a managed start
    loop.supervisor.disable(0.0)
    records = [loop.step() for _ in range(300)]
    assert all(r.decision.mode == Mode.INACTIVE and r.decision.force is None
               and r.applied_force == (0.0, 0.0) for r in records)
    assert records[-1].estimate.ready                  # the tare finished meanwhile
    done = loop.request_activation(True)
    records.append(loop.step())
    assert done.is_set() and records[-1].decision.mode == Mode.HOLD
    t0 = (loop.counter + 100) * loop.period
    post(loop, line, t0)
    motion = line.t[np.argmax(np.abs(line.qd_i[:, 0]))]  # fastest sled: mid-motion
    while loop.counter * loop.period < t0 + motion:
        records.append(loop.step())
    assert records[-1].decision.mode == Mode.TRACK
    moving = np.max(np.abs(records[-1].sample.qd[:2]))
    stop_time = 0.3
    loop.request_activation(False, stop_time)
    t_off = loop.counter * loop.period
    post(loop, line, t_off + 0.01, goal='late')          # refused: inactive
    for _ in range(2500):
        records.append(loop.step())
    assert loop.references_inactive == len(range(0, len(line), 20))
    after = [r for r in records if r.time >= t_off]
    assert all(r.decision.mode == Mode.INACTIVE and r.decision.force is not None
               for r in after)
    desired = np.array([r.decision.ref.q[:2] for r in after])
    speed = np.array([np.abs(r.decision.ref.qd[:2]).max() for r in after])
    # the desired sleds continue smoothly from where tracking left them (1 period apart), at
    # most as fast as then plus what the path's acceleration, faded out over FADE_TIME, adds
    accel = np.abs(next(r for r in reversed(records) if r.time < t_off).decision.ref.qdd[:2])
    gain = accel.max() * FADE_TIME
    assert np.abs(np.diff(desired, axis=0)).max() <= (moving + gain) * loop.period * 1.01
    assert speed[0] > 0.5 * moving and np.all(speed[int(stop_time / loop.period) + 1:] == 0)
    faded = int(FADE_TIME / loop.period)
    assert speed[:faded].max() <= speed[0] + gain
    assert np.all(np.diff(speed[faded:]) <= 1e-12)        # then decelerating only
    rest = [r for r in after if r.time > t_off + 2.0]
    # what still moves the sleds is the arm's decaying vibration under the hold
    assert max(np.abs(r.sample.qd[:2]).max() for r in rest) < 0.05 * moving
    held = desired[-1]
    assert np.allclose([r.decision.ref.q[:2] for r in rest], held)
    forces = np.array([r.applied_force for r in records])
    assert np.all(np.isfinite(forces)) and np.max(np.abs(forces)) <= PARAMS.force_limit
    # activated again: it holds there and takes references again
    loop.request_activation(True)
    record = loop.step()
    assert record.decision.mode == Mode.HOLD and np.allclose(record.decision.ref.q[:2], held)


@pytest.mark.slow
def test_a_loop_late_for_more_than_its_share_of_instants_stops_the_robot(reduced, line):
    """A late stop of 5 % of 200 instants (robot.yaml's control.late_stop is the default):
    instants passed without a fresh command are counted over the window; the one past the
    share halts the controller (a controlled stop, its reason latched: references refused, the
    sleds brought to rest) until activated again. The deadlines' clock is the test's: each
    period on time, or late by half a period (the next instant passed: one instant missed)."""
    assert make_loop(reduced).late_stop == PARAMS.late_stop
    loop = make_loop(reduced, outbox_size=100000, late_stop=(0.05, 200))
    now = [0.0]
    loop.clock = lambda: now[0]

    def period(late: bool):
        deadline = now[0] + loop.period
        now[0] = deadline + (0.5 * loop.period if late else -0.5 * loop.period)
        record = loop.step(next_deadline=deadline)
        now[0] = deadline + (record.periods - 1) * loop.period
        return record
    records = [period(False) for _ in range(300)]
    t0 = (loop.counter + 100) * loop.period
    post(loop, line, t0)
    motion = line.t[np.argmax(np.abs(line.qd_i[:, 0]))]
    while loop.counter * loop.period < t0 + motion:
        records.append(period(False))
    assert records[-1].decision.mode == Mode.TRACK and not loop.late_reason
    # a late period is two instants, one of them missed: 10 late leave the window after 300
    # on time, and 10 late in the window are within the share (10 of 200)
    for late in [True] * 10 + [False] * 300 + [True] * 10:
        records.append(period(late))
        assert not loop.late_reason, loop.late_reason
    assert loop.monitor.total_deadline_misses == 20
    records.append(period(True))             # the eleventh missed instant among the last 200
    assert 'missed 11 of its last 200 sampling instants' in loop.late_reason
    assert loop.controller.halt_reason == loop.late_reason == loop.controller.reason
    stopped_at = records[-1].time
    for _ in range(2000):
        records.append(period(False))
    after = [r for r in records if r.time > stopped_at]
    assert all(r.decision.mode == Mode.INACTIVE and r.decision.force is not None
               for r in after)               # the controller keeps commanding: to rest, held
    assert max(np.abs(r.decision.ref.qd[:2]).max() for r in after[-500:]) == 0.0
    forces = np.array([r.applied_force for r in records])
    assert np.all(np.isfinite(forces)) and np.max(np.abs(forces)) <= PARAMS.force_limit
    assert loop.late_reason                  # latched: it does not clear itself
    loop.request_activation(True)            # the acknowledge
    record = period(False)
    assert record.decision.mode == Mode.HOLD and not loop.late_reason
    assert not loop.controller.reason


class SlowRobot:
    """The robot with a plant that takes ``seconds`` of wall time per step once ``slow`` is
    set (a stand-in that cannot keep the period)."""

    def __init__(self, robot, seconds):
        self._robot, self.seconds, self.slow = robot, seconds, False

    def __getattr__(self, name):
        return getattr(self._robot, name)

    def step(self, force, period):
        if self.slow:
            time.sleep(self.seconds)
        return self._robot.step(force, period)


@pytest.mark.slow
def test_a_loop_whose_plant_cannot_keep_the_period_stops_the_robot(reduced):
    """Real time, the plant made 6 ms slow per step after the tare: at least six of every seven
    instants are late, past robot.yaml's share; the loop halts the controller with the reason
    (however loaded the machine: being late only comes sooner), and what it commands stays
    finite and within the force limit."""
    loop = make_loop(reduced, clock_mode='realtime', outbox_size=100000)
    share, _ = loop.late_stop
    assert share < 6 / 7
    loop.robot_period.driver = SlowRobot(loop.driver, 0.006)
    loop.start()
    try:
        assert wait(lambda: loop.counter > 400 or not loop.running, 60.0)
        loop.driver.slow = True
        assert wait(lambda: loop.late_reason or not loop.running, 60.0)
        halted = loop.counter               # the period that halted decided before the halt
        assert wait(lambda: loop.counter > halted + 1 or not loop.running, 60.0)
        assert loop.running and loop.error is None
        assert f'sampling instants (more than {100 * share:g} %): controlled stop' \
            in loop.late_reason
    finally:
        loop.stop()
    records = loop.take_records(0.0)
    assert records[-1].decision.mode == Mode.INACTIVE
    assert loop.controller.halt_reason == loop.late_reason
    forces = np.array([r.applied_force for r in records])
    assert np.all(np.isfinite(forces)) and np.max(np.abs(forces)) <= PARAMS.force_limit


def wait(predicate, timeout: float) -> bool:
    """Whether ``predicate`` became true within ``timeout`` s of wall time."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())
