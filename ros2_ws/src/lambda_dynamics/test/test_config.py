"""The one configuration loader and validator: files found in share/ or the source tree, every
refusal naming the file and the key path."""
import pathlib

import pytest
import yaml

from lambda_dynamics import config
from lambda_dynamics.config import ConfigError, config_file, read_yaml
from lambda_dynamics.parameters import DEFAULT_PATH, ParameterError, load_parameters

SOURCE = pathlib.Path(__file__).resolve().parents[1] / 'config'


def test_a_package_file_is_found_installed_or_in_the_source_tree(monkeypatch):
    path = config_file('lambda_dynamics', 'robot.yaml')
    assert path.is_file() and path.parent.name == 'config'
    assert path.read_text() == (SOURCE / 'robot.yaml').read_text()
    monkeypatch.setattr(config, '_share_dir', lambda package: None)    # no ament index
    assert config_file('lambda_dynamics', 'robot.yaml') == SOURCE / 'robot.yaml'


def test_missing_malformed_and_non_mapping_files_name_the_file(tmp_path):
    with pytest.raises(ConfigError, match=r'nothing\.yaml: cannot read'):
        read_yaml(tmp_path / 'nothing.yaml')
    (tmp_path / 'broken.yaml').write_text('a: [unclosed')
    with pytest.raises(ConfigError, match=r'broken\.yaml: cannot read the file: malformed'):
        read_yaml(tmp_path / 'broken.yaml')
    (tmp_path / 'list.yaml').write_text('- 1\n- 2\n')
    with pytest.raises(ConfigError, match=r'list\.yaml: expected a mapping'):
        read_yaml(tmp_path / 'list.yaml')


def robot_file(tmp_path, change):
    data = yaml.safe_load(DEFAULT_PATH.read_text())
    change(data)
    path = tmp_path / 'robot.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('change, message', [
    (lambda d: d['control']['late_stop'].update(window='long'),
     r'control\.late_stop\.window: Input should be a valid number'),          # bad type
    (lambda d: d['control']['late_stop'].update(windows=2.0),
     r'control\.late_stop\.windows: unknown key'),                            # unknown key
    (lambda d: d['control']['late_stop'].pop('window'),
     r'control\.late_stop\.window: missing'),                                 # missing key
    (lambda d: d['control']['late_stop'].update(miss_share=1.5),
     r'control\.late_stop\.miss_share: Input should be less than or equal to 1'),   # range
    (lambda d: d['control']['late_stop'].update(window=1e-4),
     r'control\.late_stop\.window: at least one control period'),             # cross-check
    (lambda d: d['fe'].update(n_elements=16.0),
     r'fe\.n_elements: Input should be a valid integer'),                     # no float -> int
    (lambda d: d['sensors'].update(ideal=1),
     r'sensors\.ideal: Input should be a valid boolean'),                     # no int -> bool
])
def test_a_refused_robot_file_names_the_file_and_the_key_path(tmp_path, change, message):
    path = robot_file(tmp_path, change)
    with pytest.raises(ParameterError, match=rf'robot\.yaml: {message}'):
        load_parameters(path)


def test_the_parameter_error_is_the_configuration_error():
    assert issubclass(ParameterError, ConfigError) and issubclass(ConfigError, ValueError)


def test_the_values_are_those_of_the_file():
    data = yaml.safe_load(DEFAULT_PATH.read_text())
    params = load_parameters()
    late, period = data['control']['late_stop'], data['control']['period']
    assert params.data == data
    assert params.late_stop == (late['miss_share'], round(late['window'] / period))
