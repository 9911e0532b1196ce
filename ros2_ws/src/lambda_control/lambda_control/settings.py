"""Loading of the controller package's YAML settings (config/controllers.yaml)."""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from lambda_dynamics.config import Finite, Model, config_file, invalid, load
from lambda_dynamics.friction import Friction
from lambda_dynamics.robot_config import Friction as FrictionSection

from .estimation.settings import ObserverConfig

CONTROLLERS_FILE = config_file('lambda_control', 'controllers.yaml')

Pair = Annotated[list[Finite], Field(min_length=2, max_length=2)]
Gains = Annotated[list[list[Finite]], Field(min_length=2, max_length=2)]   # one row per sled


class SledWeights(Model):
    position_weight: Finite
    velocity_weight: Finite
    input_weight: Finite


class ActiveDampingWeights(Model):
    elastic_weight: Finite
    elastic_rate_weight: Finite
    sled_weight: Finite
    input_weight: Finite


class LqrWeights(Model):
    sled: SledWeights
    elastic: SledWeights
    active_damping: ActiveDampingWeights


class ManualGains(Model):
    kp: list[Finite]              # [sled, sled, elastic...]
    kd: list[Finite]
    pd_kp: Pair
    pd_kd: Pair
    active_damping: Gains
    active_damping_nlc: Gains


class FrictionFeedforward(FrictionSection):
    """The sled friction the laws feed forward: the plant's law and keys (robot.yaml
    sleds.friction), the controller's own values."""

    @model_validator(mode='after')
    def _breakaway(self):
        if self.static < self.coulomb:
            raise invalid('static', 'must be at least friction_feedforward.coulomb')
        return self


class ControllersFile(Model):
    """controllers.yaml."""

    gain_design: Literal['lqr', 'manual']
    lqr: LqrWeights
    manual: ManualGains
    friction_feedforward: FrictionFeedforward
    observer: ObserverConfig


def load_controller_config(path=None) -> dict:
    """Control-law settings and gain-design weights (default: the package's controllers.yaml),
    validated; ConfigError naming the file and the key path."""
    data, _ = load(ControllersFile, path if path is not None else CONTROLLERS_FILE)
    return data


def friction_feedforward(settings: dict) -> Friction | None:
    """The friction law the laws feed forward (controllers.yaml ``friction_feedforward``, the
    plant's law of lambda_dynamics.friction with the controller's values); None when it is
    not enabled."""
    section = settings['friction_feedforward']
    return Friction.from_parameters(section) if section['enabled'] else None


def load_controller_inputs(robot_file: str = '', settings_file: str = ''):
    """What a controller is built from: (robot parameters, controllers.yaml settings,
    observer settings), from the files given or the packages' defaults ('' each);
    ValueError (ConfigError) naming the file and the key."""
    from lambda_dynamics.parameters import load_parameters

    from .estimation import ObserverSettings
    params = load_parameters(robot_file or None)
    path = settings_file or CONTROLLERS_FILE
    settings = load_controller_config(path)
    return params, settings, ObserverSettings.from_config(settings, str(path))
