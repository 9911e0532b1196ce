"""The Monte Carlo robustness study's own logic (ROS-free): seeded draws, failure rules, summary,
paired comparisons, refused configurations and results."""
import json
import math

import numpy as np
import pytest
import yaml

from lambda_bringup.studies.robustness import (
    DEFAULT_CONFIG,
    StudyError,
    draw_robot,
    judge,
    load_config,
    paired,
    read_rows,
    summarize,
)
from lambda_dynamics.parameters import default_parameters

pytest.importorskip('dask.distributed')


@pytest.fixture(scope='module')
def config():
    return load_config(DEFAULT_CONFIG)


def test_robots_are_drawn_per_index_from_the_seed_within_the_ranges(config):
    nominal = default_parameters().data
    robots = [draw_robot(config, i) for i in range(500)]
    assert draw_robot(config, 7) == robots[7]                 # the same robot, whatever N
    assert draw_robot(dict(config, seed=config['seed'] + 1), 7) != robots[7]
    reordered = dict(config, draws=dict(reversed(list(config['draws'].items()))))
    assert draw_robot(reordered, 7) == robots[7]              # whatever the order of the draws
    mass = np.array([r['arm1.tip_mass'] for r in robots]) / nominal['arm1']['tip_mass']
    assert 0.8 <= mass.min() < 0.82 and 1.18 < mass.max() <= 1.2
    ratio = {r['sleds.friction.coulomb'] / nominal['sleds']['friction']['coulomb']
             - r['sleds.friction.static'] / nominal['sleds']['friction']['static']
             for r in robots}
    assert max(map(abs, ratio)) < 1e-12                       # one friction level per robot
    tau = np.array([r['sleds.drive.time_constant'] for r in robots])
    assert 0.0005 <= tau.min() and tau.max() <= 0.003
    delayed = sum(r['control.command_delay_samples'] == 2 for r in robots)
    assert 70 <= delayed <= 130                               # a fifth of 500 (+-3.5 sigma)
    assert len({r['sensors.seed'] for r in robots}) > 490     # new gauge offsets per robot
    # every drawn robot is a valid parameter set
    default_parameters().with_overrides(robots[0])


def test_a_malformed_configuration_is_refused_with_the_reason(tmp_path, config):
    bad = dict(config, draws={'x': {'keys': ['arm1.no_such_key'], 'scale': [0.9, 1.1]}})
    (tmp_path / 'a.yaml').write_text(yaml.safe_dump(bad))
    with pytest.raises(StudyError, match='no_such_key: unknown parameter'):
        load_config(tmp_path / 'a.yaml')
    (tmp_path / 'b.yaml').write_text(yaml.safe_dump(dict(config, controllers=['lqg'])))
    with pytest.raises(StudyError, match='unknown controllers or paths: lqg'):
        load_config(tmp_path / 'b.yaml')
    both = dict(config, draws={'x': {'keys': ['arm1.tip_mass'], 'scale': [1, 2],
                                     'uniform': [0, 1]}})
    (tmp_path / 'c.yaml').write_text(yaml.safe_dump(both))
    with pytest.raises(StudyError, match=r'c\.yaml: draws\.x: needs exactly one of'):
        load_config(tmp_path / 'c.yaml')


@pytest.mark.parametrize('change, message', [
    ({'samples': 'many'}, r'samples: Input should be a valid integer'),
    ({'sampels': 24}, r'sampels: unknown key'),
    ({'max_saturated_fraction': 1.5}, r'max_saturated_fraction: Input should be less than'),
    ({'draws': {'x': {'keys': ['sensors.seed'], 'choice': [1, 2]}}}, r'draws\.x\.p: one '),
    ({'estimator': 'ukf'}, r'estimator: one of'),
])
def test_a_refused_configuration_names_the_key_path(tmp_path, config, change, message):
    (tmp_path / 'r.yaml').write_text(yaml.safe_dump(dict(config, **change)))
    with pytest.raises(StudyError, match=rf'r\.yaml: {message}'):
        load_config(tmp_path / 'r.yaml')
    data = dict(config)
    del data['seed']
    (tmp_path / 's.yaml').write_text(yaml.safe_dump(data))
    with pytest.raises(StudyError, match=r's\.yaml: seed: missing'):
        load_config(tmp_path / 's.yaml')


