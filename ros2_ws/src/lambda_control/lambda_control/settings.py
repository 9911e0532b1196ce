"""Loading of the controller package's YAML settings (controllers.yaml, paths.yaml)."""
from __future__ import annotations

import pathlib

import yaml

CONTROLLERS_FILE = pathlib.Path(__file__).with_name('controllers.yaml')


def load_controller_config(path=None) -> dict:
    """Control-law settings and gain-design weights (default: the package's controllers.yaml)."""
    path = pathlib.Path(path) if path is not None else CONTROLLERS_FILE
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ValueError(f'{path}: cannot read controller settings: {error}') from None
    for key in ('gain_design', 'lqr', 'manual'):
        if not isinstance(data, dict) or key not in data:
            raise ValueError(f'{path}: missing key {key!r}')
    return data


def load_controller_inputs(robot_file: str = '', settings_file: str = ''):
    """What a controller is built from: (robot parameters, controllers.yaml settings,
    observer settings), from the files given or the packages' defaults ('' each);
    ValueError naming the file and the key."""
    from lambda_dynamics.parameters import load_parameters

    from .estimation import ObserverSettings
    params = load_parameters(robot_file or None)
    settings = load_controller_config(settings_file or None)
    return params, settings, ObserverSettings.from_config(settings)
