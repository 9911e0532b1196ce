"""End-effector paths with smooth rest-to-rest time laws.

Conventions: positions in m in the rail frame, time in s from the start of the pre-actuation
phase. ``EndEffectorPath.evaluate(t)`` returns y_d, its first and second derivatives, each (2, N).
The time law is the 9th-order polynomial blend sigma(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7
- 315 tau^8 + 70 tau^9, whose derivatives up to the fourth vanish at both ends: the desired output
is C^4, as the inversion needs (a 7th-order law's jump in the fourth derivative shows up in the
feedforward forces).
"""
from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import model_validator

from lambda_dynamics.config import (
    ConfigError,
    Finite,
    Model,
    NonNegative,
    Positive,
    config_file,
    invalid,
    load,
    validate,
)

DEFAULT_PATHS_FILE = config_file('lambda_control', 'paths.yaml')
# phase codes of the samples, as lambda_msgs/ReferenceChunk's PHASE_* constants
PHASE_PRE, PHASE_MOTION, PHASE_POST, PHASE_STOP = 0, 1, 2, 3

_BLEND = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_BLEND_D = [_BLEND.deriv(k) for k in range(5)]
_BLEND_INTEGRAL = _BLEND.integ()
_PATH_KEYS = {'line': {'type', 'length', 'direction_deg', 'duration'},
              'eight': {'type', 'width', 'height', 'duration'}}


class PathError(ConfigError):
    """A path request or path file that cannot be honoured (unknown name, bad parameter)."""


class Tolerances(Model):
    """The tip error a goal allows (m): ``path`` at every instant of the horizon, ``goal`` at
    its end."""

    path: Positive
    goal: Positive


class PathSpec(Model):
    """One path of paths.yaml: its type, exactly that type's parameters, and optionally its own
    tolerances."""

    type: Literal['line', 'eight']
    length: Positive | None = None
    direction_deg: Finite | None = None
    width: Positive | None = None
    height: Positive | None = None
    duration: Positive
    tolerances: Tolerances | None = None

    @model_validator(mode='after')
    def _keys_of_the_type(self):
        given, expected = set(self.model_fields_set) - {'tolerances'}, _PATH_KEYS[self.type]
        if given != expected:
            raise invalid('', f'a {self.type} has the keys {sorted(expected)}, got {sorted(given)}')
        return self


class PathsFile(Model):
    """paths.yaml."""

    pre_actuation: NonNegative
    post_actuation: NonNegative
    bvp_tolerance: Positive
    min_singularity_sin: Finite
    min_output_gain: Finite
    tolerances: Tolerances
    paths: dict[str, PathSpec]


def blend(tau: np.ndarray, order: int = 0) -> np.ndarray:
    """sigma^(order)(tau) with respect to tau, clamped: 0 before tau = 0, 1 after tau = 1."""
    tau = np.asarray(tau, dtype=float)
    inside = (tau > 0) & (tau < 1)
    out = np.where(tau >= 1, 1.0 if order == 0 else 0.0, 0.0)
    return np.where(inside, _BLEND_D[order](np.clip(tau, 0, 1)), out)


def blend_integral(tau: np.ndarray) -> np.ndarray:
    """Integral of sigma from 0 to tau, for tau in [0, 1]."""
    return _BLEND_INTEGRAL(np.clip(np.asarray(tau, dtype=float), 0, 1))


