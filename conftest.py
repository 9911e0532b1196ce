"""Test set-up shared by every package's tests: the test layers by folder, and an isolated DDS
domain per test.

Layers (markers, applied by folder): ``unit`` (the package tests beside their package,
``ros2_ws/src/<package>/test/``, and the repository checks in ``tests/``), ``integration``
(``tests/integration/``: nodes in-process, whole closed loops) and ``system``
(``tests/system/``: processes, faults, two hosts). ``make test-fast`` runs the unit layer.

Each test takes a free ROS_DOMAIN_ID from ament_cmake_ros's domain_coordinator (a system-wide
lock per domain), the next one after the previous test's, and discovery stays on this host:
two test runs on one machine never see each other's topics, and no test meets what an earlier
one left in its domain (the shared-memory ports of the processes it killed, which Fast DDS
2.14 can reopen as zombies for a new node with the same participant id: docs/known-issues.md;
a participant that outlives its test). Subprocesses started by tests inherit both variables.
"""
import itertools
import os
import pathlib

import pytest

try:
    import domain_coordinator
except ImportError:  # the project's venv always has it; keep plain library tests runnable
    domain_coordinator = None

_next_domain = itertools.count()
TESTS = pathlib.Path(__file__).resolve().parent / 'tests'
LAYERS = {'integration', 'system'}       # folders of tests/; everything else is unit


def pytest_collection_modifyitems(config, items):
    for item in items:
        path = pathlib.Path(item.path).resolve()
        layer = 'unit'
        if path.is_relative_to(TESTS) and path.relative_to(TESTS).parts[0] in LAYERS:
            layer = path.relative_to(TESTS).parts[0]
        item.add_marker(getattr(pytest.mark, layer))


def _domain():
    """A free domain, the next in turn among 1-100 (domain_coordinator skips those another
    process, or this one, holds)."""
    return domain_coordinator.domain_id(lambda: next(_next_domain) % 100 + 1)


@pytest.fixture(scope='session', autouse=True)
def session_ros_domain():
    """The domain of what lives longer than a test (module-scoped nodes)."""
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if domain_coordinator is None:
        yield None
        return
    with _domain() as domain:
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        yield domain


@pytest.fixture(autouse=True)
def isolated_ros_domain(session_ros_domain):
    if domain_coordinator is None:
        yield None
        return
    with _domain() as domain:
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        try:
            yield domain
        finally:
            os.environ['ROS_DOMAIN_ID'] = str(session_ros_domain)
