"""The observer's parts on their own: the gauge tare at rest (``estimation.tare``), the health
bookkeeping (``estimation.health``) and the linearization (``estimation.linear``)."""
import dataclasses

import numpy as np
import pytest

from lambda_control.estimation import (
    FilterHealth,
    GaugeTare,
    ObserverSettings,
    linearize_observer,
    make_observer,
)
from lambda_control.estimation.health import determines
from lambda_control.estimation.tare import arm_at_rest
from lambda_control.settings import load_controller_config
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters

SETTINGS = ObserverSettings.from_config(load_controller_config())
NOISE = 2e-6                                        # strain, the gauges' white noise
ROWS = np.array([[3.0], [7.0], [5.0], [0.0]])       # strain per m of e1; gauge 3 unused
REST = np.array([1e-4])                             # m, a static deflection at the tare pose


def tare(samples=50, tolerance=5e-6):
    return GaugeTare(ROWS, lambda sleds: REST, samples, tolerance)


def rest_readings(rng, n, offsets=(1e-5, -2e-5, 3e-5, 0.0), noise=NOISE):
    """n readings (n, 4) of the arm at rest: offsets + the rest deflection's strain + noise."""
    return np.asarray(offsets) + ROWS @ REST + noise * rng.standard_normal((n, 4))


# --- the tare -----------------------------------------------------------------------------------

def test_the_tare_averages_the_readings_and_subtracts_the_rest_deflection():
    t, rng = tare(), np.random.default_rng(0)
    readings = rest_readings(rng, 50)
    done = [t.add([0.1, 0.5], list(r)) for r in readings]
    assert done == [False] * 49 + [True] and t.done and t.invalid == ()
    np.testing.assert_allclose(t.offsets, readings.mean(axis=0) - ROWS @ REST, rtol=1e-12)
    np.testing.assert_array_equal(t.rest, REST)


def test_the_tare_restarts_when_the_sleds_move():
    t, rng = tare(), np.random.default_rng(1)
    readings = rest_readings(rng, 100)
    for r in readings[:40]:
        t.add([0.1, 0.5], list(r))
    # 10 um away: the robot was not at rest, the 40 readings are dropped
    assert not any(t.add([0.1 + 1e-5, 0.5], list(r)) for r in readings[40:89])
    assert t.add([0.1 + 1e-5, 0.5], list(readings[89]))
    np.testing.assert_allclose(t.offsets, readings[40:90].mean(axis=0) - ROWS @ REST,
                               rtol=1e-12)


def test_the_tare_restarts_when_a_gauge_scatters_beyond_its_noise():
    """The sleds at rest, but one gauge carries the arm's first mode (1.8 Hz, 10 noise standard
    deviations): the full window is refused, and the tare completes on the next window at
    rest."""
    t, rng = tare(samples=200), np.random.default_rng(2)
    swinging = rest_readings(rng, 200)
    swinging[:, 1] += 10 * NOISE * np.sin(2 * np.pi * 1.8 * 1e-3 * np.arange(200))
    assert not any(t.add([0.1, 0.5], list(r)) for r in swinging) and not t.done
    assert t.offsets == [0.0] * 4
    still = rest_readings(rng, 200)
    assert [t.add([0.1, 0.5], list(r)) for r in still] == [False] * 199 + [True]
    np.testing.assert_allclose(t.offsets, still.mean(axis=0) - ROWS @ REST, rtol=1e-12)


@pytest.mark.parametrize('noise', [1e-7, NOISE, 1e-4])
def test_the_rest_check_holds_at_any_noise_level(noise):
    """White noise alone is rest at any level; a 20 Hz vibration of 3 noise standard
    deviations (plus 1 microstrain: the check's floor) is not."""
    rng = np.random.default_rng(3)
    assert arm_at_rest(noise * rng.standard_normal((200, 4)))
    swing = np.sin(2 * np.pi * 20.0 * 1e-3 * np.arange(200))[:, None]
    assert not arm_at_rest(noise * rng.standard_normal((200, 4)) + (3 * noise + 1e-6) * swing)


def test_a_gauge_mostly_invalid_during_the_tare_is_named():
    """Gauge 2 non-finite in 3 of 4 readings, gauge 0 in 1 of 4: gauge 2 is invalid, gauge 0
    is tared on its finite readings."""
    t, rng = tare(samples=40), np.random.default_rng(4)
    readings = rest_readings(rng, 40)
    k = np.arange(40)
    readings[k % 4 != 0, 2] = np.nan
    readings[k % 4 == 1, 0] = np.inf
    for r in readings:
        t.add([0.1, 0.5], list(r))
    assert t.done and t.invalid == (2,)
    finite = readings[k % 4 != 1, 0]
    assert t.offsets[0] == pytest.approx(finite.mean() - ROWS[0] @ REST, rel=1e-12)


# --- the health bookkeeping -----------------------------------------------------------------------

