"""The `ros2` verbs beyond `run`, on rclpy, for the stand-in `ros2` command (tools/ros2_shim.py):
ros2cli's command and verb names, arguments and output where it has them
(docs/nodes.md, "Command line").

One module per command; importing them imports neither rclpy nor any message package (that
happens when a verb runs), so building the parser stays cheap. A verb's function takes the
parsed arguments and returns an exit code, an error message (stderr, exit code 1), or an
``Exec`` to run in place of the process.
"""
from __future__ import annotations

import importlib
import os
import sys

COMMANDS = ('action', 'bag', 'lifecycle', 'node', 'param', 'service', 'topic')


def add_commands(commands) -> None:
    """Add every command and its verbs to the `ros2` parser's subparsers ``commands``."""
    import argparse
    for name in COMMANDS:
        module = importlib.import_module(f'{__name__}.{name}')
        parser = commands.add_parser(name, help=module.DESCRIPTION,
                                     description=module.DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
        verbs = parser.add_subparsers(title='Commands', dest='verb',
                                      metavar=f'Call `ros2 {name} <command> -h` for more '
                                      'detailed usage.')
        module.add_verbs(verbs)
        parser.set_defaults(command_parser=parser, main=None)


def main(args, run) -> int:
    """Run the verb ``args`` selected; ``run(package, executable, argv)`` runs an executable
    in place of this process (the `ros2 run` of the shim). A verb whose middleware teardown
    hung ends the process here with its exit code (``os._exit``: the interpreter's exit would
    wait on the same middleware)."""
    from .base import teardown_hung
    code = _run_verb(args, run)
    if teardown_hung():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def _run_verb(args, run) -> int:
    from .base import CliError, Exec
    if args.main is None:                     # a command without a verb: its help
        args.command_parser.print_help()
        return 0
    sys.stdout.reconfigure(line_buffering=True)       # as ros2cli: a pipe sees every line
    try:
        result = args.main(args)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:              # e.g. `ros2 topic echo ... | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (CliError, RuntimeError) as error:      # rclpy's RCLError is a RuntimeError
        result = str(error)
    if isinstance(result, Exec):
        return run(result.package, result.executable, list(result.argv))
    if isinstance(result, str):
        print(result, file=sys.stderr)
        return 1
    return result or 0
