"""Process-level runtime of every node: executor choice, process options (CPU affinity,
niceness, real-time priority, garbage collector), a common main() and a clean end of ROS."""
from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from .node import ManagedNode, ParameterError


def make_executor(kind: str, context=None):
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'multi':
        return MultiThreadedExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def _threads() -> list[int]:
    """Thread ids of this process (Linux): scheduling attributes are per thread, and the
    middleware's threads (Fast DDS receive, timers) exist before the parameters are known."""
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def configure_process(values: dict, logger=None) -> None:
    """Apply cpu_affinity, nice, realtime_priority (to every thread) and gc_mode (call after
    start-up, before spinning). A setting the process may not apply is logged, not fatal."""
    def warn(text):
        if logger:
            logger.warning(text)
    cpus = [c for c in values.get('cpu_affinity', [-1]) if c >= 0]
    nice = values.get('nice', 0)
    priority = values.get('realtime_priority', 0)
    for tid in _threads():
        try:
            if cpus:
                os.sched_setaffinity(tid, cpus)
            if nice:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
            if priority:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except ProcessLookupError:       # the thread ended meanwhile
            continue
        except PermissionError:
            warn(f'cannot apply nice {nice} / realtime priority {priority}: no permission')
            break
        except (OSError, ValueError) as error:
            warn(f'cannot apply CPU affinity {cpus} / priority: {error}')
            break
    if values.get('gc_mode', 'freeze') == 'freeze':
        # a full collection stalls the process for milliseconds (docs/realtime.md: the
        # composed deployment without it); young collections run from a slow timer
        gc.collect()
        gc.freeze()
        gc.disable()


def end_ros(context: rclpy.Context | None = None) -> None:
    """Shut down and destroy ``context`` (default: the global one; a fresh default replaces it,
    so rclpy.init works again). Call it after the nodes are destroyed.

    Destroying the context deletes the DDS participant now, while the process runs normally.
    Left alive, Fast DDS deletes it in its factory's exit-time destructor, which can deadlock
    with its own receive threads: a node then hangs after SIGINT (seen in the two-hosts test,
    about 1 run in 20).
    """
    ctx = context if context is not None else rclpy.get_default_context()
    rclpy.try_shutdown(context=context)
    ctx.destroy()


# s without a message before a draining node counts as idle: several heartbeats
# (config/fastdds.xml, 100 ms), so that a reliable writer's repair of samples the reader missed
# (shared memory full behind a starved recorder) still arrives within it
DRAIN_IDLE_TIME = 0.5


def stop_motion(executor, nodes, forced: Future, slice_time: float = 0.05) -> None:
    """After a stop request, before anything is destroyed: each node that moves the robot
    brings it to rest (``begin_stop``: the seconds that takes), the executor spinning meanwhile
    (the stop's commands answer the robot's samples). A second SIGINT or SIGTERM (``forced``)
    ends it at once: the robot's drives then ramp the force to zero on their own."""
    end = time.monotonic() + max([node.begin_stop() for node in nodes], default=0.0)
    while time.monotonic() < end and not forced.done() and rclpy.ok():
        executor.spin_until_future_complete(forced, timeout_sec=slice_time)


def drain(executor, nodes, slice_time: float = 0.05, idle_time: float = DRAIN_IDLE_TIME,
          forced: Future | None = None) -> None:
    """After a stop request, spin on while a node still takes messages, for up to the largest
    ``drain_time`` of ``nodes``; it ends once no node has taken one for ``idle_time`` s, or at
    once on ``forced``. A recorder starved on a loaded machine holds a backlog in the middleware
    that closing at once would lose; with its publishers stopped first (the experiment runner)
    it ends soon after it is idle."""
    start = time.monotonic()
    end = start + max(node.drain_time for node in nodes)
    busy_at = start
    never = forced if forced is not None else Future()
    while time.monotonic() < end and not never.done() and rclpy.ok():
        executor.spin_until_future_complete(never, timeout_sec=slice_time)
        now = time.monotonic()
        if any([node.draining() for node in nodes]):       # every node asked
            busy_at = now
        elif now - busy_at >= idle_time:
            return


