"""The analysis of recordings from the files' own schemas (no generated message classes): the
decoding against rclpy's, the metrics of a run whose errors are known, what a recording without
a goal, an estimate or loop statistics still gives, the report's figures (one run and runs
overlaid), the tables, and the command's answers to bad input (conftest.py writes the runs)."""
import math
import re

import numpy as np
import pytest

from lambda_common.topics import (
    CONTROLLER_STATUS_TOPIC,
    GROUND_TRUTH_TOPIC,
    REFERENCE_TOPIC,
)
from lambda_recording.mcap_reader import RecordingError, definition_constants, read_messages
from lambda_recording.run_analysis import (
    analyse,
    analyse_recording,
    load_recording,
    model_modes,
    tip_error_spectrum,
)

PNG = b'\x89PNG\r\n\x1a\n'


def test_messages_decode_from_the_files_schemas_as_rclpy_reads_them(recordings):
    """The same fields as rclpy's deserialization of the same bytes, and the constants of
    the recorded definitions as the generated classes declare them."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    from lambda_control.paths import PHASE_MOTION, PHASE_POST, PHASE_PRE, PHASE_STOP
    from lambda_msgs.msg import ControllerStatus, ReferenceChunk, RobotState
    path = recordings['full']
    decoded = read_messages(path, (GROUND_TRUTH_TOPIC, REFERENCE_TOPIC))
    assert not decoded.damage and not decoded.undecodable
    raw = {}
    for topic in (GROUND_TRUTH_TOPIC, REFERENCE_TOPIC):
        with open(path, 'rb') as f:
            raw[topic] = [m.data for _, _, m in make_reader(f).iter_messages(topics=[topic])]
    for topic, cls, names in ((GROUND_TRUTH_TOPIC, RobotState, ('counter', 'sled_position',
                               'joint_angle', 'elastic_position', 'applied_force', 'status')),
                              (REFERENCE_TOPIC, ReferenceChunk, ('goal_id', 'time_offset', 'q',
                               'tip_position', 'n_coordinates'))):
        assert len(decoded.messages[topic]) == len(raw[topic])
        for (_, ours), data in list(zip(decoded.messages[topic], raw[topic]))[::97]:
            theirs = deserialize_message(data, cls)
            assert (ours.header.stamp.sec, ours.header.stamp.nanosec) == \
                (theirs.header.stamp.sec, theirs.header.stamp.nanosec)
            for name in names:
                assert np.array_equal(np.asarray(getattr(ours, name), dtype=float),
                                      np.asarray(getattr(theirs, name), dtype=float)), name
    constants = {t: definition_constants(text) for t, (_, text) in decoded.definitions.items()}
    assert constants[GROUND_TRUTH_TOPIC] == {
        'STATUS_OK': RobotState.STATUS_OK, 'STATUS_WATCHDOG': RobotState.STATUS_WATCHDOG,
        'STATUS_FAULT': RobotState.STATUS_FAULT, 'STATUS_DRIVES_OFF': RobotState.STATUS_DRIVES_OFF}
    assert constants[REFERENCE_TOPIC] == {'PHASE_PRE': PHASE_PRE, 'PHASE_MOTION': PHASE_MOTION,
                                          'PHASE_POST': PHASE_POST, 'PHASE_STOP': PHASE_STOP}
    status = load_recording(path).constants[CONTROLLER_STATUS_TOPIC]
    assert status['MODE_TRACK'] == ControllerStatus.MODE_TRACK and len(status) == 5
    assert definition_constants('string NAME="x"  # c\nfloat64 K=1.5\nbool B=true\n'
                                'int32 H=0x10\nuint8 Z=010\nfloat64 v\n') == \
        {'NAME': 'x', 'K': 1.5, 'B': True, 'H': 16, 'Z': 10}


def test_the_metrics_of_a_run_whose_errors_are_known(recordings):
    """Tip 1 mm off its reference plus a 0.5 mm sine at 28 Hz; the estimate 0.2 mm above the
    true elastic coordinate; the robot, the run's description and the loop taken from the
    recording."""
    run = analyse(load_recording(recordings['full']))
    k = np.arange(500, 2000)                    # the motion's samples (conftest: 0.5 s, 1.5 s)
    expected = np.sqrt(np.mean((1.0 + 0.5 * np.sin(2 * math.pi * 28.0 * 1e-3 * k)) ** 2))
    r = run.report
    assert r['rms_error_mm'] == pytest.approx(expected, rel=1e-6)
    assert r['max_error_mm'] == pytest.approx(1.5, abs=1e-3)
    assert r['estimation']['elastic_rms_mm'] == pytest.approx(0.2, rel=1e-6)
    assert r['estimation']['samples'] == 300 and run.elastic.shape == (300, 3)
    assert r['robot']['from'] == 'recording' and run.recording.robot.force_limit == 45.0
    assert run.label == {'path': 'line', 'controller': 'r-nlc', 'estimator': 'ekf',
                         'deployment': 'loop', 'plant': 'ffrf', 'clock': 'lockstep'}
    assert r['loop_statistics']['windows'] == 2 and r['loop_statistics']['deadline_misses'] == 5
    assert run.time_origin_ns == 100_000_000_000 and run.missing == {} and r['notes'] == []
    # the strict entry of the experiment runner: the same numbers
    strict = analyse_recording(recordings['full'], plot=False)
    assert {k: strict[k] for k in ('rms_error_mm', 'max_oscillation_mm', 'estimation')} == \
        {k: r[k] for k in ('rms_error_mm', 'max_oscillation_mm', 'estimation')}
    # the spectrum shows the sine where it is, at its amplitude; the model's first mode
    f, amplitude = tip_error_spectrum(run.tracking)
    peak = np.argmax(np.where(f > 10.0, amplitude, 0.0))
    assert f[peak] == pytest.approx(28.0, abs=1.0)
    assert 1e3 * amplitude[peak] == pytest.approx(0.5, rel=0.1)
    assert model_modes(run.recording.robot)[0] == pytest.approx(1.797, abs=0.01)


def test_a_recording_without_a_goal_or_an_estimate_gives_what_it_has(recordings):
    no_goal = analyse(load_recording(recordings['no_goal']))
    assert no_goal.missing == {'tracking': f"{recordings['no_goal']}: no reference samples "
                                           'recorded'}
    assert 'rms_error_mm' not in no_goal.report and no_goal.tracking is None
    # the estimate over the whole recording, the loop over every window
    assert no_goal.report['estimation']['elastic_rms_mm'] == pytest.approx(0.2, rel=1e-6)
    assert no_goal.report['loop_statistics']['windows'] == 3
    assert no_goal.time_origin_ns == 100_000_000_000            # the first state
    with pytest.raises(ValueError, match='no reference samples recorded'):
        analyse_recording(recordings['no_goal'], plot=False)
    plain = analyse(load_recording(recordings['plain']))
    assert plain.missing == {'estimation': 'no /lambda/estimate recorded'}
    assert plain.report['rms_error_mm'] == pytest.approx(2.03, abs=0.01)
    assert plain.label == {'path': '', 'controller': 'nlc', 'estimator': 'ekf',
                           'deployment': 'loop', 'plant': '', 'clock': ''}
    assert plain.report['robot']['from'] == 'recording' and plain.report['run'] == {}


@pytest.mark.slow
def test_the_report_of_one_run_titles_and_labels_every_figure(recordings, tmp_path):
    from lambda_recording.report import FIGURES, label_text, write_report
    run = analyse(load_recording(recordings['full']))
    report = write_report([run], tmp_path / 'r.png')
    assert report.made == [title for title, _ in FIGURES] and not report.skipped
    assert report.path.read_bytes()[:8] == PNG
    name = label_text(run.label)
    assert name == 'line, r-nlc (ekf), loop deployment, ffrf plant, lockstep'
    for ax, (title, _) in zip(report.figure.axes, FIGURES):
        assert ax.get_title() == f'{title}\n{name}'
        for text in (ax.get_xlabel(), ax.get_ylabel()):      # a unit in every axis label
            assert re.search(r'\(.+\)$', text), text
    legends = {title: [t.get_text() for t in ax.get_legend().get_texts()]
               for ax, (title, _) in zip(report.figure.axes, FIGURES) if ax.get_legend()}
    assert 'force limit +-45 N' in legends['sled forces and the force limit']
    assert 'oscillation metric band' in \
        legends["tip error spectrum, the plant model's modes marked"]
    assert {'pre-actuation', 'motion', 'post-actuation'} <= set(
        legends['tip error over time, phases of the path shaded'])
    modes = report.figure.axes[8]
    assert [t.get_text() for t in modes.get_yticklabels()] == \
        ['HOLD', 'TRACK', 'STOPPED', 'CALIBRATE', 'INACTIVE']


@pytest.mark.slow
def test_a_figure_a_recording_has_no_topics_for_is_left_out_with_a_note(recordings, tmp_path):
    from lambda_recording.report import write_report
    report = write_report([analyse(load_recording(recordings['no_goal']))], tmp_path / 'r.png')
    assert set(report.skipped) == {'tip path vs reference',
                                   'tip error over time, phases of the path shaded',
                                   "tip error spectrum, the plant model's modes marked"}
    assert all('no reference samples recorded' in why for why in report.skipped.values())
    assert len(report.made) == 6 and report.path.read_bytes()[:8] == PNG
    texts = [t.get_text() for t in report.figure.axes[0].texts]
    assert texts and texts[0].startswith('not drawn:\n') and 'no reference' in texts[0]


@pytest.mark.slow
def test_overlaid_runs_share_one_report(recordings, tmp_path):
    """Two runs, one page: every figure names both; what one of them lacks is noted and the
    other's curves are still drawn."""
    from lambda_recording.report import label_text, write_report
    runs = [analyse(load_recording(recordings[name])) for name in ('full', 'plain')]
    report = write_report(runs, tmp_path / 'both.png')
    assert len(report.made) == 9 and not report.skipped
    for ax in report.figure.axes:
        assert all(f'{n}: {label_text(r.label)}' in ax.get_title()
                   for n, r in zip(('full', 'plain'), runs))
    path_legend = [t.get_text() for t in report.figure.axes[0].get_legend().get_texts()]
    assert path_legend == ['full reference', 'full tip (ground truth)', 'plain reference',
                           'plain tip (ground truth)']
    assert 'elastic coordinate e1: true vs estimated: plain: no /lambda/estimate recorded' \
        in report.notes
    assert 'deadline misses over time: plain: no /lambda/loop_statistics window recorded' \
        in report.notes
    assert report.figure.get_suptitle().startswith('2 runs overlaid: full.mcap, plain.mcap')


