"""`ros2 service`: list, call, with ros2cli's arguments and output."""
from __future__ import annotations

import sys
import time

from .base import TIMEOUT, Session, add_spin_time, is_hidden

DESCRIPTION = 'Various service related sub-commands'


def add_verbs(verbs) -> None:
    p = verbs.add_parser('list', help='Output a list of available services',
                         description='Output a list of available services.')
    p.add_argument('-t', '--show-types', action='store_true',
                   help='Additionally show the service type')
    p.add_argument('-c', '--count-services', action='store_true',
                   help='Only display the number of services discovered')
    p.add_argument('--include-hidden-services', action='store_true',
                   help='Consider hidden services as well')
    add_spin_time(p)
    p.set_defaults(main=list_services)

    p = verbs.add_parser('call', help='Call a service', description='Call a service.')
    p.add_argument('service_name', help="Name of the ROS service to call to (e.g. "
                   "'/lambda/reset')")
    p.add_argument('service_type', help="Type of the ROS service (e.g. "
                   "'lambda_msgs/srv/ResetSimulator')")
    source = p.add_mutually_exclusive_group()
    source.add_argument('values', nargs='?', default='{}',
                        help="Values to fill the service request with in YAML format (e.g. "
                        "'{use_home: true}'), otherwise the request has its default values")
    source.add_argument('--stdin', action='store_true', help='Read values from standard input')
    p.add_argument('-r', '--rate', metavar='N', type=float,
                   help='Repeat the call at a specific rate in Hz')
    p.add_argument('--timeout', metavar='N', type=float, default=TIMEOUT,
                   help='s to wait for the service and for each response (default '
                   '%(default)s; ros2cli waits without end)')
    p.set_defaults(main=call)


def list_services(args):
    with Session('service_list') as session:
        session.discover(args.spin_time)
        services = [(n, t) for n, t in session.node.get_service_names_and_types()
                    if args.include_hidden_services or not is_hidden(n)]
    if args.count_services:
        print(len(services))
        return 0
    for name, types in services:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def call(args):
    from .messages import typed_message
    if args.rate is not None and args.rate <= 0:
        return 'rate must be greater than zero'
    try:
        service_type, request = typed_message(
            args.service_type, 'srv', 'Request',
            sys.stdin.read() if args.stdin else args.values,
            'The passed service type is invalid', 'Failed to populate field')
    except ValueError as error:
        return str(error)
    with Session('requester') as session:
        client = session.node.create_client(service_type, args.service_name)
        if not client.service_is_ready():
            print('waiting for service to become available...')
            if not session.spin_until(client.service_is_ready, args.timeout):
                return f"No service '{args.service_name}' within {args.timeout:g} s"
        try:
            while True:
                print(f'requester: making request: {request!r}\n')
                sent = time.monotonic()
                response = session.result(client.call_async(request), args.timeout,
                                          f"The call of '{args.service_name}'")
                print(f'response:\n{response!r}\n')
                if args.rate is None:
                    return 0
                session.spin_until(lambda sent=sent: time.monotonic() >= sent + 1.0 / args.rate,
                                   None)
        except KeyboardInterrupt:
            return 0
