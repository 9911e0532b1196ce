"""The node base class of the stack and its declared parameters: every parameter has a
descriptor (description, range or choices), and a parameter file with an unknown key, a wrong
type or a value out of range is refused at start-up with a message naming the key."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.node import Node


class ParameterError(ValueError):
    """A parameter (file) the node refuses at start-up; the message names the key."""


@dataclass(frozen=True)
class Param:
    """A parameter: name, default (its type is the parameter's type), description, optional
    numeric range [low, high] or allowed string choices."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: Sequence[str] = ()


COMMON_PARAMS = (
    Param('executor', 'events', 'executor: events (rclpy.experimental.EventsExecutor, lowest '
          'overhead), single or multi', choices=('events', 'single', 'multi')),
    Param('cpu_affinity', [-1], 'CPU cores to pin this process to ([-1]: no pinning)'),
    Param('nice', 0, 'process niceness (negative needs privileges)', low=-20, high=19),
    Param('realtime_priority', 0, 'SCHED_FIFO priority of every thread of the process (1-99; '
          '0: the normal scheduler). Needs CAP_SYS_NICE; the kernel keeps 5 % of each second '
          'for other tasks (RT throttling)', low=0, high=99),
    Param('gc_mode', 'freeze', "garbage collector: 'freeze' (freeze start-up objects, disable "
          "automatic collections, collect young generations off the hot path) or 'default'",
          choices=('freeze', 'default')),
)


def declare_all(node, params: Sequence[Param]) -> dict:
    """Declare every parameter with a descriptor; refuse unknown keys, wrong types, values out
    of range or not among the choices, naming the key. Returns {name: value}."""
    known = {p.name for p in params} | {'use_sim_time'}
    overrides = getattr(node, '_parameter_overrides', {}) or {}
    for key in overrides:
        if key not in known:
            raise ParameterError(f"{node.get_name()}: unknown parameter '{key}'")
    values = {}
    for p in params:
        desc = ParameterDescriptor(description=p.description)
        if p.low is not None:
            if isinstance(p.default, int) and not isinstance(p.default, bool):
                desc.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high),
                                                   step=0)]
            else:
                desc.floating_point_range = [FloatingPointRange(
                    from_value=float(p.low), to_value=float(p.high), step=0.0)]
        if p.choices:
            desc.additional_constraints = 'one of: ' + ', '.join(p.choices)
        try:
            value = node.declare_parameter(p.name, p.default, desc).value
        except (InvalidParameterTypeException, InvalidParameterValueException,
                ParameterException, TypeError) as error:
            raise ParameterError(f"{node.get_name()}: parameter '{p.name}': {error}") from None
        if p.choices and value not in p.choices:
            raise ParameterError(f"{node.get_name()}: parameter '{p.name}' must be one of "
                                 f"{', '.join(p.choices)}, got {value!r}")
        values[p.name] = value
    return values


class LambdaNode(Node):
    """Base of every node of the stack.

    Declares ``params`` and the process options (COMMON_PARAMS) with descriptors and refuses a
    bad parameter file (ParameterError, exit code 2 in ``process.run_node``). ``parameters``
    holds the declared values, ``process_options`` the ones ``run_node`` applies to the process.
    ``exit_code`` is the code the process ends with (a node that fails for good sets it and
    stops the process); ``shutdown_hook`` runs before the node is destroyed.
    """

    def __init__(self, name: str, params: Sequence[Param], **kwargs):
        super().__init__(name, **kwargs)
        self.parameters = declare_all(self, tuple(COMMON_PARAMS) + tuple(params))
        self.process_options = self.parameters
        self.exit_code = 0

    def shutdown_hook(self) -> None:
        """Called once by ``run_node`` when the process stops, before ``destroy_node``."""
