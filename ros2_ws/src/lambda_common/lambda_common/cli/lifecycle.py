"""`ros2 lifecycle`: nodes, get, set, list, through the lifecycle_msgs services of managed
nodes (the project's lambda_common.lifecycle.LifecycleClient), with ros2cli's output."""
from __future__ import annotations

import sys

from .base import TIMEOUT, CliError, Session, absolute, add_spin_time

DESCRIPTION = 'Various lifecycle related sub-commands'


def add_verbs(verbs) -> None:
    p = verbs.add_parser('nodes', help='Output a list of nodes with lifecycle',
                         description='Output a list of nodes with lifecycle.')
    p.add_argument('-a', '--all', action='store_true', help='Display all nodes even hidden ones')
    p.add_argument('-c', '--count-nodes', action='store_true',
                   help='Only display the number of nodes discovered')
    add_spin_time(p)
    p.set_defaults(main=nodes)

    p = verbs.add_parser('get', help='Get lifecycle state for one or more nodes',
                         description='Get lifecycle state for one or more nodes.')
    p.add_argument('node_name', nargs='?', help='Name of the ROS node. If no name is '
                   'provided, then get the state for all nodes.')
    p.add_argument('--include-hidden-nodes', action='store_true',
                   help='Consider hidden nodes as well')
    add_spin_time(p)
    p.set_defaults(main=get)

    p = verbs.add_parser('set', help='Trigger lifecycle state transition',
                         description='Trigger lifecycle state transition.')
    p.add_argument('node_name', help='Name of the ROS node')
    p.add_argument('transition', help='The lifecycle transition (label or id, e.g. configure, '
                   'activate, deactivate, cleanup, shutdown)')
    p.add_argument('--include-hidden-nodes', action='store_true',
                   help='Consider hidden nodes as well')
    add_spin_time(p)
    p.set_defaults(main=set_state)

    p = verbs.add_parser('list', help='Output a list of available transitions',
                         description='Output a list of available transitions.')
    p.add_argument('node_name', help='Name of the ROS node')
    p.add_argument('--include-hidden-nodes', action='store_true',
                   help='Consider hidden nodes as well')
    p.add_argument('-a', '--all', action='store_true', help='Display all existing transitions')
    add_spin_time(p)
    p.set_defaults(main=list_transitions)


def _managed(session, include_hidden: bool) -> list[str]:
    """The nodes that offer lifecycle_msgs' GetState at <node>/get_state."""
    services = dict(session.node.get_service_names_and_types())
    return [n for n in session.node_names(include_hidden)
            if 'lifecycle_msgs/srv/GetState' in services.get(f'{n}/get_state', [])]


def _find_managed(session, name: str, spin_time: float, include_hidden: bool) -> str:
    full = absolute(name)
    if not session.discover(spin_time, lambda: full in _managed(session, include_hidden)):
        raise CliError('Node not found')
    return full


def _state_ids() -> dict:
    """{state label: id} from lifecycle_msgs/msg/State (PRIMARY_STATE_ACTIVE -> 'active')."""
    from lifecycle_msgs.msg import State
    return {k.split('_', 2)[2].lower(): getattr(State, k) for k in dir(State)
            if k.startswith(('PRIMARY_STATE_', 'TRANSITION_STATE_'))}


def _states(session, names: list[str]) -> dict:
    from lambda_common.lifecycle import LifecycleClient, LifecycleError
    session.spin_in_background()
    client = LifecycleClient(session.node)
    states = {}
    for name in names:
        try:
            states[name] = client.state(name.lstrip('/'), TIMEOUT)
        except LifecycleError as error:
            states[name] = error
    return states


def nodes(args):
    with Session('lifecycle_nodes') as session:
        session.discover(args.spin_time)
        names = _managed(session, args.all)
    if args.count_nodes:
        print(len(names))
    else:
        for name in names:
            print(name)
    return 0


def get(args):
    with Session('lifecycle_get') as session:
        if args.node_name:
            names = [_find_managed(session, args.node_name, args.spin_time,
                                   args.include_hidden_nodes)]
        else:
            session.discover(args.spin_time)
            names = _managed(session, args.include_hidden_nodes)
        states = _states(session, names)
    ids = _state_ids()
    failed = False
    for name, state in sorted(states.items()):
        if isinstance(state, Exception):
            print(f"Exception while calling service of node '{name}': {state}", file=sys.stderr)
            failed = True
            continue
        prefix = '' if args.node_name else f'{name}: '
        print(f'{prefix}{state} [{ids.get(state, 0)}]')
    return 1 if failed else 0


def _transitions(session, full: str, service: str = 'get_available_transitions') -> list:
    """The node's TransitionDescriptions (lifecycle_msgs GetAvailableTransitions)."""
    from lifecycle_msgs.srv import GetAvailableTransitions
    client = session.node.create_client(GetAvailableTransitions, f'{full}/{service}')
    if not client.wait_for_service(timeout_sec=TIMEOUT):
        raise CliError(f"Exception while calling service of node '{full}': {service} is not "
                       'available')
    response = session.result(client.call_async(GetAvailableTransitions.Request()), TIMEOUT,
                              f"{service} of node '{full}'")
    return list(response.available_transitions)


def list_transitions(args):
    with Session('lifecycle_list') as session:
        full = _find_managed(session, args.node_name, args.spin_time, args.include_hidden_nodes)
        transitions = _transitions(session, full, 'get_transition_graph' if args.all
                                   else 'get_available_transitions')
    for t in transitions:
        print(f'- {t.transition.label} [{t.transition.id}]\n\tStart: {t.start_state.label}\n'
              f'\tGoal: {t.goal_state.label}')
    return 0


def set_state(args):
    from lambda_common.lifecycle import LifecycleClient, LifecycleError
    with Session('lifecycle_set') as session:
        full = _find_managed(session, args.node_name, args.spin_time, args.include_hidden_nodes)
        available = [t.transition for t in _transitions(session, full)]
        chosen = next((t for t in available if args.transition in (t.label, str(t.id))), None)
        if chosen is None:
            return 'Unknown transition requested, available ones are:' + ''.join(
                f'\n- {t.label} [{t.id}]' for t in available)
        session.spin_in_background()
        try:
            done = LifecycleClient(session.node).change(full.lstrip('/'), chosen.label)
        except LifecycleError as error:
            return f"Exception while calling service of node '{args.node_name}': {error}"
    if not done:
        return 'Transitioning failed'
    print('Transitioning successful')
    return 0
