"""The experiment runner end to end through `ros2 run` (lockstep): nodes started, goal followed,
everything stopped (no orphans), metrics computed from the recording."""
import json
import shutil
import subprocess

import pytest

ROS2 = shutil.which('ros2')
pytestmark = pytest.mark.skipif(ROS2 is None, reason='no ros2 command (source tools/env.sh)')


@pytest.mark.slow
def test_lockstep_experiment_writes_recording_and_metrics(tmp_path):
    record = tmp_path / 'line_pd.mcap'
    result = subprocess.run([ROS2, 'run', 'lambda_bringup', 'experiment', '--path', 'line',
                             '--controller', 'pd', '--lockstep', '--record', str(record)],
                            capture_output=True, text=True, timeout=400)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    metrics = json.loads(record.with_suffix('.metrics.json').read_text())
    for key in ('rms_error_mm', 'max_error_mm', 'max_oscillation_mm', 'residual_vibration_mm',
                'peak_force_n', 'saturated_s'):
        assert key in metrics
    assert metrics['rms_error_mm'] < 1.0
    assert metrics['action_result']['success']
    assert metrics['loop']['steps'] > 3000
    assert metrics['loop']['simulator']['commands_rejected'] == '0'
    assert record.exists() and not record.with_name(record.name + '.tmp').exists()
    leftover = subprocess.run(['pgrep', '-f', str(record)], capture_output=True, text=True)
    assert leftover.stdout.strip() == '', 'child processes left running'
