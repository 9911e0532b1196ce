"""Experiment files: the processes and nodes of a run, its goals and what it records; the
schema the experiment runner validates them with, and the built-in deployments, which are such
files (``config/experiment_<deployment>.yaml``). ROS-free.

An experiment file names its nodes (one process each: package, executable, parameters, remaps,
environment, managed or not), the goals sent to the trajectory node and the topics recorded.
Values of the form ``$(var NAME)`` (ROS 2 launch's syntax) take the run's ``VARIABLES``: the
file's ``arguments`` with the command line's overrides. The recorder's output, run description
and topics are the runner's (``processes``). Every deployment runs the same robot behind the
same topics; they differ in where the control loop runs.
"""
from __future__ import annotations

import pathlib
import re
import shlex
from dataclasses import dataclass
from functools import cache
from typing import Annotated, Any

import yaml
from pydantic import Field, field_validator, model_validator

from lambda_dynamics.config import (
    ConfigError,
    Model,
    Positive,
    config_file,
    invalid,
    read_yaml,
    validate,
)

PACKAGE = 'lambda_bringup'
DEPLOYMENTS = ('loop', 'separate', 'composed')       # the built-in experiment files
DEFAULT_DEPLOYMENT = 'loop'
RECORDER = ('lambda_recording', 'record')            # the node whose recording is analysed
IN_PROCESS_LOOP = ('lambda_control_loop', 'control_loop')   # the controller in the robot's thread
#: the names ``$(var NAME)`` takes: the run's arguments
VARIABLES = ('controller', 'estimator', 'lockstep', 'live')
_VARIABLE = re.compile(r'\$\(var ([^)]*)\)')

IDENTIFIER = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')     # a ROS node's or a variable's name
Name = Annotated[str, Field(pattern=f'^{IDENTIFIER.pattern}$')]
ProcessName = Annotated[str, Field(pattern=r'^[A-Za-z_][A-Za-z0-9_+]*$')]
Topic = Annotated[str, Field(pattern=r'^/[A-Za-z0-9_/]+$')]


def builtin_file(deployment: str) -> pathlib.Path:
    """The experiment file of a built-in deployment (installed, else the source tree's)."""
    return config_file(PACKAGE, f'experiment_{deployment}.yaml')


class Arguments(Model):
    """The run's settings that the command line overrides (--controller, --estimator,
    --lockstep, --live, --repeat, --timeout)."""

    controller: str = 'r-nlc'      # a law of lambda_control.control_laws (the runner checks)
    estimator: str = 'ekf'         # ekf or oracle (the runner checks)
    lockstep: bool = False         # simulated time, lockstep (each node's lockstep_parameters)
    live: bool = False             # the Foxglove live view (a node enabled by $(var live))
    repeat: Annotated[int, Field(ge=1)] = 1     # the goals sent this many times
    timeout: Positive = 300.0      # s to wait for a goal's result


class Goal(Model):
    """One FollowPath goal: the path and its overrides (SI units, the path's own names; the
    tolerances in mm, 0: the path's default, negative: not checked)."""

    path: str
    parameters: dict[str, Annotated[float, Field(allow_inf_nan=False)]] = {}
    path_tolerance_mm: Annotated[float, Field(allow_inf_nan=False)] = 0.0
    goal_tolerance_mm: Annotated[float, Field(allow_inf_nan=False)] = 0.0

    def action_goal(self) -> dict:
        """The FollowPath goal's fields."""
        return {'path_name': self.path, 'parameter_names': list(self.parameters),
                'parameter_values': [float(v) for v in self.parameters.values()],
                'path_tolerance_mm': float(self.path_tolerance_mm),
                'goal_tolerance_mm': float(self.goal_tolerance_mm)}


