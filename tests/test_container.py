"""What can be checked of the container without a Docker engine: the Dockerfile copies paths that
exist and its build context holds them, the stack's image installs exactly requirements.txt
(through the set-up the README's `make setup` runs, so the two cannot drift), and every compose
service of the stack runs a `ros2 run` executable that exists in the workspace, with the ROS
tools' service on the same domain."""
import fnmatch
import pathlib
import re
import shlex
import sys

import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCKERFILE = ROOT / 'docker' / 'Dockerfile'
sys.path.insert(0, str(ROOT / 'tools'))
from ros2_shim import executable_path  # noqa: E402


def instructions(target: str) -> list[tuple[str, str]]:
    """(instruction, arguments) of one stage of the Dockerfile, continuation lines joined."""
    text = re.sub(r'\\\n', ' ', DOCKERFILE.read_text())
    stages, current = {}, None
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        word, _, rest = line.partition(' ')
        if word == 'FROM':
            current = stages.setdefault(rest.split(' AS ')[-1].strip(), [])
        current.append((word, rest.strip()))
    return stages[target]


def pip_installs(text: str) -> list[list[str]]:
    """The arguments (redirections left out) of every `pip install` in a shell text or a
    Dockerfile stage, a command per line once continuation lines are joined; echo and comment
    lines are no commands."""
    found = []
    for line in re.sub(r'\\\n', ' ', text).splitlines():
        line = line.strip()
        if line.startswith(('#', 'echo ')):
            continue
        for match in re.finditer(r'\bpip3?\s+install\b([^\n;|&]*)', line):
            found.append([w for w in shlex.split(match.group(1)) if not re.match(r'\d*>', w)])
    return found


def test_dockerfile_copies_existing_paths_inside_its_build_context():
    text = DOCKERFILE.read_text()
    copies = re.findall(r'^COPY\s+(.+)\s+\S+$', text, flags=re.M)
    assert copies
    ignore = [line for line in (ROOT / 'docker' / 'Dockerfile.dockerignore').read_text()
              .splitlines() if line and not line.startswith('#')]
    assert ignore[0] == '*'          # the context is the repository: only what is named
    allowed = [p.removeprefix('!').rstrip('/') for p in ignore if p.startswith('!')]
    for sources in copies:
        for src in sources.split():
            assert (ROOT / src).exists(), f'Dockerfile copies missing path {src}'
            assert any(src == a or src.startswith(a + '/') or fnmatch.fnmatch(src, a)
                       for a in allowed), f'{src} is not in the build context'
    assert re.search(r'^FROM ros:jazzy-ros-base AS ros_tools$', text, flags=re.M)


def test_the_stack_image_installs_exactly_requirements_txt():
    """The image's only pip install is the set-up's `pip install -r requirements.txt`
    (tools/setup_venv.sh, the README's `make setup`), of the repository's requirements.txt
    copied beside the script: no package pinned twice, none left out."""
    stage = instructions('stack')
    assert stage[0] == ('FROM', 'python:3.11-slim-bookworm AS stack')   # the README's Python
    runs = [args for word, args in stage if word == 'RUN']
    copies = dict(reversed(args.split()) for word, args in stage if word == 'COPY')
    workdir = next(args for word, args in stage if word == 'WORKDIR')
    assert copies[f'{workdir}/requirements.txt'] == 'requirements.txt'
    assert copies[f'{workdir}/tools'] == 'tools'
    assert not [i for run in runs for i in pip_installs(run)], 'pip install beside the set-up'
    assert any(shlex.split(run)[:2] == ['bash', 'tools/setup_venv.sh'] for run in runs)
    assert 'make setup' in runs                        # then the README's set-up, as is
    script = (ROOT / 'tools' / 'setup_venv.sh').read_text()
    installs = pip_installs(script)
    assert len(installs) == 1
    options = [a for a in installs[0] if a not in ('--disable-pip-version-check', '-q')]
    assert options == ['-r', '$here/../requirements.txt']
    assert re.search(r'^here=\$\(cd "\$\(dirname "\$0"\)" && pwd\)$', script, flags=re.M)


def test_pip_installs_are_found_where_they_are():
    """The checks above can fail: a pip install of pinned packages is found."""
    assert pip_installs('apt-get update && pip3 install --break-system-packages mcap==1.6.0 '
                        'numpy==2.4.6') == [['--break-system-packages', 'mcap==1.6.0',
                                             'numpy==2.4.6']]
    assert pip_installs('"$venv/bin/python" -m pip install -r req.txt 2>&1 | grep x') == \
        [['-r', 'req.txt']]


def test_compose_services_run_existing_executables():
    compose = yaml.safe_load((ROOT / 'docker' / 'compose.yaml').read_text())
    services = compose['services']
    assert {'simulator', 'controller', 'trajectory', 'recorder', 'ros_tools'} <= set(services)
    domains = {s['environment']['ROS_DOMAIN_ID'] for s in services.values()}
    ranges = {s['environment']['ROS_AUTOMATIC_DISCOVERY_RANGE'] for s in services.values()}
    assert len(domains) == 1 and ranges == {'SUBNET'}     # one domain, across containers
    assert services['ros_tools']['build']['target'] == 'ros_tools'
    stages = re.findall(r'^FROM \S+ AS (\S+)$', DOCKERFILE.read_text(), flags=re.M)
    for name, service in services.items():
        assert service['build']['target'] in stages, name
        if name == 'ros_tools':
            continue
        assert service['build']['target'] == 'stack', name
        cmd = service['command']
        assert cmd[:2] == ['ros2', 'run'], name
        try:
            path = executable_path(cmd[2], cmd[3])
        except LookupError as error:
            pytest.fail(f'service {name}: {error}')
        assert pathlib.Path(path).exists()
        if '--params-file' in cmd:
            share = cmd[cmd.index('--params-file') + 1]
            workdir = next(args for word, args in instructions('stack') if word == 'WORKDIR')
            assert share == f'{workdir}/ros2_ws/install/lambda_bringup/share/lambda_bringup/' \
                            'config/lambda.yaml'
            assert (ROOT / 'ros2_ws/src/lambda_bringup/config/lambda.yaml').exists()
