"""Supervision of the stack's node processes: the experiment runner and the system tests use it.

Each node runs as `ros2 run PACKAGE EXECUTABLE --ros-args ...` in its own process group (so a
signal reaches the node and every thread or child it has), with stdout and stderr appended to
``<log_dir>/<name>.log``. Stopping asks politely first: SIGINT, then SIGTERM, then SIGKILL.
"""
from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import time
from collections.abc import Sequence

# (signal, s to wait for the processes to end after it); the first wait is the caller's timeout
_ESCALATION = ((signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0))


def unresolved(package: str, executable: str) -> tuple[str, str] | None:
    """What ``ros2 run package executable`` would not find: ('package' or 'executable', why),
    None when it finds both. The resolution of ros2cli (and of the project's stand-in,
    tools/ros2_shim.py): an executable of that name under ``<package prefix>/lib/<package>/``."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        base = pathlib.Path(get_package_prefix(package)) / 'lib' / package
    except (PackageNotFoundError, ValueError):
        return 'package', f"package '{package}' not found"
    if not any(os.access(path, os.X_OK) for path in base.rglob(executable)
               if path.is_file()
               and not any(p.startswith('.') for p in path.relative_to(base).parts)):
        return 'executable', f"package '{package}' has no executable '{executable}'"
    return None


class NodeProcesses:
    """Node processes by name, each in its own process group, logs in ``log_dir``.

    env: environment variables added to this process's for every child.
    """

    def __init__(self, log_dir: pathlib.Path, env: dict | None = None):
        self.log_dir = pathlib.Path(log_dir)
        self.env = dict(os.environ, **(env or {}))
        self.children: dict[str, subprocess.Popen] = {}

    def start(self, name: str, package: str, executable: str, ros_args: Sequence[str] = (),
              prefix: Sequence[str] = (), env: dict | None = None) -> subprocess.Popen:
        """Start ``ros2 run package executable --ros-args ros_args`` as ``name`` behind the
        command ``prefix`` (e.g. `ip netns exec NS`, which execs the command, so the pid stays
        the node's), with ``env`` added to the children's environment for this one. A restart
        under the same name replaces the entry; its log is appended."""
        log = open(self.log_dir / f'{name}.log', 'ab')     # noqa: SIM115 - owned by the child
        cmd = [*prefix, 'ros2', 'run', package, executable, '--ros-args', *ros_args]
        self.children[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                               start_new_session=True,
                                               env=dict(self.env, **(env or {})))
        log.close()
        return self.children[name]

    def signal(self, name: str, sig: int = signal.SIGKILL) -> float:
        """Send ``sig`` to the process group of ``name``; returns the monotonic time it was sent."""
        os.killpg(self.children[name].pid, sig)
        return time.monotonic()

    def wait(self, name: str, timeout: float = 20.0) -> int:
        return self.children[name].wait(timeout)

    def log(self, name: str) -> str:
        return (self.log_dir / f'{name}.log').read_text(errors='replace')

    def log_tail(self, name: str, lines: int = 15) -> str:
        """The last ``lines`` lines of the log of ``name`` ('' when there is none)."""
        try:
            return '\n'.join(self.log(name).splitlines()[-lines:])
        except OSError:
            return ''

    def dead(self) -> list[str]:
        """'name (exit code N)' of every child that has ended."""
        return [f'{n} (exit code {p.returncode})' for n, p in self.children.items()
                if p.poll() is not None]

    def cpu_seconds(self) -> dict[str, float]:
        """CPU time (user + system, s) of each child's process group, from /proc."""
        groups = {p.pid: name for name, p in self.children.items()}
        out = {name: 0.0 for name in self.children}
        tick = os.sysconf('SC_CLK_TCK')
        for entry in os.listdir('/proc'):
            if not entry.isdigit():
                continue
            try:
                with open(f'/proc/{entry}/stat') as f:
                    fields = f.read().rsplit(')', 1)[1].split()
            except OSError:
                continue
            name = groups.get(int(fields[2]))         # process group id
            if name:
                out[name] += (int(fields[11]) + int(fields[12])) / tick   # utime + stime
        return out

    def stop(self, names: Sequence[str] | None = None, timeout: float = 20.0) -> dict:
        """Stop the named children (default: all) together: SIGINT and up to ``timeout`` s,
        then SIGTERM, then SIGKILL. Returns {name: exit code}."""
        procs = {n: self.children[n] for n in (list(self.children) if names is None else names)}
        for sig, wait in ((signal.SIGINT, timeout), *_ESCALATION):
            alive = [p for p in procs.values() if p.poll() is None]
            if not alive:
                break
            for proc in alive:
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + wait
            for proc in alive:
                try:
                    proc.wait(max(0.0, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        return {n: p.poll() for n, p in procs.items()}
