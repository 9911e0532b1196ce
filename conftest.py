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

A process a test started that outlives it (found by the test's domain in its environment) is
killed and fails the test: at 1 kHz a leftover stack takes most of a core and starves every
later test.
"""
import itertools
import os
import pathlib
import signal
import time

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
        started = _boot_ticks()
        try:
            yield domain
        finally:
            os.environ['ROS_DOMAIN_ID'] = str(session_ros_domain)
            left = _outliving(domain, started)
            if left:
                pytest.fail('processes the test started outlived it (killed now): '
                            + '; '.join(f'{pid}: {cmd[:120]}' for pid, cmd in left.items()),
                            pytrace=False)


# --- shared fixtures: what many tests build from the default robot, built once per session ---

@pytest.fixture(scope='session')
def reduced():
    """The controllers' reduced model of the default robot (lambda_dynamics.model)."""
    from lambda_dynamics.model import LambdaModel
    from lambda_dynamics.parameters import default_parameters
    return LambdaModel(default_parameters(), 'reduced')


@pytest.fixture(scope='session')
def gains(reduced):
    """Every law's gains, designed on ``reduced`` from the default controllers.yaml."""
    from lambda_control.gain_design import design_gains
    from lambda_control.settings import load_controller_config
    return design_gains(reduced, load_controller_config())


@pytest.fixture(scope='session')
def trajectories(reduced):
    """{'line', 'eight'}: the stable-inversion feedforward of the default paths from the home
    tip at the control rate (read-only: shared by every test)."""
    from lambda_control.inversion import stable_inversion
    from lambda_control.paths import make_path
    tip = reduced.tip_position(reduced.home()[0])
    return {name: stable_inversion(reduced, make_path(
        name, tip, sample_rate=reduced.params.control_rate)) for name in ('line', 'eight')}


@pytest.fixture(scope='session')
def line(trajectories):
    return trajectories['line']


# Python's own helpers, started by a test but living for the session by design
_SESSION_HELPERS = ('multiprocessing.resource_tracker', 'multiprocessing.forkserver')


def _boot_ticks() -> int:
    """Now, in the clock ticks since boot that /proc/<pid>/stat's start times use."""
    with open('/proc/uptime') as f:
        return int(float(f.read().split()[0]) * os.sysconf('SC_CLK_TCK'))


def _in_domain(domain: int, started: int) -> dict:
    """{pid: command line} of the processes started since ``started`` (boot ticks) with
    ROS_DOMAIN_ID=domain in their environment, other than this one and its session helpers."""
    mark = f'ROS_DOMAIN_ID={domain}'.encode()
    found = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f'/proc/{entry}/stat', 'rb') as f:
                start = int(f.read().rsplit(b')', 1)[1].split()[19])
            if start < started:
                continue
            with open(f'/proc/{entry}/environ', 'rb') as f:
                if mark not in f.read().split(b'\0'):
                    continue
            with open(f'/proc/{entry}/cmdline', 'rb') as f:
                cmd = f.read().replace(b'\0', b' ').decode(errors='replace').strip()
        except (OSError, IndexError, ValueError):
            continue                        # gone meanwhile, or not ours to read
        if cmd and not any(h in cmd for h in _SESSION_HELPERS):
            found[int(entry)] = cmd
    return found


def _outliving(domain: int, started: int, grace: float = 5.0) -> dict:
    """The test's processes still alive ``grace`` s after it ended, killed (SIGKILL)."""
    if not os.path.isdir('/proc'):
        return {}
    end = time.monotonic() + grace
    left = _in_domain(domain, started)
    while left and time.monotonic() < end:
        time.sleep(0.2)
        left = _in_domain(domain, started)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    return left
