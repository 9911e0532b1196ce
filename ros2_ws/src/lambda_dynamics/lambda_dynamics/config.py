"""The packages' configuration files: one loader, one validator, one error (ROS-free).

Each package keeps its YAML files in ``<package>/config/``, installed to
``share/<package>/config/``. ``config_file`` finds one (the installed copy when
ament_index_python is importable and the package is indexed, else the source tree's),
``read_yaml`` reads a file into a mapping and ``validate`` checks a mapping against a pydantic
model of the file's structure. Every refusal is a ``ConfigError`` naming the file and the key
path, e.g. ``robot.yaml: control.late_stop.window: ...``.
"""
from __future__ import annotations

import importlib.util
import pathlib
from collections.abc import Mapping
from typing import Annotated, Any, TypeVar

import pydantic
import yaml
from pydantic import ConfigDict, Field, Strict

__all__ = ['ConfigError', 'Finite', 'Model', 'NonNegative', 'Positive', 'StrictInt',
           'config_file', 'invalid', 'load', 'one_of', 'read_yaml', 'validate']


class ConfigError(ValueError):
    """A configuration (file or mapping) the software refuses; the message names the file and
    the key path."""


class Model(pydantic.BaseModel):
    """Base of the file models: strict types (no str -> number, no float -> int, no number ->
    bool), no unknown keys, no inf or NaN."""

    model_config = ConfigDict(strict=True, extra='forbid', allow_inf_nan=False, frozen=True)


# field types: finite numbers (an int is a number), integers (not bool), ranges
Finite = Annotated[float, Strict(), Field(allow_inf_nan=False)]
StrictInt = Annotated[int, Strict()]
Positive = Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Strict(), Field(ge=0, allow_inf_nan=False)]


class _Invalid(ValueError):
    """Raised by a model's validator: ``key`` is relative to the model that raises it."""

    def __init__(self, key: str, why: str):
        super().__init__(why)
        self.key, self.why = key, why


def invalid(key: str, why: str) -> ValueError:
    """The error a model's cross-check raises for ``key`` (dotted, relative to the model)."""
    return _Invalid(key, why)


def one_of(value, known, key: str = ''):
    """``value`` if it is among ``known`` (names), else the model error that lists them."""
    if value not in known:
        raise invalid(key, f"one of {', '.join(known)}, got {value!r}")
    return value


def _source_dir(package: str) -> pathlib.Path:
    spec = importlib.util.find_spec(package)
    if spec is None or spec.origin is None:
        raise ConfigError(f'{package}: package not found')
    return pathlib.Path(spec.origin).resolve().parent.parent / 'config'


def _share_dir(package: str) -> pathlib.Path | None:
    try:
        from ament_index_python.packages import get_package_share_directory
    except ImportError:
        return None
    try:
        return pathlib.Path(get_package_share_directory(package)) / 'config'
    except (LookupError, ValueError, OSError):     # OSError: no AMENT_PREFIX_PATH (ROS not sourced)
        return None


def config_file(package: str, name: str) -> pathlib.Path:
    """``share/<package>/config/<name>`` if the package is installed (ament index) and the file
    is there, else ``<package source dir>/config/<name>`` (offline use from the source tree)."""
    share = _share_dir(package)
    if share is not None and (share / name).is_file():
        return share / name
    return _source_dir(package) / name


# libyaml's safe loader: the same mappings, 13x faster than PyYAML's own (every parameter set
# and study reads robot.yaml)
_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def read_yaml(path) -> dict:
    """The mapping of a YAML file; ConfigError naming the file if it is missing, malformed or
    not a mapping."""
    path = pathlib.Path(path)
    try:
        data = yaml.load(path.read_text(), Loader=_LOADER)
    except OSError as error:
        raise ConfigError(f'{path}: cannot read the file: {error.strerror or error}') from None
    except yaml.YAMLError as error:
        raise ConfigError(f'{path}: cannot read the file: malformed YAML: {error}') from None
    if not isinstance(data, dict):
        raise ConfigError(f'{path}: expected a mapping at the top level, got '
                          f'{type(data).__name__}')
    return data


M = TypeVar('M', bound=pydantic.BaseModel)


def _dotted(loc) -> str:
    return '.'.join(str(part) for part in loc) or 'top level'


def _message(error: dict, at: str) -> str:
    loc = (tuple(at.split('.')) if at else ()) + tuple(error['loc'])
    kind = error['type']
    cause = (error.get('ctx') or {}).get('error')
    if isinstance(cause, _Invalid):
        loc += tuple(cause.key.split('.')) if cause.key else ()
        return f'{_dotted(loc)}: {cause.why}'
    if kind == 'missing':
        return f'{_dotted(loc)}: missing'
    if kind == 'extra_forbidden':
        return f'{_dotted(loc)}: unknown key'
    why = error['msg'].removeprefix('Value error, ')
    return f"{_dotted(loc)}: {why}, got {error.get('input')!r}"


def validate(model: type[M], data: Mapping[str, Any], source, error=ConfigError, *,
             at: str = '') -> M:
    """``data`` checked against ``model``; ``error`` (ConfigError or a subclass) naming
    ``source`` (the file) and the key path of the first problem (under ``at``, the dotted key
    of ``data`` in its file), with the others counted."""
    try:
        return model.model_validate(data)
    except pydantic.ValidationError as failure:
        errors = failure.errors()
        more = f' (and {len(errors) - 1} more)' if len(errors) > 1 else ''
        raise error(f'{source}: {_message(errors[0], at)}{more}') from None


def load(model: type[M], path, error=ConfigError) -> tuple[dict, M]:
    """(the file's mapping, its validated model)."""
    try:
        data = read_yaml(path)
    except ConfigError as failure:
        raise error(str(failure)) from None
    return data, validate(model, data, path, error)
