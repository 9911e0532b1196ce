"""The experiment runner's report of a run (ROS-free): a recording without the goal is said, not
raised; the summary says plainly when the loop missed deadlines, the robot faulted or the loop
went unmeasured."""


def test_a_recording_without_the_goal_is_reported_not_raised(tmp_path, capsys):
    """A goal aborted before its references reached the recorder: the runner says why and
    keeps the file (no traceback, exit code 1)."""
    from rclpy.serialization import serialize_message

    from lambda_bringup.experiment import parse_args, write_report
    from lambda_common.topics import SENSOR_TOPIC
    from lambda_msgs.msg import SensorSample
    from lambda_recording.mcap_writer import McapRecordingWriter
    record = tmp_path / 'aborted.mcap'
    out = McapRecordingWriter(record)
    out.add_topic(SENSOR_TOPIC, 'lambda_msgs/msg/SensorSample')
    out.write(SENSOR_TOPIC, serialize_message(SensorSample()), 1)
    out.close()
    result = {'success': False, 'message': 'goal aborted: state stream lost', 'cpu_percent': {}}
    assert write_report(record, result, parse_args(['--path', 'line', '--lockstep'])) == 1
    err = capsys.readouterr().err
    assert 'no reference samples recorded' in err and 'state stream lost' in err
    assert 'Traceback' not in err and record.exists()
    assert not record.with_suffix('.metrics.json').exists()


def report_with(miss_fraction):
    return {'deployment': 'separate', 'rms_error_mm': 3.7, 'max_error_mm': 14.0,
            'max_oscillation_mm': 1.2, 'residual_vibration_mm': 3.9, 'settling_time_s': 0.42,
            'peak_force_n': 52.0, 'rms_force_n': 12.0, 'saturated_s': 0.0, 'plots': ['run.png'],
            'estimation': {'estimator': 'ekf', 'elastic_rms_mm': 0.15, 'elastic_max_mm': 0.69,
                           'unhealthy_samples': 0},
            'loop_statistics': {'deadline_miss_fraction': miss_fraction, 'steps': 4000,
                                'deadline_misses': int(4000 * miss_fraction),
                                'latency_us': {'p50': 540.0, 'p99': 960.0}},
            'recorder': {'state_counter_gaps': 0, 'reference_samples_missing': 0,
                         'reference_ends_at_rest': True}}


def test_the_summary_says_plainly_when_the_loop_missed_deadlines(tmp_path):
    from lambda_bringup.experiment import parse_args, summary
    args = parse_args(['--path', 'eight'])
    on_time = summary(report_with(0.004), args, tmp_path / 'r.mcap', tmp_path / 'r.json')
    late = summary(report_with(0.48), args, tmp_path / 'r.mcap', tmp_path / 'r.json')
    assert 'deadline misses 0.40 % (16 of 4000)' in on_time and 'WARNING' not in on_time
    assert 'WARNING: the loop missed 48.0 % of its deadlines' in late
    for text in (on_time, late):
        assert 'RMS 3.700 mm' in text and 'elastic error RMS 0.150 mm' in text
        assert len(text.splitlines()) <= 11
    assert '0 samples lost; references whole' in on_time
    lossy = report_with(0.004)
    lossy['recorder'].update(reference_samples_missing=60, reference_ends_at_rest=False)
    text = summary(lossy, args, tmp_path / 'r.mcap', tmp_path / 'r.json')
    assert "60 reference samples missing, cut off before the goal's end" in text


def test_the_summary_says_plainly_when_the_robot_faulted_or_the_loop_is_unmeasured(tmp_path):
    from lambda_bringup.experiment import parse_args, summary
    args = parse_args(['--path', 'eight'])
    faulted = report_with(0.004)
    faulted['robot_fault'] = {'samples': 812, 'after_goal_start_s': 3.2144,
                              'reason': 'limit switch: sled 2 at 0.7003 m left the rail travel'}
    text = summary(faulted, args, tmp_path / 'r.mcap', tmp_path / 'r.json')
    assert ('WARNING: the robot stopped with a fault 3.214 s after the goal started: limit '
            'switch: sled 2' in text)
    unmeasured = report_with(0.0)
    unmeasured['loop_statistics'] = {'deadline_miss_fraction': None}
    text = summary(unmeasured, args, tmp_path / 'r.mcap', tmp_path / 'r.json')
    assert 'WARNING: no loop statistics window reached the recording' in text
    assert 'deadline misses' not in text
    # on simulated time there are no deadlines to miss
    lockstep = summary(unmeasured, parse_args(['--path', 'eight', '--lockstep']),
                       tmp_path / 'r.mcap', tmp_path / 'r.json')
    assert 'WARNING' not in lockstep


def test_lost_data_is_a_warning_and_its_own_exit_code(tmp_path):
    """A recording that lost robot states, reference samples or loop periods: the summary warns,
    and the run ends with EXIT_DATA_LOST although its goal succeeded."""
    from lambda_bringup.experiment import EXIT_DATA_LOST, data_lost, parse_args, summary
    args = parse_args(['--path', 'eight'])
    whole = report_with(0.004)
    assert data_lost(whole) == ''
    assert 'WARNING' not in summary(whole, args, tmp_path / 'r.mcap', tmp_path / 'r.json')
    lossy = report_with(0.004)
    lossy['recorder'].update(state_counter_gaps=12, reference_samples_missing=40)
    lossy['loop_statistics']['records_dropped'] = 3
    assert data_lost(lossy) == ('12 robot states, 40 reference samples, 3 loop periods dropped '
                                'before publishing')
    text = summary(lossy, args, tmp_path / 'r.mcap', tmp_path / 'r.json')
    assert f'WARNING: the recording lost data (12 robot states, 40 reference samples, 3 loop ' \
           f'periods dropped before publishing): the metrics are computed from what arrived; ' \
           f'exit code {EXIT_DATA_LOST}' in text
    assert EXIT_DATA_LOST not in (0, 1, 2)


def test_a_run_that_lost_data_exits_with_its_code(tmp_path, monkeypatch, capsys):
    from lambda_bringup.experiment import EXIT_DATA_LOST, parse_args, write_report
    from lambda_recording import run_analysis
    args = parse_args(['--path', 'eight'])
    for gaps, code in ((0, 0), (7, EXIT_DATA_LOST)):
        report = report_with(0.004)
        report['recorder']['state_counter_gaps'] = gaps
        monkeypatch.setattr(run_analysis, 'analyse_recording', lambda *_, r=report: r)
        result = {'success': True, 'message': '', 'cpu_percent': {}}
        assert write_report(tmp_path / 'run.mcap', result, args) == code
    assert 'the goal succeeded, but the recording lost data (7 robot states)' \
        in capsys.readouterr().err
    failed = {'success': False, 'message': 'path tolerance violated', 'cpu_percent': {}}
    assert write_report(tmp_path / 'run.mcap', failed, args) == 1     # the failure comes first
