"""In-process ROS helpers for the system tests: private contexts, nodes, spinning."""
from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import threading
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from lambda_common.node import LambdaNode, ManagedNode, ParameterError
from lambda_common.process import end_ros


def ros2_run(package: str, executable: str, *args: str, timeout: float = 60):
    """`ros2 run package executable args` to its end; the CompletedProcess (text output)."""
    return subprocess.run([shutil.which('ros2'), 'run', package, executable, *args],
                          capture_output=True, text=True, timeout=timeout)


@contextlib.contextmanager
def ros_context():
    """A private rclpy context on this test process's isolated domain."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0')))
    try:
        yield ctx
    finally:
        end_ros(ctx)


def make_node(cls, ctx, **params):
    """The node with these parameters; a managed one configured and activated as
    ``run_node`` does (``autostart``; ParameterError with the reason if it fails)."""
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    node = cls(context=ctx, parameter_overrides=overrides)
    if isinstance(node, ManagedNode) and node.parameters['autostart']:
        reason = node.autostart()
        if reason:
            node.destroy_node()
            raise ParameterError(reason)
    return node


@contextlib.contextmanager
def spinning(ctx, *nodes):
    """Spin each node on its own thread with a single-threaded executor, as a node process
    does. On exit every thread is joined before the nodes are destroyed: rclpy's
    MultiThreadedExecutor.shutdown does not wait for the callbacks in its pool (Jazzy), so a
    node destroyed under a running callback raised InvalidHandle there, and the pool's task
    kept it unread ("The following exception was never retrieved" at exit). An exception in a
    callback is raised here at the end."""
    stop = threading.Event()
    errors = []
    spinners = []

    def run(executor):
        try:
            while not stop.is_set() and ctx.ok():
                executor.spin_once(timeout_sec=0.05)
        except Exception as error:  # noqa: BLE001 - raised again on exit, in the test
            errors.append(error)

    for n in nodes:
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(n)
        thread = threading.Thread(target=run, args=(executor,), daemon=True,
                                  name=f'spin_{n.get_name()}')
        thread.start()
        spinners.append((executor, thread))
    try:
        yield
    finally:
        stop.set()
        for _, thread in spinners:
            thread.join(timeout=60)       # a callback under way ends first
        for n in nodes:
            if isinstance(n, LambdaNode):
                n.shutdown_hook()
        for executor, _ in spinners:
            executor.shutdown(timeout_sec=1.0)
        for n in nodes:
            n.destroy_node()
    if errors:
        raise errors[0]


def wait_for(predicate, timeout: float, period: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(period)
    return predicate()