@pytest.mark.slow
def test_tables_match_the_recording(recordings, tmp_path):
    """One row per message (per reference sample), the columns the message definitions'
    fields, every table on one time origin; CSV and Parquet hold the same."""
    import pandas as pd

    from lambda_recording.export import tables, write_tables
    run = analyse(load_recording(recordings['full']))
    t = tables(run)
    assert set(t) == {'states', 'commands', 'estimates', 'references', 'tracking'}
    assert list(t['states'].columns) == [
        't_s', 'log_time_ns', 'stamp_ns', 'counter', 'sled_position_1', 'sled_position_2',
        'sled_velocity_1', 'sled_velocity_2', 'joint_angle_1', 'joint_angle_2', 'joint_rate_1',
        'joint_rate_2', 'elastic_position_1', 'elastic_velocity_1', 'elastic_arm_1',
        'tip_position_x', 'tip_position_y', 'tip_position_z', 'tip_velocity_x',
        'tip_velocity_y', 'tip_velocity_z', 'applied_force_1', 'applied_force_2', 'status']
    assert list(t['commands'].columns) == ['t_s', 'log_time_ns', 'stamp_ns', 'state_counter',
                                           'force_1', 'force_2']
    assert len(t['states']) == len(t['commands']) == 3000 and len(t['estimates']) == 300
    assert len(t['references']) == 3000 and t['references']['q_3'].eq(0.0).all()
    assert list(t['references'].columns[:6]) == ['t_s', 'goal_id', 'phase', 'q_1', 'q_2', 'q_3']
    # one time origin: the reference's first sample is the first state's instant
    assert t['states']['t_s'].iloc[0] == t['references']['t_s'].iloc[0] == 0.0
    assert t['states']['t_s'].iloc[1234] == pytest.approx(1.234, abs=1e-12)
    tracking = t['tracking']
    assert tracking['tip_error'].max() == pytest.approx(1.5e-3, abs=1e-6)
    assert np.array_equal(tracking['counter'], t['states']['counter'][:len(tracking)])
    for fmt, read in (('csv', pd.read_csv), ('parquet', pd.read_parquet)):
        files = write_tables(run, tmp_path / fmt, fmt)
        assert [f.name for f in files] == [f'full.{name}.{fmt}' for name in t]
        for name, f in zip(t, files):
            back = read(f)
            assert list(back.columns) == list(t[name].columns) and len(back) == len(t[name])
            assert np.allclose(back['t_s'], t[name]['t_s'], rtol=0, atol=1e-12)


