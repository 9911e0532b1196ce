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
