"""The `ros2 run` command (real ros2cli or the project's shim) resolves and runs executables."""
import json
import shutil
import subprocess

import pytest

ROS2 = shutil.which('ros2')
pytestmark = pytest.mark.skipif(ROS2 is None,
                                reason='no ros2 command on PATH (source tools/env.sh)')


def run(*args, timeout=60):
    return subprocess.run([ROS2, *args], capture_output=True, text=True, timeout=timeout)


def test_help_lists_the_run_verb():
    result = run('--help')
    assert result.returncode == 0
    assert 'run' in result.stdout


def test_unknown_package_fails_clearly():
    result = run('run', 'no_such_package', 'anything')
    assert result.returncode != 0
    assert "Package 'no_such_package' not found" in result.stderr


def test_unknown_executable_fails_clearly():
    result = run('run', 'lambda_bringup', 'no_such_executable')
    assert result.returncode != 0
    assert 'No executable found' in result.stderr
    assert 'no_such_executable' in result.stderr


def test_runs_an_executable_with_arguments(tmp_path):
    out = tmp_path / 'report.json'
    result = run('run', 'lambda_bringup', 'model_report', '--json', str(out), timeout=120)
    assert result.returncode == 0, result.stderr
    report = json.loads(out.read_text())
    assert report['reduced']['n_coordinates'] == 5
    exact = report['exact']                  # the exact plant's section
    assert len(exact['frequencies_hz']) == 4 and len(exact['frequencies_free_sleds_hz']) == 4
    assert [row['tip_load_n'] for row in exact['large_deflection']] == [0.1, 0.3, 1.0]
    dx, dy = exact['large_deflection'][-1]['tip_displacement_m']
    assert dx < 0 < dy < 0.29                # shortened along the arm, less than linear theory


def test_exit_code_of_the_executable_passes_through(tmp_path):
    bad = tmp_path / 'robot.yaml'
    bad.write_text('arm1: {length: -1}\n')
    result = run('run', 'lambda_bringup', 'model_report', '--params', str(bad), timeout=120)
    assert result.returncode == 2
    assert 'model_report:' in result.stderr


def test_second_make_setup_is_a_no_op():
    """`make` finds nothing to rebuild after the set-up that ran before these tests."""
    make = shutil.which('make')
    if make is None:
        pytest.skip('make not available')
    import pathlib
    root = pathlib.Path(__file__).resolve().parents[2]
    result = subprocess.run([make, '-q', 'setup'], cwd=root, capture_output=True, text=True)
    assert result.returncode == 0, 'make setup would rebuild although nothing changed'
