"""In-process ROS helpers for the system tests: private contexts, nodes, spinning."""
from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import threading
import time

import rclpy
from rclpy.executors import MultiThreadedExecutor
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
def spinning(ctx, *nodes, threads: int = 4):
    """Spin the nodes in a background multi-threaded executor."""
    executor = MultiThreadedExecutor(num_threads=threads, context=ctx)
    for n in nodes:
        executor.add_node(n)
    stop = threading.Event()

    def run():
        while not stop.is_set() and ctx.ok():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield executor
    finally:
        stop.set()
        thread.join(timeout=5)
        for n in nodes:
            if isinstance(n, LambdaNode):
                n.shutdown_hook()
        executor.shutdown(timeout_sec=1.0)
        for n in nodes:
            n.destroy_node()


def wait_for(predicate, timeout: float, period: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(period)
    return predicate()
