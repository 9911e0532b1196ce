"""CommandSupervisor: validation, saturation, zero-order hold, watchdog ramp and recovery."""
import math

import pytest

from lambda_dynamics.parameters import load_parameters
from lambda_hardware.supervisor import IMPLAUSIBLE, CommandSupervisor

LIMIT = 60.0            # N
TIMEOUT = 0.005         # s
RAMP = 0.02             # s


@pytest.fixture
def sup():
    return CommandSupervisor(LIMIT, TIMEOUT, RAMP, max_age=5)


def test_valid_command_is_held_and_saturated(sup):
    # within IMPLAUSIBLE x the limit: saturated (a law at its limit, a drive a little off)
    assert sup.offer(0, (10.0, -IMPLAUSIBLE * LIMIT), newest_published=0, now=0.0) == ''
    assert sup.force_for_step(0.001) == (10.0, -LIMIT)
    assert sup.force_for_step(TIMEOUT) == (10.0, -LIMIT)     # the timeout itself still holds
    assert sup.counts.accepted == 1 and sup.counts.rejected == 0
    assert sup.last_counter == 0 and not sup.watchdog_active


@pytest.mark.parametrize('counter, force, field', [
    (0, (1.0,), 'rejected_length'),
    (0, (1.0, 2.0, 3.0), 'rejected_length'),
    (0, (math.nan, 0.0), 'rejected_non_finite'),
    (0, (0.0, math.inf), 'rejected_non_finite'),
    (11, (0.0, 0.0), 'rejected_future'),        # answers a state not yet published
    (4, (0.0, 0.0), 'rejected_stale'),          # older than max_age behind the newest
])
def test_bad_commands_are_rejected_and_counted(sup, counter, force, field):
    sup.offer(9, (5.0, 5.0), newest_published=10, now=0.0)
    reason = sup.offer(counter, force, newest_published=10, now=0.001)
    assert reason
    assert getattr(sup.counts, field) == 1 and sup.counts.rejected == 1
    assert sup.held == (5.0, 5.0)               # a rejected command changes nothing


@pytest.mark.parametrize('force, words', [
    ((1e308, 0.0), 'beyond 2 x the 60 N limit'),
    ((0.0, -IMPLAUSIBLE * LIMIT - 0.01), 'beyond 2 x the 60 N limit'),
    ((math.nan, 1.0), 'non-finite force'),
    ((0.0, -math.inf), 'non-finite force'),
])
def test_an_implausible_command_trips_the_drives_until_acknowledged(sup, force, words):
    """Refused, not clamped: the held force ramps to zero, valid commands are answers that are
    not applied, a reset of the robot (its counter back to 0) keeps the trip, and only the
    acknowledge clears it, naming the reason."""
    assert sup.offer(0, (30.0, -12.0), 0, now=0.0) == ''
    reason = sup.offer(1, force, 1, now=0.001)
    assert words in reason and 'tripped' in reason and words in sup.trip
    assert sup.fault == f'drives tripped: {sup.trip}'
    assert sup.force_for_step(0.001) == (30.0, -12.0)                 # the ramp starts here
    assert sup.force_for_step(0.001 + RAMP / 2) == pytest.approx((15.0, -6.0))
    assert sup.offer(2, (5.0, 5.0), 2, now=0.002) == ''                # an answer, not applied
    assert sup.counts.not_applied == 1
    assert sup.force_for_step(0.001 + RAMP) == pytest.approx((0.0, 0.0))
    assert 'non-finite force' in sup.offer(3, (math.nan, 0.0), 3, now=0.003)
    assert words in sup.trip                                          # the first reason stays
    sup.reset(0.01)                                                   # the robot's reset
    assert sup.trip and sup.offer(0, (5.0, 5.0), 0, now=0.011) == ''
    assert sup.force_for_step(0.012) == (0.0, 0.0)
    sup.disable(0.02)
    sup.enable(0.02)                                  # an activation does not clear it either
    assert sup.trip and sup.force_for_step(0.021) == (0.0, 0.0)
    assert words in sup.acknowledge(0.03) and not sup.trip and not sup.fault
    assert sup.acknowledge(0.03) == ''
    assert sup.force_for_step(0.03) == (0.0, 0.0) and not sup.watchdog_active
    assert sup.offer(1, (4.0, 4.0), 1, now=0.031) == ''
    assert sup.force_for_step(0.032) == (4.0, 4.0)