def test_bad_input_is_refused_clearly(recordings, tmp_path, capsys):
    """A missing file, a folder, a file that is no MCAP: exit code 1, one line naming it, no
    traceback, nothing written; with one bad run among several nothing is written either. A
    truncated recording is analysed up to the damage, with a note."""
    from lambda_recording.analyse import main
    text = tmp_path / 'notes.mcap'
    text.write_text('not a recording\n')
    out = tmp_path / 'out'
    for args, words in (([str(tmp_path / 'missing.mcap')], 'no such file'),
                        ([str(tmp_path)], 'not a file'),
                        ([str(text)], 'not an MCAP file'),
                        ([str(recordings['full']), str(text)], 'not an MCAP file')):
        assert main([*args, '--out', str(out), '--csv', str(out)]) == 1
        err = capsys.readouterr().err
        assert words in err and 'nothing written' in err and 'Traceback' not in err
        assert not out.exists()
    for read_error in ((tmp_path / 'missing.mcap'), text):
        with pytest.raises(RecordingError):
            read_messages(read_error)
    # another stack's messages under this stack's topic names
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from lambda_recording.mcap_writer import McapRecordingWriter
    foreign = McapRecordingWriter(tmp_path / 'foreign.mcap')
    foreign.add_topic(GROUND_TRUTH_TOPIC, 'std_msgs/msg/String')
    foreign.write(GROUND_TRUTH_TOPIC, serialize_message(String(data='x')), 1)
    foreign.close()
    assert main([str(tmp_path / 'foreign.mcap'), '--out', str(out)]) == 1
    err = capsys.readouterr().err
    assert 'its messages are not what this stack records' in err and 'Traceback' not in err
    robot = tmp_path / 'robot.yaml'
    robot.write_text('sleds: 1\n')
    assert main([str(recordings['full']), '--robot', str(robot), '--out', str(out)]) == 1
    assert '--robot' in capsys.readouterr().err and not out.exists()
    with pytest.raises(SystemExit) as exit_info:
        main(['--csv'])
    assert exit_info.value.code == 2
    capsys.readouterr()
    data = recordings['full'].read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    recorded = read_messages(cut, (GROUND_TRUTH_TOPIC,))
    assert recorded.damage and 0 < len(recorded.messages[GROUND_TRUTH_TOPIC]) < 3000
    assert main([str(cut), '--out', str(out), '--no-report']) == 0
    assert 'the file is damaged' in capsys.readouterr().out
    assert (out / 'cut.analysis.json').is_file()


@pytest.mark.slow
def test_the_command_writes_metrics_report_and_tables(recordings, tmp_path, capsys):
    import json

    from lambda_recording.analyse import main
    out = tmp_path / 'out'
    assert main([str(recordings['full']), str(recordings['plain']), '--out', str(out),
                 '--csv', str(out / 'csv'), '--parquet', str(out / 'pq')]) == 0
    text = capsys.readouterr().out
    assert f"report {out / 'full+plain.report.png'}: 9 of 9 figures" in text
    assert (out / 'full+plain.report.png').read_bytes()[:8] == PNG
    metrics = json.loads((out / 'full.analysis.json').read_text())
    assert metrics['rms_error_mm'] == pytest.approx(1.0607, abs=1e-4)
    assert metrics['label']['path'] == 'line'
    assert sorted(p.name for p in (out / 'csv').iterdir()) == sorted(
        [f'full.{n}.csv' for n in ('states', 'commands', 'estimates', 'references', 'tracking')]
        + [f'plain.{n}.csv' for n in ('states', 'commands', 'references', 'tracking')])
    assert len(list((out / 'pq').iterdir())) == 9
