"""`ros2 param`: list, get, set, describe, dump, through the rcl_interfaces parameter services
every rclpy node offers (rclpy's AsyncParameterClient), with ros2cli's arguments and output."""
from __future__ import annotations

import re
import sys

from .base import TIMEOUT, CliError, Session, add_spin_time

DESCRIPTION = 'Various param related sub-commands'
NODE_TIMEOUT = 1.0            # ros2cli's --timeout: s to wait for the node to appear

TYPE_NAMES = ('not set', 'boolean', 'integer', 'double', 'string', 'byte array',
              'boolean array', 'integer array', 'double array', 'string array')  # by type id
GET_LABELS = (None, 'Boolean value is:', 'Integer value is:', 'Double value is:',
              'String value is:', 'Byte values are:', 'Boolean values are:',
              'Integer values are:', 'Double values are:', 'String values are:')


def add_verbs(verbs) -> None:
    p = verbs.add_parser('list', help='Output a list of available parameters',
                         description='Output a list of available parameters.')
    p.add_argument('node_name', nargs='?', help='Name of the ROS node')
    p.add_argument('--filter', help='Only parameters matching the regex expression will be '
                   'showed. Supports `re` regex syntax.')
    p.add_argument('--include-hidden-nodes', action='store_true',
                   help='Consider hidden nodes as well')
    p.add_argument('--param-prefixes', nargs='+', default=[],
                   help='Only list parameters with the provided prefixes')
    p.add_argument('--param-type', action='store_true',
                   help='Print parameter types with parameter names')
    _add_common(p, with_node=False)
    p.set_defaults(main=list_parameters)

    p = verbs.add_parser('get', help='Get parameter', description='Get parameter.')
    _add_common(p)
    p.add_argument('parameter_name', help='Name of the parameter')
    p.add_argument('--hide-type', action='store_true', help='Hide the type information')
    p.set_defaults(main=get)

    p = verbs.add_parser('set', help='Set parameter', description='Set parameter.')
    _add_common(p)
    p.add_argument('parameter_name', help='Name of the parameter')
    p.add_argument('value', help='Value of the parameter (YAML: 0.5, true, [1, 2], text)')
    p.set_defaults(main=set_parameter)

    p = verbs.add_parser('describe', help='Show descriptive information about declared '
                         'parameters', description='Show descriptive information about '
                         'declared parameters.')
    _add_common(p)
    p.add_argument('parameter_names', nargs='+', help='Names of the parameters')
    p.set_defaults(main=describe)

    p = verbs.add_parser('dump', help='Show all of the parameters of a node in a YAML file '
                         'format', description='Show all of the parameters of a node in a '
                         'YAML file format (the ros__parameters layout of a parameter file).')
    _add_common(p)
    p.set_defaults(main=dump)


def _add_common(p, with_node: bool = True) -> None:
    if with_node:
        p.add_argument('node_name', help='Name of the ROS node')
        p.add_argument('--include-hidden-nodes', action='store_true',
                       help='Consider hidden nodes as well')
    p.add_argument('--timeout', metavar='N', type=float, default=NODE_TIMEOUT,
                   help='Wait for N seconds until node becomes available '
                   '(default %(default)s sec)')
    add_spin_time(p)


class _Parameters:
    """The parameter services of one remote node, on ``session``."""

    def __init__(self, session, node_name: str):
        from rclpy.parameter_client import AsyncParameterClient
        self.session, self.name = session, node_name
        self.client = AsyncParameterClient(session.node, node_name)
        if not self.client.wait_for_services(timeout_sec=TIMEOUT):
            raise CliError('Wait for service timed out waiting for parameter services for '
                           f'node {node_name}')

    def call(self, future, service: str):
        return self.session.result(future, TIMEOUT, f"{service} of node '{self.name}'")

    def names(self, prefixes=()) -> list[str]:
        response = self.call(self.client.list_parameters(prefixes=list(prefixes)),
                             'list_parameters')
        return sorted(response.result.names)

    def values(self, names: list[str]) -> list:
        return list(self.call(self.client.get_parameters(names), 'get_parameters').values)

    def descriptors(self, names: list[str]) -> list:
        return list(self.call(self.client.describe_parameters(names),
                              'describe_parameters').descriptors)


def _node(session, args) -> str:
    return session.find_node(args.node_name, max(args.spin_time, args.timeout),
                             args.include_hidden_nodes)


