"""controllers.yaml and paths.yaml through the one validator: each refusal names the file and
the key path."""
import pytest
import yaml

from lambda_control.paths import DEFAULT_PATHS_FILE, PathError, load_path_config
from lambda_control.settings import CONTROLLERS_FILE, load_controller_config, load_controller_inputs
from lambda_dynamics.config import ConfigError


def write(tmp_path, source, change, name):
    data = yaml.safe_load(source.read_text())
    change(data)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_files_live_in_the_packages_config_folder():
    assert CONTROLLERS_FILE.parent.name == 'config' and DEFAULT_PATHS_FILE.parent.name == 'config'
    assert load_controller_config()['gain_design'] == 'lqr'
    assert set(load_path_config()['paths']) == {'line', 'eight'}


@pytest.mark.parametrize('change, message', [
    (lambda d: d['lqr']['sled'].update(input_weight='one'),
     r'lqr\.sled\.input_weight: Input should be a valid number'),
    (lambda d: d['manual'].update(pd_gain=1.0), r'manual\.pd_gain: unknown key'),
    (lambda d: d['observer'].pop('nis_limit'), r'observer\.nis_limit: missing'),
    (lambda d: d['observer'].update(gate=-1.0), r'observer\.gate: Input should be greater than 0'),
    (lambda d: d.update(gain_design='pole placement'), r'gain_design: Input should be'),
    (lambda d: d['observer'].update(initial_sigma=[1.0]), r'observer\.initial_sigma: '),
    (lambda d: d['observer'].update(disturbance_compensation='on'),
     r'observer\.disturbance_compensation: Input should be a valid boolean'),
])
def test_a_refused_controller_file_names_the_key_path(tmp_path, change, message):
    path = write(tmp_path, CONTROLLERS_FILE, change, 'controllers.yaml')
    with pytest.raises(ConfigError, match=rf'controllers\.yaml: {message}'):
        load_controller_config(path)
    with pytest.raises(ValueError, match=message):
        load_controller_inputs('', str(path))


@pytest.mark.parametrize('change, message', [
    (lambda d: d['paths']['line'].update(length='long'),
     r'paths\.line\.length: Input should be a valid number'),
    (lambda d: d['paths']['eight'].update(depth=0.1), r'paths\.eight\.depth: unknown key'),
    (lambda d: d['paths']['line'].pop('duration'), r'paths\.line\.duration: missing'),
    (lambda d: d.update(pre_actuation=-1.0), r'pre_actuation: Input should be greater than or'),
    (lambda d: d['paths']['eight'].update(length=0.1), r'paths\.eight: a eight has the keys'),
    (lambda d: d.pop('tolerances'), r'tolerances: missing'),
    (lambda d: d['tolerances'].update(path=0.0), r'tolerances\.path: Input should be greater'),
    (lambda d: d['paths']['line'].update(tolerances={'path': 0.01}),
     r'paths\.line\.tolerances\.goal: missing'),
])
def test_a_refused_path_file_names_the_key_path(tmp_path, change, message):
    path = write(tmp_path, DEFAULT_PATHS_FILE, change, 'paths.yaml')
    with pytest.raises(PathError, match=rf'paths\.yaml: {message}'):
        load_path_config(path)


def test_a_malformed_file_names_the_file(tmp_path):
    (tmp_path / 'paths.yaml').write_text('paths: {line: [unclosed')
    with pytest.raises(PathError, match=r'paths\.yaml: cannot read the file: malformed'):
        load_path_config(tmp_path / 'paths.yaml')
    with pytest.raises(ConfigError, match=r'nothing\.yaml: cannot read'):
        load_controller_config(tmp_path / 'nothing.yaml')
