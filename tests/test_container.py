"""What can be checked of the container without a Docker engine: the Dockerfile copies paths that
exist, and every compose service runs a `ros2 run` executable that exists in the workspace."""
import pathlib
import re
import sys

import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tools'))
from ros2_shim import executable_path  # noqa: E402


def test_dockerfile_copies_existing_paths():
    text = (ROOT / 'docker' / 'Dockerfile').read_text()
    copies = re.findall(r'^COPY\s+(\S+)\s+\S+', text, flags=re.M)
    assert copies
    for src in copies:
        assert (ROOT / src).exists(), f'Dockerfile copies missing path {src}'
    assert re.search(r'^FROM ros:jazzy-ros-base', text, flags=re.M)


def test_compose_services_run_existing_executables():
    compose = yaml.safe_load((ROOT / 'docker' / 'compose.yaml').read_text())
    services = compose['services']
    assert {'simulator', 'controller', 'trajectory', 'recorder'} <= set(services)
    for name, service in services.items():
        cmd = service['command']
        assert cmd[:2] == ['ros2', 'run'], name
        try:
            path = executable_path(cmd[2], cmd[3])
        except LookupError as error:
            pytest.fail(f'service {name}: {error}')
        assert pathlib.Path(path).exists()
        if '--params-file' in cmd:
            share = cmd[cmd.index('--params-file') + 1]
            assert share.endswith('lambda_bringup/config/lambda.yaml')
            assert (ROOT / 'ros2_ws/src/lambda_bringup/config/lambda.yaml').exists()
