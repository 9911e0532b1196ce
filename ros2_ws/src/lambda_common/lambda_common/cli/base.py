"""What every `ros2` verb on rclpy shares: one short-lived node, discovery of the graph, name
and error handling.

There is no ros2 daemon here, so each verb discovers the graph itself, as ros2cli does without
its daemon: it waits at least ``--spin-time`` s and then until the graph has been unchanged for
QUIET s, DISCOVERY_LIMIT s at the most; a verb that names a node, topic, service or action goes
on as soon as that one is there (an info verb then until the graph is QUIET again: the rest of
its endpoints) and reports it missing only after DISCOVERY_LIMIT s. The default spin time is
3 s, not ros2cli's 0.5 s: a new participant learns of the others within one announcement
period of theirs (Fast DDS: 3 s), and on a loaded machine nodes showed up to 3 s after the
verb's start, seconds apart.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import NamedTuple

SPIN_TIME = 3.0          # s: the default --spin-time (ros2cli's: 0.5, with a daemon behind it)
QUIET = 1.0              # s without a change in the graph before it counts as discovered
DISCOVERY_LIMIT = 10.0   # s at most for discovery
TIMEOUT = 10.0           # s a verb waits for a service or action server it calls, by default
TEARDOWN_LIMIT = 5.0     # s the middleware's teardown may take before the verb exits without it

_teardown_hung = threading.Event()


def teardown_hung() -> bool:
    """Whether a session's teardown did not end within TEARDOWN_LIMIT (the process must then
    end without the interpreter's own teardown: ``os._exit``)."""
    return _teardown_hung.is_set()


class CliError(RuntimeError):
    """A verb cannot do what it was asked; the message goes to stderr, exit code 1."""


class Exec(NamedTuple):
    """What a verb that delegates returns: run this executable in place of the `ros2` process
    (as `ros2 run package executable argv` does)."""

    package: str
    executable: str
    argv: list


def add_spin_time(parser) -> None:
    parser.add_argument('--spin-time', type=float, default=SPIN_TIME,
                        help='Spin time in seconds to wait for discovery (the stand-in waits '
                        'on while the graph still changes, %(default)s s at least)')


def absolute(name: str) -> str:
    """'/name' for 'name' (node names are given with or without the leading slash)."""
    return name if name.startswith('/') else '/' + name


def is_hidden(name: str) -> bool:
    """Whether any part of a name starts with '_' (hidden nodes, topics and services)."""
    return any(part.startswith('_') for part in name.split('/'))


def split_node_name(full_name: str) -> tuple[str, str]:
    """(name, namespace) of '/ns/name'."""
    namespace, _, name = absolute(full_name).rpartition('/')
    return name, namespace or '/'


