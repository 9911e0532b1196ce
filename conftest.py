"""Test-session set-up shared by every package's tests: an isolated DDS domain per process.

Each pytest process takes a free ROS_DOMAIN_ID from ament_cmake_ros's domain_coordinator (a
system-wide lock per domain), and discovery stays on this host, so two test runs on one machine
never see each other's topics. Subprocesses started by tests inherit both variables.
"""
import os

import pytest

try:
    import domain_coordinator
except ImportError:  # the project's venv always has it; keep plain library tests runnable
    domain_coordinator = None


@pytest.fixture(scope='session', autouse=True)
def isolated_ros_domain():
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if domain_coordinator is None:
        yield None
        return
    with domain_coordinator.domain_id() as domain:
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        yield domain