def test_a_repeated_or_older_counter_is_stale(sup):
    assert sup.offer(3, (1.0, 1.0), 3, 0.0) == ''
    assert 'stale' in sup.offer(3, (2.0, 2.0), 3, 0.0)
    assert 'stale' in sup.offer(2, (2.0, 2.0), 3, 0.0)
    assert sup.held == (1.0, 1.0)


def test_a_command_within_the_watchdog_ramp_recovers(sup):
    sup.offer(0, (30.0, -12.0), 0, now=0.0)
    t_engage = TIMEOUT + 0.001
    assert sup.force_for_step(t_engage) == (30.0, -12.0)   # ramp starts at the held force
    assert sup.watchdog_active
    half = sup.force_for_step(t_engage + RAMP / 2)
    assert half == pytest.approx((15.0, -6.0))
    assert sup.offer(1, (4.0, 4.0), 1, now=t_engage + RAMP / 2) == ''
    assert not sup.watchdog_active and not sup.trip
    assert sup.force_for_step(t_engage + RAMP / 2 + 0.001) == (4.0, 4.0)


def test_a_watchdog_ramp_that_reaches_zero_latches_a_trip_until_acknowledged(sup):
    """As a drive's heartbeat monitor: no valid command for the timeout and the ramp trips
    the drives; later commands are answers, not applied; only the acknowledge clears it."""
    sup.offer(0, (30.0, -12.0), 0, now=0.0)
    t_engage = TIMEOUT + 0.001
    sup.force_for_step(t_engage)
    assert not sup.trip
    assert sup.force_for_step(t_engage + RAMP) == pytest.approx((0.0, 0.0))
    assert 'drive watchdog: no valid command for 26 ms' in sup.trip
    assert sup.force_for_step(t_engage + 10 * RAMP) == (0.0, 0.0)    # never negative
    assert sup.offer(1, (4.0, 4.0), 1, now=1.0) == ''
    assert sup.force_for_step(1.001) == (0.0, 0.0) and sup.counts.not_applied == 1
    sup.reset(1.001)                                  # a reset of the robot keeps it
    assert sup.trip
    assert 'drive watchdog' in sup.acknowledge(1.002)
    assert sup.offer(0, (4.0, 4.0), 0, now=1.002) == ''
    assert sup.force_for_step(1.003) == (4.0, 4.0)


def test_the_watchdog_trips_only_once_a_command_was_applied(sup):
    """Drives enabled with no controller yet (a stack starting) stay at zero, untripped."""
    assert sup.force_for_step(10 * RAMP) == (0.0, 0.0) and not sup.trip
    sup.disable(0.3)
    sup.enable(0.4)
    assert sup.force_for_step(0.4 + 10 * RAMP) == (0.0, 0.0) and not sup.trip


def test_a_command_faster_than_the_drives_slew_rate_trips_them():
    sup = CommandSupervisor(LIMIT, TIMEOUT, RAMP, max_slew=LIMIT)   # N per sample
    assert sup.offer(0, (0.0, 55.0), 0, now=0.0) == ''       # the first: from the drives' zero
    assert sup.offer(1, (50.0, -5.0), 1, now=0.001) == ''    # 60 N in one sample: the limit
    assert sup.offer(3, (-60.0, 0.0), 3, now=0.003) == ''    # 110 N in two samples
    reason = sup.offer(4, (0.0, 1.0), 4, now=0.004)          # 60.0 N: still the limit
    assert reason == ''
    reason = sup.offer(5, (-61.0, 1.0), 5, now=0.005)
    assert 'changed by 61 N in 1 sample(s)' in reason and 'tripped' in reason
    assert sup.counts.rejected_slew == 1 and sup.held == (0.0, 1.0)
    assert 'changed by 61 N' in sup.acknowledge(0.006)
    assert sup.offer(6, (-61.0, 1.0), 6, now=0.006) == ''    # after it: from zero again


