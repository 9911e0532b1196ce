"""The parameter set: validation names the offending key; hashing."""
import pytest
import yaml

from lambda_dynamics.parameters import (
    DEFAULT_PATH,
    ParameterError,
    default_parameters,
    load_parameters,
)


@pytest.mark.parametrize('override, key', [
    ({'arm1.length': -0.7}, 'arm1.length'),
    ({'arm2.length': 0.0}, 'arm2.length'),
    ({'sleds.mass': -2.0}, 'sleds.mass'),
    ({'arm1.tip_mass': -0.1}, 'arm1.tip_mass'),
    ({'fe.n_elements': 0}, 'fe.n_elements'),
    ({'fe.n_elements': 2.5}, 'fe.n_elements'),
    ({'section.density': 'heavy'}, 'section.density'),
    ({'sleds.home': [0.0, 1.2]}, 'sleds.home'),
    ({'sleds.home': [0.0, 0.75]}, 'sleds.home'),        # loop cannot close: 0.75 > 0.35 + 0.35
    ({'arm1.joint_position': 0.8}, 'arm1.joint_position'),
    ({'models.plant.arm1_modes': -1}, 'models.plant.arm1_modes'),
    ({'section.youngs_modulus': float('nan')}, 'section.youngs_modulus'),
])
def test_bad_parameters_are_rejected_naming_the_key(override, key):
    with pytest.raises(ParameterError, match=key.replace('.', r'\.')):
        default_parameters().with_overrides(override)


def test_unknown_and_missing_keys_are_named(tmp_path):
    data = yaml.safe_load(DEFAULT_PATH.read_text())
    data['arm1']['colour'] = 'red'
    path = tmp_path / 'robot.yaml'
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ParameterError, match=r'arm1\.colour: unknown'):
        load_parameters(path)
    del data['arm1']['colour']
    del data['sleds']['mass']
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ParameterError, match=r'sleds\.mass: missing'):
        load_parameters(path)


def test_malformed_file_is_reported(tmp_path):
    path = tmp_path / 'broken.yaml'
    path.write_text('arm1: [unclosed')
    with pytest.raises(ParameterError, match='cannot read'):
        load_parameters(path)


def test_hash_changes_with_any_value():
    p = default_parameters()
    assert p.hash == default_parameters().hash
    assert p.with_overrides({'arm1.tip_mass': 0.12}).hash != p.hash


def test_outside_travel_names_the_first_sled_and_sample_off_the_rail():
    p = default_parameters()
    lo, hi = p.travel
    assert p.outside_travel([lo, hi]) == ''
    assert p.outside_travel([[0.0, 0.35], [0.01, 0.36]]) == ''
    assert p.outside_travel([[0.0, 0.35], [0.0, hi + 0.003]]) == (
        f'sled 2 at {hi + 0.003:.4f} m (sample 1) is outside the rail travel [{lo}, {hi}] m')
    assert p.outside_travel([lo - 1e-6, 0.0]).startswith('sled 1 at')
    assert 'sled 1 at nan m' in p.outside_travel([float('nan'), 0.0])


def test_outside_workspace_refuses_sled_distances_where_the_loop_cannot_close():
    from lambda_dynamics.parameters import WORKSPACE_MARGIN
    p = default_parameters()
    reach = p.joint_position + p.arm2_length                  # the arms stretched: 0.7 m
    assert p.outside_workspace([[0.0, 0.35], [0.1, 0.5]]) == ''
    assert p.outside_workspace([0.0, reach - 2 * WORKSPACE_MARGIN]) == ''
    near = p.outside_workspace([[0.0, 0.35], [0.0, reach - WORKSPACE_MARGIN / 2]])
    assert near.startswith('sled distance 0.6975 m (sample 1) is outside the workspace')
    assert 'sled distance 0.0010 m' in p.outside_workspace([0.3, 0.301])   # sleds together
    assert 'rail travel' in p.outside_workspace([0.0, 5.0])                # the travel first


def test_a_set_recorded_before_the_exact_plants_own_step_reads_with_the_step_it_ran():
    import copy
    import json

    from lambda_dynamics.parameters import RobotParameters, _canonical_hash
    data = copy.deepcopy(default_parameters().data)
    del data['exact_plant']['step']            # as recorded before the key existed
    text = json.dumps({'hash': _canonical_hash(data), 'source': 'old', 'data': data})
    old = RobotParameters.from_json(text, 'recording')
    assert old.exact['step'] == data['simulation']['step'] == 0.0005
    # today's sets read as recorded
    p = default_parameters()
    assert RobotParameters.from_json(p.to_json(), 'recording').exact['step'] == p.exact['step']
    with pytest.raises(ParameterError, match='does not match'):      # the hash still guards it
        RobotParameters.from_json(text.replace('0.0005', '0.0001'), 'recording')