class Session:
    """One hidden node (`_ros2cli_<verb>_<pid>`, hidden as ros2cli's are, so it shows in no
    list) on its own executor, on the domain of the environment; closed with ``close``.

    rclpy's signal handlers are off. Ctrl-C only marks the session interrupted; the mark is
    raised as KeyboardInterrupt between two slices of spinning (``spin_until``, ``discover``),
    never inside rclpy's executor or a callback, so the context stays usable (send_goal cancels
    its goal then, as ros2cli does) and the teardown finds every handle released. A second
    Ctrl-C before the first was raised raises at once. The teardown (``close``) is bounded by
    TEARDOWN_LIMIT: a middleware that hangs in it does not keep the verb from ending.
    """

    def __init__(self, verb: str):
        self._interrupted = False
        self._previous_handler = None
        if threading.current_thread() is threading.main_thread():
            self._previous_handler = signal.signal(signal.SIGINT, self._on_sigint)
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'_ros2cli_{verb}_{os.getpid()}',
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._spinner = None

    def _on_sigint(self, _signum, _frame) -> None:
        if self._interrupted:               # not yet raised: the user insists
            self._interrupted = False
            raise KeyboardInterrupt
        self._interrupted = True

    def raise_if_interrupted(self) -> None:
        """KeyboardInterrupt if Ctrl-C came since the last one was raised."""
        if self._interrupted:
            self._interrupted = False
            raise KeyboardInterrupt

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def spin_until(self, done: Callable[[], bool], timeout: float | None) -> bool:
        """Spin in slices until ``done()`` (True) or ``timeout`` s (None: no limit)."""
        end = None if timeout is None else time.monotonic() + timeout
        while not done():
            self.raise_if_interrupted()
            if end is not None and time.monotonic() >= end:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        self.raise_if_interrupted()
        return True

    def result(self, future, timeout: float | None, what: str):
        """The future's result, spinning until it is there; CliError after ``timeout`` s."""
        if not self.spin_until(future.done, timeout):
            raise CliError(f'{what}: no answer within {timeout:g} s')
        if future.exception() is not None:
            raise CliError(f'{what}: {future.exception()!r}')
        return future.result()

    def spin_in_background(self) -> None:
        """Spin on a thread of its own from now on (for clients that wait by polling, such as
        lambda_common.lifecycle.LifecycleClient)."""
        def spin():
            while not self._stop.is_set():
                self.executor.spin_once(timeout_sec=0.05)
        self._spinner = threading.Thread(target=spin, daemon=True, name='ros2cli_spin')
        self._spinner.start()

    def _graph(self) -> tuple:
        node = self.node
        return (tuple(sorted(node.get_node_names_and_namespaces())),
                tuple(sorted((n, tuple(t)) for n, t in node.get_topic_names_and_types())),
                tuple(sorted((n, tuple(t)) for n, t in node.get_service_names_and_types())))

    def discover(self, spin_time: float = SPIN_TIME,
                 found: Callable[[], bool] | None = None) -> bool:
        """Wait for discovery (see the module docstring); returns ``found()`` (True without
        it). The graph is the middleware's: it fills without spinning. With ``found`` (a verb
        that names what it wants) the wait ends when it is there or at the limit, not when the
        graph has been quiet: on a loaded machine a node's announcement can come after a quiet
        second, and a node that exists was then reported missing."""
        start = time.monotonic()
        limit = max(DISCOVERY_LIMIT, spin_time + QUIET)
        last, changed = self._graph(), start
        while True:
            if found is not None and found():
                return True
            now = time.monotonic()
            settled = found is None and now - start >= spin_time and now - changed >= QUIET
            if settled or now - start >= limit:
                return found() if found is not None else True
            time.sleep(0.05)
            self.raise_if_interrupted()
            graph = self._graph()
            if graph != last:
                last, changed = graph, time.monotonic()

    def settle(self) -> None:
        """Wait until the graph has been unchanged for QUIET s: once a node (or topic, action)
        is there, its other endpoints may still be on their way (an info verb would show a
        part of them)."""
        self.discover(0.0)

    def full_names(self) -> list[str]:
        """Full names of the nodes in the graph (twice when two nodes share one), hidden ones
        included."""
        return [ns.rstrip('/') + '/' + name
                for name, ns in self.node.get_node_names_and_namespaces() if name]

    def node_names(self, include_hidden: bool = False) -> list[str]:
        """Full names of the nodes in the graph, sorted, each once."""
        return sorted({n for n in self.full_names()
                       if include_hidden or not n.rpartition('/')[2].startswith('_')})

    def find_node(self, name: str, spin_time: float, include_hidden: bool = False) -> str:
        """The full name of node ``name`` once discovered; CliError if it is not there."""
        full = absolute(name)
        if not self.discover(spin_time, lambda: full in self.node_names(include_hidden)):
            raise CliError('Node not found')
        return full

    def close(self) -> None:
        """Stop spinning and tear the node and the context down, for TEARDOWN_LIMIT s at most
        (a Fast DDS participant's deletion can deadlock with its receive threads,
        lambda_common.process.end_ros); past it ``teardown_hung()`` is true."""
        from lambda_common import process
        self._stop.set()
        if self._spinner is not None:
            self._spinner.join(timeout=5)

        def teardown():
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            process.end_ros()
        worker = threading.Thread(target=teardown, daemon=True, name='ros2cli_teardown')
        worker.start()
        worker.join(TEARDOWN_LIMIT)
        if worker.is_alive():
            _teardown_hung.set()
            print(f'ros2: the middleware did not shut down within {TEARDOWN_LIMIT:g} s; '
                  'exiting without it', file=sys.stderr)
        if self._previous_handler is not None:
            signal.signal(signal.SIGINT, self._previous_handler)