def metrics(**changes):
    base = {'rms_error_mm': 1.0, 'max_error_mm': 3.0, 'residual_vibration_mm': 2.0,
            'peak_force_n': 50.0, 'saturated_s': 0.0}
    return {**base, **changes}


def test_failure_rules():
    assert judge(metrics(), 2.0, 0.1) == (False, '')
    assert judge(metrics(rms_error_mm=math.nan), 2.0, 0.1)[1] == 'unstable: a metric is not finite'
    assert judge(metrics(residual_vibration_mm=6.1), 2.0, 0.1)[1].startswith('unstable: the error')
    assert not judge(metrics(saturated_s=0.2), 2.0, 0.1)[0]       # 10 % of 2 s: not more
    assert judge(metrics(saturated_s=0.201), 2.0, 0.1)[1].startswith('saturated 0.201 s')


def test_summary_statistics_and_failures():
    rows = [{'controller': 'r-nlc', 'path': 'line', 'failed': False, 'failure': '',
             'rms_error_mm': float(v), 'max_error_mm': 2.0 * v, 'max_oscillation_mm': 0.1,
             'residual_vibration_mm': 0.5, 'static_offset_mm': 0.1,
             'settling_time_s': math.nan if v == 10 else 0.2,
             'peak_force_n': 3.0, 'rms_force_n': 1.0} for v in range(1, 11)]
    rows.append({'controller': 'r-nlc', 'path': 'line', 'failed': True,
                 'failure': 'saturated 0.5 s of the 1.0 s motion'})
    s = summarize(rows)['r-nlc/line']
    assert s['runs'] == 11 and s['failures'] == 1
    assert s['failure_reasons'] == ['saturated 0.5 s of the 1.0 s motion']
    assert s['rms_error_mm'] == {'median': 5.5, 'p90': pytest.approx(9.1)}
    assert s['not_settled'] == 1 and s['settling_time_s']['median'] == pytest.approx(0.2)


def test_paired_comparison_counts_the_robots_where_a_law_is_better():
    def row(i, law, rms, failed=False):
        return {'sample': i, 'controller': law, 'path': 'eight', 'failed': failed,
                'rms_error_mm': rms, 'max_error_mm': 1.0, 'max_oscillation_mm': 1.0,
                'residual_vibration_mm': 1.0}
    rows = [row(0, 'r-nlc', 1.0), row(0, 'nlc', 2.0), row(1, 'r-nlc', 3.0), row(1, 'nlc', 2.0),
            row(2, 'r-nlc', 1.0), row(2, 'nlc', 9.0, failed=True)]
    p = paired(rows)['r-nlc vs nlc/eight']
    assert p['robots'] == 2 and p['rms_error_mm_lower'] == 1 and p['max_error_mm_lower'] == 0


def test_results_of_another_study_or_a_damaged_file_are_refused(tmp_path):
    runs = tmp_path / 'runs.jsonl'
    runs.write_text(json.dumps({'seed': 1, 'sample': 0}) + '\n{"seed": 1, "sam')
    rows, cut = read_rows(runs, 1)
    assert len(rows) == 1 and cut                               # an interrupted last line
    with pytest.raises(StudyError, match='not a row of the study with seed 2'):
        read_rows(runs, 2)
    runs.write_text('garbage\n' + json.dumps({'seed': 1, 'sample': 0}) + '\n')
    with pytest.raises(StudyError, match='line 1 is not JSON'):
        read_rows(runs, 1)