class NodeEntry(Model):
    """One process: ``ros2 run package executable``. A process of one node is named by its key
    (``-r __node:=KEY``); one that holds several (a composed process) lists them in ``nodes``,
    and its parameters are then per node ({node: {parameter: value}})."""

    package: str
    executable: str
    nodes: list[Name] = []         # several nodes in this process (empty: the key's one node)
    managed: bool = False          # lifecycle nodes: the runner configures and activates them
    enabled: bool | str = True     # false (or $(var live) false): not started
    parameters: dict[str, Any] = {}
    lockstep_parameters: dict[str, Any] = {}     # on top of parameters in a lockstep run
    remaps: dict[str, str] = {}    # -r FROM:=TO
    environment: dict[str, str] = {}     # added to the process's environment

    @field_validator('enabled')
    @classmethod
    def _bool_or_variable(cls, value):
        if isinstance(value, str) and not _VARIABLE.fullmatch(value):
            raise invalid('', f'true, false or $(var NAME), got {value!r}')
        return value

    @field_validator('environment')
    @classmethod
    def _variable_names(cls, value):
        for name in value:
            if not IDENTIFIER.fullmatch(name):
                raise invalid(name, 'not an environment variable name')
        return value

    @model_validator(mode='after')
    def _per_node_parameters(self):
        if self.nodes:
            for field in ('parameters', 'lockstep_parameters'):
                for node, section in getattr(self, field).items():
                    if node not in self.nodes:
                        raise invalid(f'{field}.{node}', 'not one of the nodes of this process '
                                      f"({', '.join(self.nodes)})")
                    if not isinstance(section, dict):
                        raise invalid(f'{field}.{node}', 'expected a mapping of parameters, '
                                      f'got {section!r}')
        return self


class ExperimentFile(Model):
    """An experiment: its nodes (in start order; the managed ones activated in that order, the
    robot before its controller), its goals, the topics recorded."""

    deployment: str = ''           # the run's label in its report (empty: the file's stem)
    parameter_file: str = ''       # ROS parameter file of every node; relative to this file;
    #                                empty: the package's lambda.yaml
    arguments: Arguments = Arguments()
    goals: Annotated[list[Goal], Field(min_length=1)]
    nodes: Annotated[dict[ProcessName, NodeEntry], Field(min_length=1)]
    recorded_topics: list[Topic] = []   # empty: the recorder's own list (the stack's topics)

    @model_validator(mode='after')
    def _checks(self):
        recorders = [k for k, e in self.nodes.items() if (e.package, e.executable) == RECORDER]
        if len(recorders) != 1:
            raise invalid('nodes', f'expected one node running {" ".join(RECORDER)} (the '
                          f'recording the run is analysed from), got {len(recorders)}')
        for key, entry in self.nodes.items():
            if not entry.nodes and not IDENTIFIER.fullmatch(key):
                raise invalid(f'nodes.{key}', 'a process of one node is named by its key, '
                              "which must be a node name (or list the process's nodes)")
            for at, value in _values(entry.model_dump(include={
                    'enabled', 'parameters', 'lockstep_parameters', 'remaps', 'environment'})):
                for name in _VARIABLE.findall(value):
                    if name not in VARIABLES:
                        raise invalid(f'nodes.{key}.{at}', f"unknown variable '{name}' "
                                      f"(known: {', '.join(VARIABLES)})")
        return self

    @property
    def recorder(self) -> str:
        """The key (node name) of the recorder."""
        return next(k for k, e in self.nodes.items() if (e.package, e.executable) == RECORDER)


def _values(data, at: str = ''):
    """(dotted key, string) of every string in a nested mapping or list."""
    if isinstance(data, dict):
        for key, value in data.items():
            yield from _values(value, f'{at}.{key}' if at else str(key))
    elif isinstance(data, list):
        for i, value in enumerate(data):
            yield from _values(value, f'{at}.{i}')
    elif isinstance(data, str):
        yield at, data


def load_experiment(path) -> ExperimentFile:
    """The experiment file at ``path``, validated, its parameter file made absolute;
    ConfigError naming the file and the key."""
    path = pathlib.Path(path)
    return experiment_from(read_yaml(path), path, path.parent)


def experiment_from(data: dict, source, folder: pathlib.Path | None = None) -> ExperimentFile:
    """``data`` (an experiment file's mapping) validated against the schema; ``source`` names
    it in errors, ``folder`` is where a relative parameter file is (None: it must be absolute,
    as a recorded experiment's is)."""
    experiment = validate(ExperimentFile, data, source)
    updates = {}
    if not experiment.deployment:
        updates['deployment'] = pathlib.Path(str(source)).stem
    if experiment.parameter_file and folder is not None:
        updates['parameter_file'] = str((folder / experiment.parameter_file).resolve())
    return experiment.model_copy(update=updates)


