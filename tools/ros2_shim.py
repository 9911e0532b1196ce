#!/usr/bin/env python3
"""A minimal `ros2` command with only the `run` verb, for venvs where ros2cli is not available.

Resolves executables the way ros2cli's `ros2 run` does (ros2run.api / ros2pkg.api, Jazzy): the
package prefix comes from the ament index on AMENT_PREFIX_PATH, the executable is the file of that
exact name with the executable bit in <prefix>/lib/<package>/. The executable then replaces this
process (exec), so signals reach it directly and its exit code is the command's exit code.
"""
import argparse
import os
import shlex
import sys

VERBS = {'run': 'Run a package specific executable'}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='ros2', description='ros2 is an extensible command-line tool for ROS 2. '
        'This is the project\'s minimal stand-in for ros2cli: only the verbs below exist.',
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='Commands:\n' + '\n'.join(f'  {verb:<8}{text}' for verb, text in VERBS.items()))
    commands = parser.add_subparsers(dest='command', metavar='Call `ros2 <command> -h` for help')
    run = commands.add_parser('run', help=VERBS['run'], description=VERBS['run'])
    run.add_argument('--prefix', help='Prefix command, which should go before the executable. '
                     'Command must be wrapped in quotes if it contains spaces (e.g. '
                     "--prefix 'gdb -ex run --args').")
    run.add_argument('package_name', help='Name of the ROS package')
    run.add_argument('executable_name', help='Name of the executable')
    run.add_argument('argv', nargs=argparse.REMAINDER,
                     help='Pass arbitrary arguments to the executable')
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


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        path = executable_path(args.package_name, args.executable_name)
    except LookupError as error:
        print(error, file=sys.stderr)
        return 1
    cmd = [path] + args.argv
    if args.prefix is not None:
        cmd = shlex.split(args.prefix) + cmd
    sys.stdout.flush()
    try:
        os.execvp(cmd[0], cmd)
    except OSError as error:
        print(f'[ros2run]: cannot execute {cmd[0]}: {error}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