def list_parameters(args):
    """Every node is asked at once, so a node that never answers (a process that does not spin)
    costs one TIMEOUT, not one per node."""
    from rclpy.parameter_client import AsyncParameterClient
    pattern = re.compile(args.filter) if args.filter else None
    with Session('param_list') as session:
        if args.node_name:
            nodes = [_node(session, args)]
        else:
            session.discover(max(args.spin_time, args.timeout))
            nodes = session.node_names(args.include_hidden_nodes)
        clients = {n: AsyncParameterClient(session.node, n) for n in nodes}
        session.spin_until(lambda: all(c.services_are_ready() for c in clients.values()),
                           TIMEOUT)
        ready = {n for n, c in clients.items() if c.services_are_ready()}
        names = _ask(session, {n: clients[n].list_parameters(prefixes=args.param_prefixes)
                               for n in ready}, 'list_parameters')
        names = {n: [p for p in sorted(r.result.names) if pattern is None or pattern.match(p)]
                 for n, r in names.items()}
        types = {}
        if args.param_type:
            described = _ask(session, {n: clients[n].describe_parameters(ps)
                                       for n, ps in names.items()}, 'describe_parameters')
            types = {n: {d.name: TYPE_NAMES[d.type] for d in r.descriptors}
                     for n, r in described.items()}
    for name in nodes:
        if name not in names:
            message = ('Wait for service timed out waiting for parameter services for node '
                       f'{name}' if name not in ready else
                       f"Exception while calling service of node '{name}': no answer within "
                       f'{TIMEOUT:g} s')
            if args.node_name:
                return message
            print(message, file=sys.stderr)
            continue
        if not args.node_name and names[name]:
            print(f'{name}:')
        for n in names[name]:
            kind = types.get(name, {}).get(n)
            print(f'  {n} (type: {kind})' if args.param_type else f'  {n}')
    return 0


def _ask(session, futures: dict, service: str) -> dict:
    """{node: response} of the requests that were answered within TIMEOUT."""
    session.spin_until(lambda: all(f.done() for f in futures.values()), TIMEOUT)
    return {n: f.result() for n, f in futures.items() if f.done() and f.result() is not None}


def get(args):
    with Session('param_get') as session:
        values = _Parameters(session, _node(session, args)).values([args.parameter_name])
    if not values:
        return 'Parameter not set'
    value = values[0]
    if value.type == 0:
        print('Parameter not set.')
        return 0
    if not 0 < value.type < len(GET_LABELS):
        return f"Unknown parameter type '{value.type}'"
    shown = _python(value)
    print(shown if args.hide_type else f'{GET_LABELS[value.type]} {shown}')
    return 0


def _python(value):
    from rclpy.parameter import parameter_value_to_python
    return parameter_value_to_python(value)


def set_parameter(args):
    from rcl_interfaces.msg import Parameter
    from rclpy.parameter import get_parameter_value
    with Session('param_set') as session:
        params = _Parameters(session, _node(session, args))
        parameter = Parameter(name=args.parameter_name,
                              value=get_parameter_value(string_value=args.value))
        response = params.call(params.client.set_parameters([parameter]), 'set_parameters')
    result = response.results[0]
    reason = f': {result.reason}' if result.reason else ''
    if not result.successful:
        return f'Setting parameter failed{reason}'
    print(f'Set parameter successful{reason}')
    return 0


def describe(args):
    with Session('param_describe') as session:
        descriptors = _Parameters(session, _node(session, args)).descriptors(
            args.parameter_names)
    if not descriptors:
        return f"Parameter not declared: one of {', '.join(args.parameter_names)}"
    for d in descriptors:
        print('Parameter name:', d.name)
        print('  Type:', TYPE_NAMES[d.type])
        if d.description:
            print('  Description:', d.description)
        print('  Constraints:')
        if d.read_only:
            print('    Read only: true')
        ranges = list(d.floating_point_range) + list(d.integer_range)
        if ranges:
            print('    Min value:', ranges[0].from_value)
            print('    Max value:', ranges[0].to_value)
            if ranges[0].step:
                print('    Step:', ranges[0].step)
        if d.additional_constraints:
            print('    Additional constraints:', d.additional_constraints)
    return 0


def dump(args):
    import yaml
    from rclpy.parameter import PARAMETER_SEPARATOR_STRING
    with Session('param_dump') as session:
        name = _node(session, args)
        params = _Parameters(session, name)
        names = params.names()
        values = params.values(names)
    tree = {}
    for key, value in zip(names, values):
        *groups, leaf = key.split(PARAMETER_SEPARATOR_STRING)
        branch = tree
        for group in groups:
            branch = branch.setdefault(group, {})
        branch[leaf] = _python(value)
    print(yaml.dump({name: {'ros__parameters': tree}}, default_flow_style=False))
    return 0