@dataclass(frozen=True)
class EndEffectorPath:
    """A path of the tip: kind ('line' or 'eight'), its parameters and the phase durations."""

    name: str
    kind: str
    params: Mapping[str, float]
    start: tuple[float, float]
    pre_actuation: float
    post_actuation: float
    sample_rate: float
    settings: Mapping[str, float] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.params['duration'])

    @property
    def horizon(self) -> float:
        """Total time: pre-actuation + motion + post-actuation (s)."""
        return self.pre_actuation + self.duration + self.post_actuation

    def sample_times(self) -> np.ndarray:
        n = int(round(self.horizon * self.sample_rate))
        return np.arange(n + 1) / self.sample_rate

    def phase(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return np.where(t < self.pre_actuation, PHASE_PRE,
                        np.where(t <= self.pre_actuation + self.duration, PHASE_MOTION,
                                 PHASE_POST)).astype(np.uint8)

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """y_d, y_d', y_d'' at times t (s): each (2, N)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        T = self.duration
        tau = (t - self.pre_actuation) / T
        s0, s1, s2 = blend(tau), blend(tau, 1) / T, blend(tau, 2) / T**2
        y0 = np.array(self.start)[:, None]
        if self.kind == 'line':
            angle = math.radians(self.params['direction_deg'])
            d = self.params['length'] * np.array([[math.cos(angle)], [math.sin(angle)]])
            return y0 + d * s0, d * s1, d * s2
        # eight: theta = 2 pi sigma; x = W/2 sin(theta), y = H/2 sin(2 theta)
        a, b = self.params['width'] / 2, self.params['height'] / 2
        th, thd, thdd = 2 * np.pi * s0, 2 * np.pi * s1, 2 * np.pi * s2
        y = y0 + np.array([a * np.sin(th), b * np.sin(2 * th)])
        yd = np.array([a * np.cos(th) * thd, 2 * b * np.cos(2 * th) * thd])
        ydd = np.array([a * (np.cos(th) * thdd - np.sin(th) * thd**2),
                        2 * b * (np.cos(2 * th) * thdd - 2 * np.sin(2 * th) * thd**2)])
        return y, yd, ydd

    def describe(self) -> dict:
        """Everything that defines the path (for hashing and for saved trajectories)."""
        return {'name': self.name, 'kind': self.kind, 'params': dict(self.params),
                'start': list(self.start), 'pre_actuation': self.pre_actuation,
                'post_actuation': self.post_actuation, 'sample_rate': self.sample_rate,
                'settings': dict(self.settings)}


def load_path_config(path=None) -> dict:
    """The path file (default: the package's paths.yaml), validated; PathError naming the file
    and the key path."""
    data, _ = load(PathsFile, path if path is not None else DEFAULT_PATHS_FILE, PathError)
    return data


def make_path(name: str, start, overrides: Mapping[str, Any] | None = None,
              config: Mapping[str, Any] | None = None, *,
              sample_rate: float) -> EndEffectorPath:
    """The named path from the path configuration, starting at tip position ``start`` (m),
    sampled at ``sample_rate`` (Hz: the robot's control rate, ``RobotParameters.control_rate``).

    overrides: {parameter: value} replacing that path's parameters (names must exist), or the
    phase settings 'pre_actuation' / 'post_actuation'.
    """
    config = copy.deepcopy(dict(config if config is not None else load_path_config()))
    paths = config['paths']
    if name not in paths:
        raise PathError(f"unknown path '{name}' (known: {', '.join(sorted(paths))})")
    spec = dict(paths[name])
    for key, value in (overrides or {}).items():
        if key in ('pre_actuation', 'post_actuation'):
            config[key] = value
        elif key in spec and key not in ('type', 'tolerances'):
            spec[key] = value
        else:
            raise PathError(f"path '{name}': unknown parameter '{key}'")
    validate(PathsFile, {**config, 'paths': {name: spec}}, f"path '{name}'", PathError)
    if isinstance(sample_rate, bool) or not isinstance(sample_rate, (int, float)) \
            or not sample_rate > 0 or not math.isfinite(sample_rate):
        raise PathError(f'sample_rate must be a positive number, got {sample_rate!r}')
    kind = spec['type']
    params = {k: v for k, v in spec.items() if k not in ('type', 'tolerances')}
    settings = {k: float(config[k]) for k in ('bvp_tolerance', 'min_singularity_sin',
                                              'min_output_gain')}
    return EndEffectorPath(name=name, kind=kind, params={k: float(v) for k, v in params.items()},
                           start=(float(start[0]), float(start[1])),
                           pre_actuation=float(config['pre_actuation']),
                           post_actuation=float(config['post_actuation']),
                           sample_rate=float(sample_rate), settings=settings)


@dataclass(frozen=True)
class GoalTolerances:
    """The tolerances of one goal's tip error |y - y_d| (m; None: not checked), as
    joint_trajectory_controller's path and goal tolerances: ``path`` at every instant of the
    horizon, ``goal`` at its end."""

    path: float | None
    goal: float | None

    @classmethod
    def for_goal(cls, name: str, path_mm: float = 0.0, goal_mm: float = 0.0,
                 config: Mapping[str, Any] | None = None) -> GoalTolerances:
        """The tolerances of a goal on path ``name``: per tolerance (mm, as FollowPath's goal
        fields) 0 takes the path's own (paths.yaml: the path's ``tolerances``, else the file's),
        a negative value checks nothing. PathError for an unknown path or a non-finite value."""
        config = config if config is not None else load_path_config()
        if name not in config['paths']:
            raise PathError(f"unknown path '{name}' (known: {', '.join(sorted(config['paths']))})")
        defaults = config['paths'][name].get('tolerances') or config['tolerances']
        values = []
        for key, mm in (('path', path_mm), ('goal', goal_mm)):
            mm = float(mm)
            if not math.isfinite(mm):
                raise PathError(f'{key}_tolerance_mm must be finite (0: the path\'s default, '
                                f'negative: not checked), got {mm!r}')
            values.append(float(defaults[key]) if mm == 0 else None if mm < 0 else 1e-3 * mm)
        return cls(*values)

    def violated(self, which: str, error: float) -> str:
        """Why a tip error of ``error`` (m) violates the ``which`` ('path' or 'goal')
        tolerance; '' if it does not (or it is not checked)."""
        limit = self.path if which == 'path' else self.goal
        if limit is None or error <= limit:
            return ''
        where = 'during the path' if which == 'path' else 'at the end of the horizon'
        return (f'{which} tolerance violated: tip error {1e3 * error:.1f} mm {where} (tolerance '
                f'{1e3 * limit:.1f} mm)')

    def in_mm(self) -> tuple[float, float]:
        """(path, goal) in mm, NaN where not checked (FollowPath's result fields)."""
        return tuple(math.nan if v is None else 1e3 * v for v in (self.path, self.goal))