def test_the_robots_drive_slew_rate_is_its_whole_range_per_period():
    params = load_parameters()
    sup = CommandSupervisor.for_robot(params, TIMEOUT, RAMP)
    assert sup.max_slew == pytest.approx(params.drive['max_slew_rate']
                                         * params.control_period)
    assert sup.max_slew == pytest.approx(2 * params.force_limit)


def test_zero_ramp_time_cuts_at_once():
    sup = CommandSupervisor(LIMIT, TIMEOUT, 0.0)
    sup.offer(0, (30.0, 30.0), 0, now=0.0)
    assert sup.force_for_step(2 * TIMEOUT) == (0.0, 0.0)


def test_reset_forgets_the_command(sup):
    sup.offer(0, (30.0, 30.0), 0, now=0.0)
    sup.reset(0.0)
    assert sup.held == (0.0, 0.0) and sup.last_counter == -1
    assert sup.offer(0, (1.0, 1.0), 0, now=0.0) == ''     # counter 0 is new again


def test_disabled_drives_ramp_to_zero_count_answers_and_apply_nothing(sup):
    sup.offer(0, (30.0, -12.0), 0, now=0.0)
    sup.disable(0.001)
    assert sup.force_for_step(0.001) == (30.0, -12.0)           # the ramp starts at the held force
    assert sup.force_for_step(0.001 + RAMP / 2) == pytest.approx((15.0, -6.0))
    assert sup.offer(1, (50.0, 50.0), 1, now=0.002) == ''       # an answer, not applied
    assert sup.last_counter == 1 and sup.counts.not_applied == 1 and sup.counts.accepted == 1
    assert sup.force_for_step(0.001 + RAMP) == pytest.approx((0.0, 0.0))
    assert sup.force_for_step(1.0) == (0.0, 0.0)
    assert 'stale' in sup.offer(1, (1.0, 1.0), 1, now=1.0)      # still validated
    sup.enable(2.0)
    assert sup.force_for_step(2.0) == (0.0, 0.0) and not sup.watchdog_active
    assert sup.offer(2, (4.0, 4.0), 2, now=2.001) == ''
    assert sup.force_for_step(2.002) == (4.0, 4.0)
    # enabled without a command: the watchdog counts from the enable
    sup.disable(3.0)
    sup.enable(3.0)
    assert sup.force_for_step(3.0 + TIMEOUT) == (0.0, 0.0) and not sup.watchdog_active
    sup.force_for_step(3.0 + 2 * TIMEOUT)
    assert sup.watchdog_active
    # a reset (the robot's) leaves disabled drives disabled
    sup.disable(4.0)
    sup.reset(4.0)
    assert not sup.enabled and sup.offer(0, (9.0, 9.0), 0, now=4.0) == ''
    assert sup.force_for_step(4.001) == (0.0, 0.0)


def test_the_delay_line_passes_each_latched_command_on_after_its_delay():
    """delay_samples d: the command answering sample k, latched at t_(k+1), acts over
    [t_(k+d), t_(k+d+1)]; zero force before, and a reset empties the line."""
    sup = CommandSupervisor(LIMIT, 1.0, RAMP, delay_samples=3)
    applied = []
    for k in range(6):
        applied.append(sup.force_for_step(0.001 * k))        # the force over [t_k, t_(k+1)]
        assert sup.offer(k, (float(k + 1), -float(k + 1)), k, 0.001 * k) == ''
    assert applied == [(0.0, 0.0)] * 3 + [(1.0, -1.0), (2.0, -2.0), (3.0, -3.0)]
    sup.reset(0.0)
    assert sup.force_for_step(0.0) == (0.0, 0.0)
    # one sample of delay (the default) is the plain zero-order hold
    plain = CommandSupervisor(LIMIT, 1.0, RAMP)
    plain.offer(0, (5.0, 5.0), 0, 0.0)
    assert plain.force_for_step(0.001) == (5.0, 5.0)


@pytest.mark.parametrize('delay', [0, -1, 1.5])
def test_a_delay_below_one_sample_is_refused(delay):
    with pytest.raises(ValueError, match='delay_samples'):
        CommandSupervisor(LIMIT, TIMEOUT, RAMP, delay_samples=delay)
