"""User configurations of the studies and the runner are refused up front, naming the key, and
a subset of paths is a configuration like any other: compare's figures and results for the
line alone, the runner's parameter file and the paths of the user's own paths file."""
import argparse

import pytest
import yaml

from lambda_bringup.experiment import parse_args, validate
from lambda_bringup.studies.compare import (
    DEFAULT_CONFIG,
    ConfigError,
    case_parameters,
    load_config,
    oscillation_floors,
    plot,
    run_specs,
)


def write(tmp_path, text, name='my.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD = '''plant_model: ffrf
paths: [line]
controllers: [r-nlc, pd]
cases:
  nominal: {}
  heavy: {plant_scale: {arm1.tip_mass: 1.2}}
'''


def test_a_subset_of_the_paths_is_a_configuration(tmp_path):
    cfg = load_config(write(tmp_path, GOOD))
    assert cfg['paths'] == ['line'] and set(cfg['cases']) == {'nominal', 'heavy'}


@pytest.mark.parametrize('change, key', [
    (('paths', ['circle']), 'paths'),
    (('controllers', ['mpc']), 'controllers'),
    (('plant_model', 'rigid'), 'plant_model'),
    (('cases', {'x': {'plant_scale': {'arm1.no_such_key': 2.0}}}), 'cases.x'),
    (('cases', {'x': {'estimator': 'ukf'}}), 'cases.x.estimator'),
    (('cases', {'x': {'plant_sets': {}}}), 'cases.x.plant_sets'),
    (('extra', 1), 'extra'),
    (('post_actuation', -1.0), 'post_actuation'),
    (('oscillation_floor_case', 'frictionless'), 'oscillation_floor_case'),
])
def test_a_malformed_comparison_is_refused_naming_the_key(tmp_path, change, key):
    cfg = yaml.safe_load(GOOD)
    cfg[change[0]] = change[1]
    with pytest.raises(ConfigError, match=f': {key}: '):
        load_config(write(tmp_path, yaml.safe_dump(cfg)))
    with pytest.raises(ConfigError, match='expected a mapping'):
        load_config(write(tmp_path, 'line\n'))


def row(path, controller, case='nominal'):
    return {'case': case, 'plant': 'ffrf', 'path': path, 'controller': controller,
            'feedforward': 'stable', 'rms_error_mm': 1.0, 'max_error_mm': 2.0,
            'max_oscillation_mm': 0.5}


def test_the_comparison_holds_its_paths_long_enough_and_has_a_frictionless_floor_case():
    """3 s after the path at least (issue #31), and the floor's case switches the friction of
    the plant it runs off."""
    cfg = load_config(DEFAULT_CONFIG)
    assert cfg['post_actuation'] >= 3.0
    floor = case_parameters(cfg['cases'][cfg['oscillation_floor_case']] or {})
    friction = {'exact': 'exact_plant.friction', 'ffrf': 'sleds.friction.enabled'}
    assert floor.value(friction[cfg['plant_model']]) is False


def test_the_floor_cases_feedforward_runs_even_when_cases_leave_it_out(tmp_path):
    extra = 'post_actuation: 3.0\noscillation_floor_case: heavy\n'
    cfg = load_config(write(tmp_path, GOOD + extra))
    runs = {(r['case'], r['path'], r['controller'], r['feedforward'])
            for r in run_specs(cfg, ['nominal'], 'ffrf')}
    assert runs == {('nominal', 'line', 'r-nlc', 'stable'), ('nominal', 'line', 'pd', 'stable'),
                    ('nominal', 'line', 'pd', 'rigid'), ('nominal', 'line', 'ff', 'stable'),
                    ('heavy', 'line', 'ff', 'stable')}
    specs = run_specs(cfg, ['nominal', 'heavy'], 'ffrf')
    assert len(specs) == 8 and all(r['post_actuation'] == 3.0 for r in specs)
    heavy = next(r for r in specs if r['case'] == 'heavy')
    assert heavy['case_spec'] == {'plant_scale': {'arm1.tip_mass': 1.2}}


def test_the_oscillation_floor_is_the_feedforward_alone_of_the_floor_case():
    rows = [dict(row(path, law, case), max_oscillation_mm=value) for path, law, case, value in (
        ('line', 'ff', 'nominal', 1.0), ('line', 'ff', 'cold', 0.25), ('line', 'pd', 'cold', 0.5),
        ('eight', 'ff', 'cold', 3.0), ('eight', 'r-nlc', 'cold', 2.0))]
    assert oscillation_floors(rows, 'cold') == {'line': 0.25, 'eight': 3.0}
    assert oscillation_floors(rows, 'hot') == {}


def test_the_figures_take_the_paths_that_ran(tmp_path):
    """The line alone (the figure once assumed both paths and raised StopIteration)."""
    files = plot([row('line', 'r-nlc'), row('line', 'nlc'), row('line', 'pd')], tmp_path)
    assert [f.name for f in files] == ['compare_figure2.png'] and files[0].stat().st_size > 0


def refused(args) -> str:
    def parser_error(message):
        raise argparse.ArgumentError(None, message)
    with pytest.raises(argparse.ArgumentError) as error:
        validate(args, parser_error)
    return str(error.value)


def test_a_parameter_file_that_is_no_parameter_mapping_is_refused(tmp_path):
    bare = write(tmp_path, 'eight\n', 'bare.yaml')
    assert 'expected a mapping' in refused(parse_args(['--path', 'line', '--params',
                                                       str(bare)]))
    sectionless = write(tmp_path, 'trajectory: {stop_time: 1.0}\n', 'flat.yaml')
    assert 'flat.yaml: trajectory.ros__parameters: missing' in refused(
        parse_args(['--path', 'line', '--params', str(sectionless)]))


def test_a_path_of_the_users_own_paths_file_is_accepted(tmp_path):
    from lambda_control.paths import load_path_config
    paths = load_path_config()
    paths['paths']['slow_line'] = dict(paths['paths']['line'])
    own = write(tmp_path, yaml.safe_dump(paths), 'my_paths.yaml')
    params = write(tmp_path, yaml.safe_dump(
        {'trajectory': {'ros__parameters': {'paths_file': str(own)}}}), 'params.yaml')
    args = parse_args(['--path', 'slow_line', '--params', str(params)])
    validate(args, pytest.fail)
    assert "unknown path 'slow_line'" in refused(parse_args(['--path', 'slow_line']))
