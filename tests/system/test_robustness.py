"""The Monte Carlo robustness study run as a user runs it: a small study on a Dask LocalCluster
that is interrupted and resumed, bad arguments, a scheduler given (its logic:
lambda_bringup/test/test_robustness.py)."""
import json
import subprocess

import pytest
import yaml

from lambda_bringup.studies.robustness import (
    DEFAULT_CONFIG,
    draw_robot,
    load_config,
)
from stack import ROS2

pytest.importorskip('dask.distributed')


@pytest.fixture(scope='module')
def config():
    return load_config(DEFAULT_CONFIG)


def robustness(*args, timeout=600):
    return subprocess.run([ROS2, 'run', 'lambda_bringup', 'robustness', *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
@pytest.mark.skipif(ROS2 is None, reason='no ros2 command (source tools/env.sh)')
def test_a_small_study_runs_on_a_local_cluster_and_resumes(tmp_path, config):
    cfg = dict(config, plant_model='ffrf', controllers=['r-nlc', 'pd'], paths=['line'])
    (tmp_path / 'study.yaml').write_text(yaml.safe_dump(cfg))
    out = tmp_path / 'out'
    common = ('--config', str(tmp_path / 'study.yaml'), '--out', str(out), '--workers', '2')
    first = robustness('--samples', '1', *common)
    assert first.returncode == 0, first.stderr
    lines = (out / 'runs.jsonl').read_text().splitlines()
    rows = [json.loads(line) for line in lines]
    assert sorted(r['controller'] for r in rows) == ['pd', 'r-nlc']
    for r in rows:
        assert r['parameters'] == draw_robot(cfg, 0) and r['sample'] == 0
        assert not r['failed'], r['failure']
        assert 0.0 < r['rms_error_mm'] < 5.0 and r['estimator'] == 'ekf'
    # interrupted in the middle of writing a row: resumed without it and without redoing
    # the finished runs
    (out / 'runs.jsonl').write_text('\n'.join(lines) + '\n{"seed": ')
    second = robustness('--samples', '2', *common)
    assert second.returncode == 0, second.stderr
    assert '2 runs already in' in second.stdout and '2 to run' in second.stdout
    assert 'dropped its incomplete last line' in second.stderr
    again = (out / 'runs.jsonl').read_text().splitlines()
    assert again[:2] == lines and len(again) == 4
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['summary']['r-nlc/line']['runs'] == 2
    assert (out / 'robustness.png').stat().st_size > 10_000
    assert 'r-nlc/line' in second.stdout


@pytest.mark.skipif(ROS2 is None, reason='no ros2 command (source tools/env.sh)')
def test_bad_arguments_fail_clearly(tmp_path):
    done = robustness('--samples', '0', timeout=60)
    assert done.returncode == 2 and '--samples must be at least 1' in done.stderr
    done = robustness('--controllers', 'lqg', '--out', str(tmp_path), timeout=60)
    assert done.returncode == 2 and 'not in the study: lqg' in done.stderr


@pytest.mark.slow
@pytest.mark.skipif(ROS2 is None, reason='no ros2 command (source tools/env.sh)')
def test_the_study_runs_on_the_scheduler_it_is_given(tmp_path, config):
    from dask.distributed import LocalCluster
    cfg = dict(config, plant_model='ffrf', controllers=['pd'], paths=['line'])
    (tmp_path / 'study.yaml').write_text(yaml.safe_dump(cfg))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        done = robustness('--samples', '1', '--config', str(tmp_path / 'study.yaml'),
                          '--out', str(tmp_path / 'out'), '--scheduler',
                          cluster.scheduler_address)
        workers = set(cluster.scheduler_info['workers'])
    assert done.returncode == 0, done.stderr
    rows = [json.loads(line) for line in (tmp_path / 'out' / 'runs.jsonl').open()]
    assert len(rows) == 1 and not rows[0]['failed'] and rows[0]['worker'] in workers
