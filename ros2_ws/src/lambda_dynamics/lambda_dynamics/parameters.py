"""The robot's parameter set: loading, validation and hashing; and the descriptor of a declared
(node) parameter with the one error every refused parameter raises.

Every physical number comes from one YAML file (default: the package's ``config/robot.yaml``).
Loading checks it against the model of the file (``lambda_dynamics.robot_config``), so an unknown
key, a wrong type or an out-of-range value is refused with a message that names the key path.
"""
from __future__ import annotations

import copy
import hashlib
import json
import pathlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import ConfigError, config_file, read_yaml, validate
from .robot_config import RobotFile

DEFAULT_PATH = config_file('lambda_dynamics', 'robot.yaml')


class ParameterError(ConfigError):
    """A parameter (set, file) the software refuses: a robot parameter set that cannot describe a
    lambda robot, or a node's parameter at start-up; the message names the key."""


@dataclass(frozen=True)
class Param:
    """A declared parameter: name, default (its type is the parameter's type), description,
    optional numeric range [low, high] or allowed string choices; ``runtime``: a value set
    while the node runs applies from then on (the node reads it where it uses it), else the
    parameter is read-only once declared. ROS-free: the libraries list the parameters of what
    they build, the nodes declare them (lambda_common.node)."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: Sequence[str] = ()
    runtime: bool = False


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


WORKSPACE_MARGIN = 0.005    # m a reference keeps the sleds' distance from the stretched arms


class RobotParameters:
    """Validated parameter set. ``data`` is the plain nested dict; attributes are shortcuts."""

    def __init__(self, data: Mapping[str, Any], source: str = 'robot parameters'):
        self.data = copy.deepcopy(dict(data))
        self.source = str(source)
        validate(RobotFile, self.data, self.source, ParameterError)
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

    def outside_travel(self, sled_positions) -> str:
        """Why sled positions (m; (N, 2), or (2,) for one pose) leave the rail's travel: the
        first sled and sample outside it; '' when all lie inside."""
        s = np.atleast_2d(np.asarray(sled_positions, dtype=float))
        lo, hi = self.travel
        outside = ~((s >= lo) & (s <= hi))            # NaN is outside too
        if not outside.any():
            return ''
        i, k = np.argwhere(outside)[0]
        return (f'sled {k + 1} at {s[i, k]:.4f} m (sample {i}) is outside the rail travel '
                f'[{lo}, {hi}] m')

    def outside_workspace(self, sled_positions, margin: float = WORKSPACE_MARGIN) -> str:
        """Why sled positions (m; (N, 2), or (2,) for one pose) leave what the robot reaches:
        the rail's travel (``outside_travel``), or a sled distance at which the loop cannot close
        or that comes within ``margin`` (m) of the arms' stretched, singular poses; '' when all
        are reachable."""
        outside = self.outside_travel(sled_positions)
        if outside:
            return outside
        s = np.atleast_2d(np.asarray(sled_positions, dtype=float))
        d = np.abs(s[:, 1] - s[:, 0])
        a, b = self.joint_position, self.arm2_length
        lo, hi = abs(a - b) + margin, a + b - margin
        bad = ~((d > lo) & (d < hi))
        if not bad.any():
            return ''
        i = int(np.argmax(bad))
        return (f'sled distance {d[i]:.4f} m (sample {i}) is outside the workspace '
                f'({lo:.4g}, {hi:.4g}) m: the arms close their loop only {1e3 * margin:g} mm or '
                'more inside their stretched poses')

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

    def to_json(self) -> str:
        """The parameter set as one JSON text (``data``, its ``hash`` and ``source``), as the
        robot publishes it for its recordings; ``from_json`` reads it back."""
        return json.dumps({'hash': self.hash, 'source': self.source, 'data': self.data},
                          sort_keys=True)

    @classmethod
    def from_json(cls, text: str, source: str) -> RobotParameters:
        """The parameter set of ``to_json``'s text, validated; ParameterError (naming
        ``source``) when it is no such text or its hash does not match its data."""
        try:
            record = json.loads(text)
            data, stated = record['data'], record['hash']
        except (ValueError, TypeError, KeyError) as error:
            raise ParameterError(f'{source}: not a robot parameter set ({error!r})') from None
        if not isinstance(data, dict):
            raise ParameterError(f'{source}: not a robot parameter set (data is no mapping)')
        recorded = _canonical_hash(data)
        if recorded != stated:
            raise ParameterError(f'{source}: parameter hash {stated} does not match its data '
                                 f'({recorded})')
        return cls(_migrated(data), source)

    def with_overrides(self, overrides: Mapping[str, Any]) -> RobotParameters:
        """A new parameter set with dotted keys replaced, e.g. {'arm1.tip_mass': 0.12}."""
        data = copy.deepcopy(self.data)
        for dotted, value in overrides.items():
            node, leaf = _parent(data, dotted)
            node[leaf] = value
        suffix = ' (with overrides)'
        return RobotParameters(data, self.source.removesuffix(suffix) + suffix)

    @property
    def hash(self) -> str:
        """SHA-256 (first 16 hex digits) of the canonical JSON of the whole parameter set."""
        return _canonical_hash(self.data)


def _canonical_hash(data: dict) -> str:
    text = json.dumps(data, sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _migrated(data: dict) -> dict:
    """A recorded parameter set in today's layout: sets recorded before ``exact_plant.step``
    existed ran the exact plant at ``simulation.step``."""
    exact = data.get('exact_plant')
    if isinstance(exact, dict) and 'step' not in exact and \
            isinstance(data.get('simulation'), dict) and 'step' in data['simulation']:
        data = {**data, 'exact_plant': {**exact, 'step': data['simulation']['step']}}
    return data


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
        data = read_yaml(path)
    except ConfigError as error:
        raise ParameterError(str(error)) from None
    params = RobotParameters(data, path)
    return params.with_overrides(overrides) if overrides else params


def default_parameters() -> RobotParameters:
    return load_parameters(DEFAULT_PATH)