@dataclass(frozen=True)
class Process:
    """A node process as ``ros2 run`` starts it: name (its key), package, executable, the
    ``--ros-args`` arguments, the environment added, the managed nodes it holds."""

    name: str
    package: str
    executable: str
    ros_args: tuple[str, ...]
    environment: dict
    managed: tuple[str, ...]

    def command_line(self) -> str:
        """The equivalent shell line: ``VAR=value ros2 run PKG EXE --ros-args ...``."""
        return shlex.join([*(f'{k}={v}' for k, v in self.environment.items()), 'ros2', 'run',
                           self.package, self.executable, '--ros-args', *self.ros_args])


def processes(experiment: ExperimentFile, parameter_file: pathlib.Path, record: pathlib.Path,
              description: pathlib.Path) -> list[Process]:
    """The enabled processes of ``experiment`` in start order, its arguments substituted
    (VARIABLES), ``parameter_file`` given to each, the recorder writing ``record`` with the run
    description ``description`` (a JSON file) and the experiment's recorded topics."""
    variables = experiment.arguments.model_dump(include=set(VARIABLES))
    lockstep = variables['lockstep']
    out = []
    for key, entry in experiment.nodes.items():
        entry = NodeEntry.model_validate(substitute(entry.model_dump(), variables))
        if entry.enabled is not True:
            continue
        args = ['--params-file', str(parameter_file)]
        if not entry.nodes:
            args += ['-r', f'__node:={key}']
        args += [a for k, v in entry.remaps.items() for a in ('-r', f'{k}:={v}')]
        # {node ('' for the process's one node): {parameter: value}}, lockstep's on top
        parameters = {}
        for section in (entry.parameters, entry.lockstep_parameters if lockstep else {}):
            for node, values in (section.items() if entry.nodes else [('', section)]):
                parameters.setdefault(node, {}).update(values)
        if (entry.package, entry.executable) == RECORDER:
            parameters.setdefault('', {}).update(
                {'output': str(record), 'run_description': str(description)},
                **({'topics': list(experiment.recorded_topics)}
                   if experiment.recorded_topics else {}))
        args += [a for node, values in parameters.items() for k, v in values.items()
                 for a in ('-p', f"{f'{node}:' if node else ''}{k}:={parameter_text(v)}")]
        out.append(Process(key, entry.package, entry.executable, tuple(args),
                           dict(entry.environment),
                           tuple(entry.nodes or [key]) if entry.managed else ()))
    return out


def substitute(data, variables: dict):
    """``data`` with every ``$(var NAME)``: a value that is one whole takes the variable's value
    (its type too), one inside a longer string its text."""
    if isinstance(data, dict):
        return {k: substitute(v, variables) for k, v in data.items()}
    if isinstance(data, list):
        return [substitute(v, variables) for v in data]
    if isinstance(data, str):
        whole = _VARIABLE.fullmatch(data)
        if whole:
            return variables[whole.group(1)]
        return _VARIABLE.sub(lambda m: parameter_text(variables[m.group(1)]), data)
    return data


def parameter_text(value) -> str:
    """A parameter value as ``-p name:=TEXT`` takes it (YAML: true, 2.0, [a, b], '1.0')."""
    text = yaml.safe_dump(value, default_flow_style=True, sort_keys=False,
                          width=float('inf')).strip()
    return text.removesuffix('...').strip()


@cache
def _builtin(deployment: str) -> ExperimentFile:
    return load_experiment(builtin_file(deployment))


def builtin(deployment: str) -> ExperimentFile:
    """The built-in experiment of ``deployment``; ConfigError for an unknown name."""
    if deployment not in DEPLOYMENTS:
        raise ConfigError(f"unknown deployment '{deployment}' (known: {', '.join(DEPLOYMENTS)})")
    return _builtin(deployment)


#: process name -> (package, executable) of ``ros2 run``, over the built-in deployments
EXECUTABLES = {key: (entry.package, entry.executable)
               for deployment in DEPLOYMENTS for key, entry in builtin(deployment).nodes.items()}
