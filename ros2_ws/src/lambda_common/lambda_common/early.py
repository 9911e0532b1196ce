"""SIGINT and SIGTERM from the first moment of a process: an executable's entry point
(``guarded``) takes them before its module's imports (numpy, rclpy, the plant: a second and
more), so a signal that comes meanwhile ends the process cleanly (exit code 0, no
KeyboardInterrupt traceback) instead of being raised in the middle of an import. This module
imports nothing heavy: it must be quick to load.
"""
from __future__ import annotations

import importlib
import signal

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def guarded(module: str, function: str = 'main'):
    """The console entry point that imports ``module`` with the signals noted, ends at once
    (exit code 0) when one came meanwhile, and else calls its ``function`` with Python's own
    handling back (the node's ``run_node`` installs its handlers first thing)."""
    def entry():
        noted = []
        previous = {sig: signal.signal(sig, lambda signum, _frame: noted.append(signum))
                    for sig in SIGNALS}
        target = getattr(importlib.import_module(module), function)
        if noted:
            return 0
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        return target()
    entry.__name__ = entry.__qualname__ = f'{module}.{function}'
    return entry
