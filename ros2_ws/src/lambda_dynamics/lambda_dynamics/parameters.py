"""The robot's parameter set: loading, validation and hashing; and the descriptor of a declared
(node) parameter with the one error every refused parameter raises.

Every physical number comes from one YAML file (default: the package's ``robot.yaml``). Loading
checks every key against the default file's structure, so an unknown key, a wrong type or an
out-of-range value is refused with a message that names the key.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import pathlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import yaml

DEFAULT_PATH = pathlib.Path(__file__).with_name('robot.yaml')


class ParameterError(ValueError):
    """A parameter (set, file) the software refuses: a robot parameter set that cannot describe a
    lambda robot, or a node's parameter at start-up; the message names the key."""


@dataclass(frozen=True)
class Param:
    """A declared parameter: name, default (its type is the parameter's type), description,
    optional numeric range [low, high] or allowed string choices. ROS-free: the libraries list
    the parameters of what they build, the nodes declare them (lambda_common.node)."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: Sequence[str] = ()


ROBOT_PARAMETERS = Param('robot_parameters', '', 'robot parameter file (YAML); empty: the '
                         'default set')


@dataclass(frozen=True)
class ModelConfig:
    """Which shape functions and effects one configuration of the model includes."""

    name: str
    arm1_modes: int
    arm2_modes: int
    damping: bool
    friction: bool


class RobotParameters:
    """Validated parameter set. ``data`` is the plain nested dict; attributes are shortcuts."""

    def __init__(self, data: Mapping[str, Any]):
        self.data = copy.deepcopy(dict(data))
        _validate(self.data)
        d = self.data
        self.travel = tuple(float(v) for v in d['rail']['travel'])
        self.sled_mass = float(d['sleds']['mass'])
        self.force_limit = float(d['sleds']['force_limit'])
        self.home = tuple(float(v) for v in d['sleds']['home'])
        self.friction = dict(d['sleds']['friction'])
        self.arm1_length = float(d['arm1']['length'])
        self.joint_position = float(d['arm1']['joint_position'])
        self.tip_mass = float(d['arm1']['tip_mass'])
        self.arm2_length = float(d['arm2']['length'])
        s = d['section']
        area = s['width'] * s['thickness']
        self.youngs_modulus = float(s['youngs_modulus'])
        self.thickness = float(s['thickness'])
        self.axial_stiffness = s['youngs_modulus'] * area
        self.bending_stiffness = s['youngs_modulus'] * s['width'] * s['thickness'] ** 3 / 12.0
        self.mass_per_length = s['density'] * area
        self.damping_ratio = float(s['damping_ratio'])
        self.n_elements = int(d['fe']['n_elements'])
        self.gravity = tuple(float(v) for v in d['gravity'])
        self.step = float(d['simulation']['step'])
        self.drive = dict(d['sleds']['drive'])
        self.exact = dict(d['exact_plant'])
        self.control_period = float(d['control']['period'])
        self.sensors = copy.deepcopy(d['sensors'])
        self.command_delay_samples = int(d['control']['command_delay_samples'])
        late = d['control']['late_stop']
        #: (share of missed sampling instants, window in periods) that stops the loop
        self.late_stop = (float(late['miss_share']),
                          max(1, round(float(late['window']) / self.control_period)))

    @property
    def control_rate(self) -> float:
        """Samples (and commands) per second, 1 / control_period (Hz)."""
        return 1.0 / self.control_period

    @property
    def feedforward_lead(self) -> float:
        """s from a state's stamp to the middle of the period its command acts over:
        (command_delay_samples + 1/2) periods. Feedforward terms are taken there."""
        return (self.command_delay_samples + 0.5) * self.control_period

    def model_config(self, name: str) -> ModelConfig:
        models = self.data['models']
        if name not in models:
            raise ParameterError(f"models: unknown configuration '{name}' "
                                 f"(known: {', '.join(sorted(models))})")
        return ModelConfig(name=name, **models[name])

    def value(self, dotted: str) -> Any:
        """The value of a dotted key, e.g. 'arm1.tip_mass'; ParameterError if unknown."""
        node, leaf = _parent(self.data, dotted)
        return node[leaf]

    def with_overrides(self, overrides: Mapping[str, Any]) -> RobotParameters:
        """A new parameter set with dotted keys replaced, e.g. {'arm1.tip_mass': 0.12}."""
        data = copy.deepcopy(self.data)
        for dotted, value in overrides.items():
            node, leaf = _parent(data, dotted)
            node[leaf] = value
        return RobotParameters(data)

    @property
    def hash(self) -> str:
        """SHA-256 (first 16 hex digits) of the canonical JSON of the whole parameter set."""
        text = json.dumps(self.data, sort_keys=True, separators=(',', ':'))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _parent(data: dict, dotted: str) -> tuple[dict, str]:
    """(the mapping holding a dotted key's leaf, the leaf's name); ParameterError if unknown."""
    node = data
    *path, leaf = dotted.split('.')
    for key in path:
        if not isinstance(node, dict) or key not in node:
            raise ParameterError(f'{dotted}: unknown parameter')
        node = node[key]
    if not isinstance(node, dict) or leaf not in node:
        raise ParameterError(f'{dotted}: unknown parameter')
    return node, leaf


def load_parameters(path=None, overrides: Mapping[str, Any] | None = None) -> RobotParameters:
    """Load and validate a parameter file (default: the package's robot.yaml)."""
    path = pathlib.Path(path) if path is not None else DEFAULT_PATH
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ParameterError(f'{path}: cannot read parameter file: {error}') from None
    if not isinstance(data, dict):
        raise ParameterError(f'{path}: expected a mapping at the top level')
    params = RobotParameters(data)
    return params.with_overrides(overrides) if overrides else params


def default_parameters() -> RobotParameters:
    return load_parameters(DEFAULT_PATH)


# --- validation -------------------------------------------------------------------------------

def _schema() -> dict:
    return yaml.safe_load(DEFAULT_PATH.read_text())


# lists whose length is the user's choice (one entry per sensor)
VARIABLE_LENGTH_LISTS = ('sensors.strain_gauges.arm', 'sensors.strain_gauges.position')


def _check_structure(data, schema, prefix=''):
    """Same keys and compatible types as the default file; `models` may name any configurations."""
    if not isinstance(data, dict):
        raise ParameterError(f'{prefix.rstrip(".") or "top level"}: expected a mapping')
    for key in data:
        if key not in schema:
            raise ParameterError(f'{prefix}{key}: unknown parameter')
    for key, ref in schema.items():
        name = f'{prefix}{key}'
        if key not in data:
            raise ParameterError(f'{name}: missing')
        if name == 'models':
            if not isinstance(data[key], dict):
                raise ParameterError('models: expected a mapping of configurations')
            for config_name, config in data[key].items():
                _check_structure(config, ref['plant'], f'models.{config_name}.')
        else:
            _check_value(name, data[key], ref)


def _check_value(name, value, ref):
    if isinstance(ref, dict):
        _check_structure(value, ref, name + '.')
    elif isinstance(ref, list):
        if name in VARIABLE_LENGTH_LISTS:
            if not isinstance(value, list):
                raise ParameterError(f'{name}: expected a list of numbers, got {value!r}')
        elif not isinstance(value, list) or len(value) != len(ref):
            raise ParameterError(f'{name}: expected a list of {len(ref)} numbers, got {value!r}')
        for v in value:
            _number(name, v)
    elif isinstance(ref, bool):
        if not isinstance(value, bool):
            raise ParameterError(f'{name}: expected true or false, got {value!r}')
    elif isinstance(ref, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f'{name}: expected an integer, got {value!r}')
    else:
        _number(name, value)


def _number(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(f'{name}: expected a finite number, got {value!r}')


def _validate(d):
    _check_structure(d, _schema())

    def positive(name, value):
        if not value > 0:
            raise ParameterError(f'{name}: must be positive, got {value!r}')

    for name in ('sleds.mass', 'sleds.force_limit', 'arm1.length', 'arm1.joint_position',
                 'arm2.length', 'section.youngs_modulus', 'section.density', 'section.width',
                 'section.thickness', 'fe.n_elements', 'simulation.step', 'control.period'):
        section, key = name.split('.')
        positive(name, d[section][key])
    for name in ('arm1.tip_mass', 'section.damping_ratio', 'sleds.friction.viscous',
                 'sleds.friction.coulomb', 'sleds.drive.time_constant',
                 'sleds.drive.force_resolution'):
        *path, key = name.split('.')
        node = d
        for p in path:
            node = node[p]
        if node[key] < 0:
            raise ParameterError(f'{name}: must not be negative, got {node[key]!r}')
    friction = d['sleds']['friction']
    positive('sleds.friction.smoothing_velocity', friction['smoothing_velocity'])
    positive('sleds.friction.stribeck_velocity', friction['stribeck_velocity'])
    if friction['static'] < friction['coulomb']:
        raise ParameterError('sleds.friction.static: must be at least sleds.friction.coulomb')
    exact = d['exact_plant']
    for key in ('arm1_elements', 'arm2_elements', 'newton_relative_tolerance',
                'newton_absolute_tolerance'):
        positive(f'exact_plant.{key}', exact[key])
    if exact['arm1_elements'] < 2:
        raise ParameterError('exact_plant.arm1_elements: at least 2 (a node at the joint)')
    if not 0.0 <= exact['spectral_radius'] <= 1.0:
        raise ParameterError('exact_plant.spectral_radius: must lie in [0, 1]')
    _validate_sensors(d['sensors'])
    if d['control']['command_delay_samples'] < 1:
        # the command answering sample k is computed after t_k: it cannot act before t_(k+1)
        raise ParameterError('control.command_delay_samples: at least 1 (a command cannot act '
                             'on the period of the sample it answers)')
    late = d['control']['late_stop']
    if not 0.0 < late['miss_share'] <= 1.0:
        raise ParameterError('control.late_stop.miss_share: must lie in (0, 1]')
    if not late['window'] >= d['control']['period']:
        raise ParameterError('control.late_stop.window: at least one control period')
    steps = d['control']['period'] / d['simulation']['step']
    if abs(steps - round(steps)) > 1e-9 * steps:
        raise ParameterError(f"simulation.step: {d['simulation']['step']} s does not divide "
                             f"control.period {d['control']['period']} s")
    lo, hi = d['rail']['travel']
    if not lo < hi:
        raise ParameterError(f'rail.travel: lower end {lo} must be below upper end {hi}')
    if d['arm1']['joint_position'] >= d['arm1']['length']:
        raise ParameterError('arm1.joint_position: must lie inside arm 1 (below arm1.length)')
    for i, s in enumerate(d['sleds']['home']):
        if not lo <= s <= hi:
            raise ParameterError(f'sleds.home: sled {i + 1} at {s} m is outside rail.travel')
    gap = d['sleds']['home'][1] - d['sleds']['home'][0]
    a, b = d['arm1']['joint_position'], d['arm2']['length']
    if not abs(a - b) < abs(gap) < a + b:
        raise ParameterError(
            f'sleds.home: the loop cannot close at the home pose: sled distance {abs(gap)} m is '
            f'not between |arm1.joint_position - arm2.length| = {abs(a - b)} m and their sum '
            f'{a + b} m')
    for name, cfg in d['models'].items():
        for arm in ('arm1_modes', 'arm2_modes'):
            if cfg[arm] < 0:
                raise ParameterError(f'models.{name}.{arm}: must not be negative')
        if cfg['arm1_modes'] + cfg['arm2_modes'] > 3 * d['fe']['n_elements']:
            raise ParameterError(f'models.{name}: more shape functions than FE degrees of freedom')
    for required in ('plant', 'reduced'):
        if required not in d['models']:
            raise ParameterError(f'models.{required}: missing')
    # The stack is about the flexible end-effector arm: the reduced model's elastic coordinate
    # (q_i in R^3 for the controllers) is arm 1's first mode, and a plant coarser than the
    # model of the controllers would make the comparison meaningless.
    plant, reduced = d['models']['plant'], d['models']['reduced']
    if reduced['arm1_modes'] < 1:
        raise ParameterError('models.reduced.arm1_modes: must be at least 1 (the controllers '
                             'need the elastic coordinate of arm 1)')
    for arm in ('arm1_modes', 'arm2_modes'):
        if plant[arm] < reduced[arm]:
            raise ParameterError(f'models.plant.{arm}: must be at least models.reduced.{arm} '
                                 f'({reduced[arm]}), got {plant[arm]}')


def _validate_sensors(sensors):
    gauges = sensors['strain_gauges']
    if len(gauges['arm']) != len(gauges['position']):
        raise ParameterError('sensors.strain_gauges: arm and position need one entry per gauge '
                             f"({len(gauges['arm'])} and {len(gauges['position'])} given)")
    for arm in gauges['arm']:
        if arm not in (1, 2):
            raise ParameterError(f'sensors.strain_gauges.arm: 1 or 2, got {arm!r}')
    for x in gauges['position']:
        if not 0.0 <= x <= 1.0:
            raise ParameterError(f'sensors.strain_gauges.position: a fraction in [0, 1], got {x!r}')
    for name, value in (('encoder_resolution', sensors['encoder_resolution']),
                        ('strain_gauges.noise', gauges['noise']),
                        ('strain_gauges.offset', gauges['offset']),
                        ('accelerometer.noise', sensors['accelerometer']['noise'])):
        if value < 0:
            raise ParameterError(f'sensors.{name}: must not be negative, got {value!r}')
    if not gauges['filter_corner'] > 0:
        raise ParameterError('sensors.strain_gauges.filter_corner: must be positive')
