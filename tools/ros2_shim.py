#!/usr/bin/env python3
"""The project's `ros2` command, for venvs where ros2cli is not available.

`ros2 run` resolves executables the way ros2cli's does (ros2run.api / ros2pkg.api, Jazzy): the
package prefix comes from the ament index on AMENT_PREFIX_PATH, the executable is the file of that
exact name with the executable bit in <prefix>/lib/<package>/. The executable then replaces this
process (exec), so signals reach it directly and its exit code is the command's exit code; it
imports nothing beyond ament_index_python.

The other commands (topic, node, param, lifecycle, action, service, bag) are ros2cli's verbs on
rclpy, in the workspace's lambda_common.cli (imported only for them): with the workspace sourced
(tools/env.sh) they are there, without it `ros2 run` alone is.
"""
import argparse
import os
import shlex
import signal
import sys

RUN_HELP = 'Run a package specific executable'


def _cli():
    """The workspace's verbs (lambda_common.cli), or None when it is not on the path."""
    try:
        import lambda_common.cli as cli
    except ModuleNotFoundError as error:
        if error.name not in ('lambda_common', 'lambda_common.cli'):
            raise
        return None
    return cli


def build_parser(cli=None) -> argparse.ArgumentParser:
    """The parser of `run` and, with ``cli`` (lambda_common.cli), of its commands."""
    note = ('' if cli is not None else ' Only `run` is available: the other commands need the '
            "workspace (source tools/env.sh).")
    parser = argparse.ArgumentParser(
        prog='ros2', description='ros2 is an extensible command-line tool for ROS 2. '
        'This is the project\'s stand-in for ros2cli: only the commands below exist.' + note,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest='command', title='Commands',
                                     metavar='Call `ros2 <command> -h` for more detailed usage.')
    run = commands.add_parser('run', help=RUN_HELP, description=RUN_HELP)
    run.add_argument('--prefix', help='Prefix command, which should go before the executable. '
                     'Command must be wrapped in quotes if it contains spaces (e.g. '
                     "--prefix 'gdb -ex run --args').")
    run.add_argument('package_name', help='Name of the ROS package')
    run.add_argument('executable_name', help='Name of the executable')
    run.add_argument('argv', nargs=argparse.REMAINDER,
                     help='Pass arbitrary arguments to the executable')
    if cli is not None:
        cli.add_commands(commands)
    return parser


def executable_path(package_name: str, executable_name: str) -> str:
    """Return the path of the executable; raise LookupError with ros2cli's message otherwise."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        prefix = get_package_prefix(package_name)
    except (PackageNotFoundError, ValueError):
        raise LookupError(f"Package '{package_name}' not found") from None
    base = os.path.join(prefix, 'lib', package_name)
    matches = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = [d for d in dirnames if not d.startswith('.')]
        matches += [os.path.join(dirpath, f) for f in filenames
                    if f == executable_name and os.access(os.path.join(dirpath, f), os.X_OK)]
    if not matches:
        raise LookupError(f"No executable found (package '{package_name}' has no executable "
                          f"'{executable_name}' in {base})")
    if len(matches) > 1:
        raise LookupError('Multiple executables found:\n' + '\n'.join(f'- {m}' for m in matches))
    return matches[0]


def run_executable(package_name: str, executable_name: str, argv, prefix=None) -> int:
    """Replace this process with the executable (returns only when it cannot: exit code 1)."""
    try:
        path = executable_path(package_name, executable_name)
    except LookupError as error:
        print(error, file=sys.stderr)
        return 1
    cmd = [path] + list(argv)
    if prefix is not None:
        cmd = shlex.split(prefix) + cmd
    sys.stdout.flush()
    if _signalled:          # Ctrl-C before the executable started: it never runs
        return 0
    try:
        os.execvp(cmd[0], cmd)
    except OSError as error:
        print(f'[ros2run]: cannot execute {cmd[0]}: {error}', file=sys.stderr)
        return 1


_signalled = []


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['run']:
        # a signal before the exec is noted, not raised (a KeyboardInterrupt traceback from
        # the command): the executable then never starts; after it, the executable's own
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda signum, _frame: _signalled.append(signum))
    cli = None if argv[:1] == ['run'] else _cli()      # `ros2 run` imports nothing more
    parser = build_parser(cli)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    if args.command == 'run':
        return run_executable(args.package_name, args.executable_name, args.argv, args.prefix)
    return cli.main(args, run_executable)


if __name__ == '__main__':
    sys.exit(main())
