"""Paths and time laws."""
import numpy as np
import pytest

from lambda_control.paths import GoalTolerances, PathError, blend, make_path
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


def paths_file(**line_tolerances):
    """paths.yaml as loaded, the line with its own ``tolerances`` (m) if given."""
    from lambda_control.paths import load_path_config
    config = load_path_config()
    if line_tolerances:
        config['paths']['line']['tolerances'] = line_tolerances
    return config


def test_a_goal_takes_the_files_tolerances_or_its_own():
    config = paths_file()
    file = config['tolerances']
    assert GoalTolerances.for_goal('eight', config=config) == GoalTolerances(file['path'],
                                                                              file['goal'])
    # mm in the goal; 0: the default; negative: not checked
    assert GoalTolerances.for_goal('eight', 12.5, -1.0, config) == GoalTolerances(0.0125, None)
    assert GoalTolerances(0.0125, None).in_mm()[0] == 12.5
    assert np.isnan(GoalTolerances(0.0125, None).in_mm()[1])
    # a path's own tolerances replace the file's for that path only
    config = paths_file(path=0.02, goal=0.001)
    assert GoalTolerances.for_goal('line', config=config) == GoalTolerances(0.02, 0.001)
    assert GoalTolerances.for_goal('eight', config=config).path == file['path']
    # and they do not change the path itself (its feedforward's cache key)
    plain = make_path('line', (0.35, 0.606), config=paths_file(), sample_rate=RATE)
    own = make_path('line', (0.35, 0.606), config=config, sample_rate=RATE)
    assert plain.describe() == own.describe()


@pytest.mark.parametrize('name, path_mm, goal_mm, match', [
    ('circle', 0.0, 0.0, "unknown path 'circle'"),
    ('line', float('nan'), 0.0, 'path_tolerance_mm must be finite'),
    ('line', 0.0, float('inf'), 'goal_tolerance_mm must be finite'),
])
def test_bad_tolerances_are_refused(name, path_mm, goal_mm, match):
    with pytest.raises(PathError, match=match):
        GoalTolerances.for_goal(name, path_mm, goal_mm, paths_file())


def test_a_tolerance_is_violated_only_beyond_it():
    tol = GoalTolerances(0.05, 0.005)
    assert tol.violated('path', 0.05) == '' and tol.violated('goal', 0.004) == ''
    assert tol.violated('path', 0.0612) == ('path tolerance violated: tip error 61.2 mm during '
                                            'the path (tolerance 50.0 mm)')
    assert 'at the end of the horizon (tolerance 5.0 mm)' in tol.violated('goal', 0.0071)
    assert GoalTolerances(None, None).violated('path', 1.0) == ''


def test_tolerances_are_not_path_parameters():
    with pytest.raises(PathError, match="unknown parameter 'tolerances'"):
        make_path('line', (0.35, 0.606), {'tolerances': 0.1}, config=paths_file(path=0.02,
                                                                                goal=0.001),
                  sample_rate=RATE)