def health(**changes):
    settings = dataclasses.replace(SETTINGS, **changes)
    return FilterHealth(settings, ROWS[:3], (0, 1, 2), 4, detect_stuck=True)


def test_the_latch_keeps_its_first_reason_until_reset():
    h = health()
    h.fail('first')
    h.fail('second')
    assert not h.healthy and h.reason == 'first'
    h.reset()
    assert h.healthy and h.reason == '' and h.failed == set()


def test_an_encoder_glitch_is_a_jump_beyond_the_limit_and_the_prediction():
    h = health(encoder_gate=1e-3, gate=5.0)
    var = (1e-4) ** 2                       # a prediction spread of 0.1 mm
    # 0.8 mm is 8 sigma but below the limit (breakaway): accepted; 2 mm is rejected; after a
    # gap the prediction has spread (1 mm sigma): 2 mm is accepted
    assert h.gate_encoders([8e-4, 2e-3], [var, var]) == ([True, False], 1)
    assert h.gate_encoders([2e-3, 2e-3], [(1e-3) ** 2, var]) == ([True, False], 1)
    assert h.healthy


def test_an_encoder_without_valid_readings_stops_the_filter():
    h = health(fail_samples=5)
    for _ in range(4):
        assert h.gate_encoders([0.0, float('nan')], [1.0, 1.0]) == ([True, False], 0)
    assert h.healthy
    h.gate_encoders([0.0, float('nan')], [1.0, 1.0])
    assert not h.healthy and h.reason == 'no valid encoder reading for 5 samples'


def test_a_gauge_beyond_the_soft_gate_is_skipped_and_kept():
    """8 sigma (the higher modes' strain near the base joint): skipped every time, never out."""
    h = health(gate=5.0, fault_gate=20.0, fail_samples=5)
    for _ in range(50):
        assert h.gate_gauges([0.0, 8.0, 0.0], [1.0] * 3) == ([True, False, True], 1)
    assert h.failed == set()


def test_a_gauge_faulty_for_fail_samples_in_a_row_is_taken_out():
    h = health(gate=5.0, fault_gate=20.0, fail_samples=5)
    for k in range(24):          # 30 sigma, every fifth sample fine: the count restarts
        h.gate_gauges([0.0, 0.0 if k % 5 == 4 else 30.0, 0.0], [1.0] * 3)
    assert h.failed == set()
    for _ in range(5):
        h.gate_gauges([0.0, float('nan'), 0.0], [1.0] * 3)
    assert h.failed == {1}
    assert h.gate_gauges([0.0, 0.0, 0.0], [1.0] * 3) == ([True, False, True], 0)


def test_a_stuck_gauge_is_taken_out_unless_the_readings_are_exact():
    h = health(stuck_samples=10)
    rng = np.random.default_rng(5)
    for _ in range(11):
        h.check_stuck([1e-5, *rng.standard_normal(3)])
    assert h.failed == {0}
    exact = FilterHealth(dataclasses.replace(SETTINGS, stuck_samples=10), ROWS[:3], (0, 1, 2), 4,
                         detect_stuck=False)
    for _ in range(11):
        exact.check_stuck([1e-5, 0.0, 0.0, 0.0])
    assert exact.failed == set()


def test_too_few_working_gauges_stop_the_filter():
    h = health()
    h.take_out([0, 1])
    h.check_observable()
    assert h.healthy                        # one gauge still determines the one coordinate
    h.take_out([2])
    h.check_observable()
    assert not h.healthy and 'too few working strain gauges (failed: 0, 1, 2)' in h.reason
    assert determines(ROWS[:1]) and not determines(ROWS[3:]) and not determines(ROWS[:0])


def test_the_nis_window_slides_and_judges_only_when_asked():
    h = health(nis_window=4, nis_limit=10.0)
    for nis in (1.0, 2.0, 3.0, 4.0):
        h.record_nis(nis, 2, judged=True)
    assert h.nis_mean == pytest.approx(10.0 / 8) and h.last_nis == 4.0
    h.record_nis(9.0, 2, judged=True)       # the 1.0 leaves the window
    assert h.nis_mean == pytest.approx(18.0 / 8) and h.healthy
    for _ in range(4):
        h.record_nis(100.0, 2, judged=False)    # before the tare: not judged
    assert h.healthy and h.nis_mean == pytest.approx(50.0)
    h.record_nis(100.0, 2, judged=True)
    assert not h.healthy and h.reason.startswith('inconsistent filter: mean normalized')


# --- the linearization ----------------------------------------------------------------------------

def test_the_observer_method_is_the_linearization_function():
    reduced = LambdaModel(default_parameters(), 'reduced')
    observer = make_observer(reduced)
    q = reduced.home()[0][reduced.independent]
    a, b = observer.linearized(q), linearize_observer(observer, q)
    for field in dataclasses.fields(a):
        np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name))
    assert a.gauges == observer.gauges and a.gain.shape == (observer.n_x, 2 + len(observer.gauges))
