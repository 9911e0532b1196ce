"""`ros2 node`: list, info, with ros2cli's arguments and output."""
from __future__ import annotations

import sys

from .base import Session, add_spin_time, is_hidden, split_node_name

DESCRIPTION = 'Various node related sub-commands'


def add_verbs(verbs) -> None:
    p = verbs.add_parser('list', help='Output a list of available nodes',
                         description='Output a list of available nodes.')
    p.add_argument('-a', '--all', action='store_true', help='Display all nodes even hidden ones')
    p.add_argument('-c', '--count-nodes', action='store_true',
                   help='Only display the number of nodes discovered')
    add_spin_time(p)
    p.set_defaults(main=list_nodes)

    p = verbs.add_parser('info', help='Output information about a node',
                         description='Output information about a node.')
    p.add_argument('node_name', help='Node name to request information')
    p.add_argument('--include-hidden', action='store_true',
                   help='Display hidden topics, services, and actions as well')
    add_spin_time(p)
    p.set_defaults(main=info)


def list_nodes(args):
    with Session('node_list') as session:
        session.discover(args.spin_time)
        entries = [n for n in session.full_names()
                   if args.all or not n.rpartition('/')[2].startswith('_')]
    if args.count_nodes:
        print(len(entries))
        return 0
    if len(set(entries)) < len(entries):
        print('WARNING: Be aware that there are nodes in the graph that share an exact name, '
              'which can have unintended side effects.', file=sys.stderr)
    for name in sorted(entries):
        print(name)
    return 0


def info(args):
    from rclpy.action import (
        get_action_client_names_and_types_by_node,
        get_action_server_names_and_types_by_node,
    )
    with Session('node_info') as session:
        full = session.find_node(args.node_name, args.spin_time, args.include_hidden)
        session.settle()
        name, namespace = split_node_name(full)
        node = session.node
        count = session.full_names().count(full)
        if count > 1:
            print(f'There are {count} nodes in the graph with the exact name "{full}". '
                  'You are seeing information about only one of them.', file=sys.stderr)
        sections = (
            ('Subscribers', node.get_subscriber_names_and_types_by_node),
            ('Publishers', node.get_publisher_names_and_types_by_node),
            ('Service Servers', node.get_service_names_and_types_by_node),
            ('Service Clients', node.get_client_names_and_types_by_node),
            ('Action Servers', lambda n, ns: get_action_server_names_and_types_by_node(
                node, n, ns)),
            ('Action Clients', lambda n, ns: get_action_client_names_and_types_by_node(
                node, n, ns)),
        )
        print(full)
        for title, query in sections:
            print(f'  {title}:')
            entries = [f"    {n}: {', '.join(t)}" for n, t in query(name, namespace)
                       if args.include_hidden or not is_hidden(n)]
            print(*entries, sep='\n')
    return 0
