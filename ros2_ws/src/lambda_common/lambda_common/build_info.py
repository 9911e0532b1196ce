"""What software a run used: the commit of the checkout and the numerical packages' versions
(for every recording: the experiment runner's run description, the recorder's own record)."""
from __future__ import annotations

import importlib.metadata
import pathlib
import subprocess

#: the packages whose versions decide a run's numbers
VERSIONED_PACKAGES = ('numpy', 'scipy', 'numba', 'exudyn', 'mcap', 'ros-jazzy-rclpy')


def source_commit() -> str:
    """The commit of the checkout this package runs from ('+ uncommitted changes' when the
    tree differs from it), or 'unknown' outside a git checkout."""
    here = pathlib.Path(__file__).resolve().parent
    try:
        commit = subprocess.run(['git', '-C', str(here), 'rev-parse', 'HEAD'], check=True,
                                capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(['git', '-C', str(here), 'status', '--porcelain'], check=True,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return commit + (' + uncommitted changes' if dirty else '')


def package_versions() -> dict[str, str]:
    """{package: version} of VERSIONED_PACKAGES ('not installed' where one is missing)."""
    versions = {}
    for name in VERSIONED_PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = 'not installed'
    return versions
