"""The project's on-disk cache (feedforward trajectories, compiled kernels): one root for all."""
from __future__ import annotations

import os
import pathlib


def cache_root() -> pathlib.Path:
    """``$LAMBDA_CACHE_DIR``, else ``$XDG_CACHE_HOME/lambda_robot`` (default ~/.cache)."""
    root = os.environ.get('LAMBDA_CACHE_DIR') or os.path.join(
        os.environ.get('XDG_CACHE_HOME', os.path.expanduser('~/.cache')), 'lambda_robot')
    return pathlib.Path(root)
