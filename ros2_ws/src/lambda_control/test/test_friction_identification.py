"""The friction identification's core (lambda_control.friction_identification): the fit
recovers a known law from its own curve, the sweep's options are checked. On the exact plant:
lambda_bringup/test/test_identify_friction.py."""
import dataclasses

import numpy as np
import pytest

from lambda_control.friction_identification import (
    DEFAULT_SPEEDS,
    FITTED,
    Sweep,
    SweepPoint,
    first_mode_frequency,
    fit_friction,
    resisting_force,
    sweep_leaves_workspace,
)
from lambda_dynamics.friction import Friction
from lambda_dynamics.parameters import default_parameters

LAW = Friction(viscous=3.0, coulomb=0.8, static=1.4, stribeck_velocity=0.015,
               smoothing_velocity=0.002)


def points_of(law, speeds, noise=0.0, seed=0) -> list:
    """SweepPoints on ``law``'s curve at +-speeds, the force with Gaussian noise (N)."""
    rng = np.random.default_rng(seed)
    v = np.array([s for speed in speeds for s in (speed, -speed)])
    force = resisting_force(law, v) + noise * rng.standard_normal(v.size)
    return [SweepPoint(1, float(a), float(a), float(f), noise) for a, f in zip(v, force)]


def test_the_fit_recovers_a_known_law_from_its_curve():
    """Points on a law's curve at the default speeds: the fit returns its parameters (to
    1e-6 relative) and residuals at round-off; with 20 mN of noise, within 5 %."""
    exact = fit_friction(points_of(LAW, DEFAULT_SPEEDS), LAW.smoothing_velocity)
    for name in FITTED:
        assert getattr(exact.friction, name) == pytest.approx(getattr(LAW, name), rel=1e-6)
    assert exact.rms_residual < 1e-9 and exact.friction.smoothing_velocity == 0.002
    noisy = fit_friction(points_of(LAW, DEFAULT_SPEEDS, noise=0.02), LAW.smoothing_velocity)
    for name in FITTED:
        assert getattr(noisy.friction, name) == pytest.approx(getattr(LAW, name), rel=0.05)
    assert 0.01 < noisy.rms_residual < 0.03
    report = noisy.as_dict()
    assert set(report['parameters']) == {f.name for f in dataclasses.fields(Friction)}
    first = report['points'][0]
    assert first['fitted_force'] + first['residual'] == pytest.approx(first['force'])


def test_a_fit_needs_as_many_speeds_as_parameters():
    with pytest.raises(ValueError, match='4 or more speeds'):
        fit_friction(points_of(LAW, (0.01, 0.02, 0.05)), 0.002)


@pytest.mark.parametrize('options, message', [
    ({'speeds': (0.01, -0.02, 0.03, 0.04)}, 'speeds: positive finite'),
    ({'speeds': (0.01, 0.02, 0.02)}, 'speeds: at least 4 different'),
    ({'settle_time': 0.0}, 'settle_time: must be positive'),
    ({'velocity_gain': float('nan')}, 'velocity_gain: must be positive'),
])
def test_a_bad_sweep_is_refused_naming_the_option(options, message):
    with pytest.raises(ValueError, match=message):
        Sweep.for_first_mode(1.8, **options)


def test_the_sweep_is_tuned_to_the_first_mode():
    """Ramps and windows last one period of the reduced model's first mode (1.797 Hz at home,
    sleds held: docs/model.md)."""
    frequency = first_mode_frequency(default_parameters())
    assert frequency == pytest.approx(1.797, abs=1e-3)
    sweep = Sweep.for_first_mode(frequency)
    assert sweep.ramp_time == sweep.window == pytest.approx(1.0 / frequency)
    assert sweep.displacement() == pytest.approx(
        0.12 * (sweep.ramp_time / 2 + sweep.settle_time + sweep.window))


def test_the_default_sweep_stays_on_the_rail_and_a_fast_one_is_caught():
    """From home the default sweep (0.124 m each way at 120 mm/s) keeps both sleds on the rail
    and the loop closable; at 0.4 m/s sled 2 (home 0.35 m) would reach 0.76 m, past the rail's
    end at 0.7 m."""
    params = default_parameters()
    sweep = Sweep.for_first_mode(first_mode_frequency(params))
    assert sweep_leaves_workspace(params, params.home, sweep) == ''
    fast = Sweep.for_first_mode(first_mode_frequency(params), speeds=(0.1, 0.2, 0.3, 0.4))
    assert 'sled 2 at 0.7639 m (sample 1) is outside the rail travel' in \
        sweep_leaves_workspace(params, params.home, fast)
