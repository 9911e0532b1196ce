"""Paths and time laws."""
import numpy as np
import pytest

from lambda_control.paths import PathError, blend, make_path
from lambda_dynamics.parameters import default_parameters

RATE = default_parameters().control_rate   # Hz


def test_blend_is_c4_with_rest_at_both_ends():
    for order in range(1, 5):
        for tau in (0.0, 1.0):
            assert blend(np.array([tau]), order)[0] == pytest.approx(0.0, abs=1e-12)
    assert blend(np.array([0.0]))[0] == 0.0 and blend(np.array([1.0]))[0] == 1.0
    tau = np.linspace(0, 1, 2001)
    assert np.all(np.diff(blend(tau)) >= -1e-15)


@pytest.mark.parametrize('name', ['line', 'eight'])
def test_derivatives_match_finite_differences(name):
    path = make_path(name, (0.35, 0.606), sample_rate=RATE)
    t = np.linspace(0.0, path.horizon, 40001)
    y, yd, ydd = path.evaluate(t)
    dt = t[1] - t[0]
    np.testing.assert_allclose((y[:, 2:] - y[:, :-2]) / (2 * dt), yd[:, 1:-1], atol=1e-5)
    np.testing.assert_allclose((yd[:, 2:] - yd[:, :-2]) / (2 * dt), ydd[:, 1:-1], atol=1e-3)


def test_line_geometry_and_phases():
    path = make_path('line', (0.35, 0.606), sample_rate=RATE)
    y, _, _ = path.evaluate([0.0, path.horizon])
    np.testing.assert_allclose(y[:, 1] - y[:, 0], 0.15 * np.array([np.sqrt(0.5), -np.sqrt(0.5)]))
    assert path.horizon == pytest.approx(3.0)
    assert list(path.phase([0.5, 1.5, 2.5])) == [0, 1, 2]
    assert len(path.sample_times()) == 3001


def test_eight_is_centred_with_width_and_height():
    path = make_path('eight', (0.35, 0.606), sample_rate=RATE)
    y, _, _ = path.evaluate(np.linspace(0, path.horizon, 20001))
    assert y[0].max() - y[0].min() == pytest.approx(0.10, rel=1e-4)
    assert y[1].max() - y[1].min() == pytest.approx(0.10, rel=1e-4)
    np.testing.assert_allclose(y[:, 0], y[:, -1], atol=1e-12)


@pytest.mark.parametrize('name, overrides, match', [
    ('circle', {}, 'unknown path'),
    ('line', {'colour': 1}, 'unknown parameter'),
    ('line', {'duration': -1.0}, r'paths\.line\.duration: .*greater than 0'),
    ('line', {'length': float('nan')}, 'finite'),
    ('eight', {'pre_actuation': -0.5}, 'pre_actuation: .*greater than or equal to 0'),
])
def test_bad_requests_are_refused(name, overrides, match):
    with pytest.raises(PathError, match=match):
        make_path(name, (0.35, 0.606), overrides, sample_rate=RATE)