def run_node(factory: Callable[[], Any] | Sequence[Callable[[], Any]], argv=None) -> int:
    """Create the node(s) (refusing bad parameters with exit code 2), configure and activate
    the managed ones with ``autostart`` (a failed configure: exit code 2 with its reason) and
    spin them with one executor until SIGINT or SIGTERM, then shut down cleanly (exit code 0,
    or the largest ``exit_code`` a node set when it ended the process itself, e.g. on a failed
    write).

    Several factories compose their nodes in one process sharing one executor (ROS 2's
    composition); the first node's executor and process options apply to the process.
    """
    factories = list(factory) if isinstance(factory, (list, tuple)) else [factory]
    # a crash in the middleware (SIGSEGV, SIGABRT) leaves the Python stacks of every thread
    # in the node's log instead of a bare exit code
    faulthandler.enable(all_threads=True)
    # SIGINT/SIGTERM complete ``stopped``: a spinning EventsExecutor returns at once. Its
    # timeout alone does not end a spin while events keep coming (a composed lockstep
    # simulator and controller feed each other without a pause: the process never saw the
    # signal and was killed).
    stopped = Future()

    def request_stop(*_):
        if not stopped.done():
            stopped.set_result(True)
    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        rclpy.init(args=argv if argv is not None else sys.argv,
                   signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as error:        # e.g. a missing or malformed --params-file
        print(f'error: {error}', file=sys.stderr)
        end_ros()
        return 2
    nodes = []
    try:
        for make in factories:
            nodes.append(make())
        for node in nodes:       # managed nodes with autostart: configure and activate now
            if isinstance(node, ManagedNode) and node.parameters['autostart']:
                reason = node.autostart()
                if reason:
                    raise ParameterError(reason)
    except ParameterError as error:
        print(f'error: {error}', file=sys.stderr)
        for node in nodes:
            node.destroy_node()
        end_ros()
        return 2
    options = dict(nodes[0].process_options)
    if options.get('realtime_priority') and any(
            n.get_parameter('use_sim_time').value
            or n.process_options.get('clock_mode') == 'lockstep' for n in nodes):
        # on simulated time the loop runs flat out: SCHED_FIFO would starve every other process
        nodes[0].get_logger().warning('realtime_priority ignored: the process runs on '
                                      'simulated time (lockstep)')
        options['realtime_priority'] = 0
    executor = make_executor(options.get('executor', 'events'))
    for node in nodes:
        executor.add_node(node)
    configure_process(options, nodes[0].get_logger())
    try:
        # spin in slices of 0.1 s (a Python signal handler runs only between Python calls, and
        # waking a spinning EventsExecutor from another thread can deadlock on shutdown);
        # spin_once would cost an rclpy.ok() per event
        while not stopped.done() and rclpy.ok():
            executor.spin_until_future_complete(stopped, timeout_sec=0.1)
        # a second SIGINT, or SIGTERM after SIGINT, cuts the stop and the drain short
        forced = Future()
        for sig in previous:
            signal.signal(sig, lambda *_: forced.done() or forced.set_result(True))
        stop_motion(executor, nodes, forced)
        drain(executor, nodes, forced=forced)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:
            node.shutdown_hook()
        executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        end_ros()
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    return max(node.exit_code for node in nodes)


# Fast DDS participant ids for processes restarted after a kill: above the ids it gives a
# domain's nodes by itself (from 0 up), below 120 (the next domain's ports)
RESTART_PARTICIPANT_IDS = range(100, 120)
_EMPTY_PROFILES = ('<?xml version="1.0" encoding="UTF-8" ?><dds xmlns='
                   '"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles></profiles>'
                   '</dds>')


def participant_profile(participant_id: int, directory) -> str:
    """A Fast DDS profile file in ``directory`` (path returned): the stack's own
    (FASTRTPS_DEFAULT_PROFILES_FILE, if set) with a default participant of id
    ``participant_id``. A process started after one was killed must not take the killed
    one's id: Fast DDS 2.14 would reopen its shared-memory port, which the running writers
    still hold, and the new process can stay deaf to them (docs/known-issues.md)."""
    import pathlib
    base_file = os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE')
    base = pathlib.Path(base_file).read_text() if base_file else _EMPTY_PROFILES
    if base.count('<profiles>') != 1:
        raise ValueError(f'{base_file}: expected one <profiles> element')
    participant = (f'<participant profile_name="participant_{participant_id}" '
                   f'is_default_profile="true"><rtps><participantID>{participant_id}'
                   '</participantID></rtps></participant>')
    path = pathlib.Path(directory) / f'participant_{participant_id}.xml'
    path.write_text(base.replace('<profiles>', '<profiles>' + participant))
    return str(path)
