"""`ros2 action`: list, info, send_goal, with ros2cli's arguments and output."""
from __future__ import annotations

import sys

from .base import TIMEOUT, CliError, Session, absolute, add_spin_time, split_node_name

DESCRIPTION = 'Various action related sub-commands'
STATUS = {1: 'ACCEPTED', 2: 'EXECUTING', 3: 'CANCELING', 4: 'SUCCEEDED', 5: 'CANCELED',
          6: 'ABORTED'}             # action_msgs/msg/GoalStatus


def add_verbs(verbs) -> None:
    p = verbs.add_parser('list', help='Output a list of action names',
                         description='Output a list of action names.')
    p.add_argument('-t', '--show-types', action='store_true',
                   help='Additionally show the action type')
    p.add_argument('-c', '--count-actions', action='store_true',
                   help='Only display the number of actions discovered')
    add_spin_time(p)
    p.set_defaults(main=list_actions)

    p = verbs.add_parser('info', help='Print information about an action',
                         description='Print information about an action.')
    p.add_argument('action_name', help="Name of the ROS action to get info (e.g. '/fibonacci')")
    p.add_argument('-t', '--show-types', action='store_true',
                   help='Additionally show the action type')
    p.add_argument('-c', '--count', action='store_true',
                   help='Only display the number of action clients and action servers')
    add_spin_time(p)
    p.set_defaults(main=info)

    p = verbs.add_parser('send_goal', help='Send an action goal',
                         description='Send an action goal.')
    p.add_argument('action_name', help="Name of the ROS action (e.g. '/lambda/follow_path')")
    p.add_argument('action_type', help="Type of the ROS action (e.g. "
                   "'lambda_msgs/action/FollowPath')")
    source = p.add_mutually_exclusive_group()
    source.add_argument('goal', nargs='?', default='{}',
                        help="Goal request values in YAML format (e.g. '{path_name: line}')")
    source.add_argument('--stdin', action='store_true', help='Read goal from standard input')
    p.add_argument('-f', '--feedback', action='store_true',
                   help='Echo feedback messages for the goal')
    p.add_argument('--timeout', metavar='N', type=float, default=TIMEOUT,
                   help='s to wait for the action server (default %(default)s; ros2cli '
                   'waits without end)')
    p.set_defaults(main=send_goal)


def _names_and_types(session) -> list:
    from rclpy.action import get_action_names_and_types
    return sorted(get_action_names_and_types(session.node))


def list_actions(args):
    with Session('action_list') as session:
        session.discover(args.spin_time)
        actions = _names_and_types(session)
    if args.count_actions:
        print(len(actions))
        return 0
    for name, types in actions:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _endpoints(session, action: str) -> tuple[list, list]:
    """([(node, types)] of its clients, [(node, types)] of its servers)."""
    from rclpy.action import (
        get_action_client_names_and_types_by_node,
        get_action_server_names_and_types_by_node,
    )
    clients, servers = [], []
    for full in session.full_names():
        name, namespace = split_node_name(full)
        for query, out in ((get_action_client_names_and_types_by_node, clients),
                           (get_action_server_names_and_types_by_node, servers)):
            try:
                entries = query(session.node, name, namespace)
            except RuntimeError:        # rclpy's NodeNameNonExistentError: it left meanwhile
                continue
            out += [(full, types) for n, types in entries if n == action]
    return clients, servers


def info(args):
    action = absolute(args.action_name)
    with Session('action_info') as session:
        # by node, an action is there once all of its services and topics are
        if session.discover(args.spin_time, lambda: bool(_endpoints(session, action)[1])):
            session.settle()
        clients, servers = _endpoints(session, action)
    print(f'Action: {action}')
    for title, entries in (('Action clients', clients), ('Action servers', servers)):
        print(f'{title}: {len(entries)}')
        if not args.count:
            for node, types in entries:
                print(f"    {node} [{', '.join(types)}]" if args.show_types else f'    {node}')
    return 0


def send_goal(args):
    from rclpy.action import ActionClient

    from .messages import message_to_yaml, typed_message
    try:
        action_type, goal = typed_message(
            args.action_type, 'action', 'Goal', sys.stdin.read() if args.stdin else args.goal,
            'The passed action type is invalid', 'Failed to populate message fields')
    except ValueError as error:
        return str(error)
    with Session('send_goal') as session:
        client = ActionClient(session.node, action_type, args.action_name)
        try:
            print('Waiting for an action server to become available...')
            if not session.spin_until(client.server_is_ready, args.timeout):
                return f"No action server for '{args.action_name}' within {args.timeout:g} s"
            print(f'Sending goal:\n     {message_to_yaml(goal)}')
            feedback = (lambda m: print(f'Feedback:\n    {message_to_yaml(m.feedback)}')) \
                if args.feedback else None
            handle = session.result(client.send_goal_async(goal, feedback), TIMEOUT,
                                    'Sending the goal')
            if not handle.accepted:
                return 'Goal was rejected.'
            print(f'Goal accepted with ID: {bytes(handle.goal_id.uuid).hex()}\n')
            try:
                result = session.result(handle.get_result_async(), None, 'The result')
            except KeyboardInterrupt:
                _cancel(session, handle)
                return 130
            except BaseException:           # e.g. stdout closed: the goal must not run on
                _cancel(session, handle, quiet=True)
                raise
            print(f'Result:\n    {message_to_yaml(result.result)}')
            status = STATUS.get(result.status, 'UNKNOWN')
            print(f'Goal finished with status: {status}')
            return 0 if status == 'SUCCEEDED' else 1
        finally:
            client.destroy()


def _cancel(session, handle, quiet: bool = False) -> None:
    """Cancel the goal (Ctrl-C while it runs), as ros2cli does; ``quiet``: without a word."""
    say = (lambda *_, **__: None) if quiet else print
    say('Canceling goal...')
    try:
        response = session.result(handle.cancel_goal_async(), TIMEOUT, 'Canceling the goal')
    except CliError as error:
        say(error, file=sys.stderr)
        return
    if len(response.goals_canceling) != 1:
        say('Failed to cancel goal', file=sys.stderr)
    else:
        say('Goal canceled.')
