"""Loop statistics of recorded windows (the figures over a time range, from known windows) and
the count of samples missing from a recorded series."""
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from lambda_common.stamps import to_stamp
from lambda_msgs.msg import LoopStatistics
from lambda_recording.run_analysis import (
    loop_statistics,
    loop_thread_cpu,
    missing_samples,
    percentiles,
)


def window(t, first, last, latency, misses=0, overruns=0, rejected=0, dropped=0,
           integrate=(200.0, 400.0, 900.0)):
    m = LoopStatistics(first_counter=first, last_counter=last, latency_us=latency,
                       step_time_us=[100.0] * 3, deadline_misses=misses, overruns=overruns,
                       commands_rejected=rejected, dropped=dropped,
                       phase_names=['estimate', 'integrate'], phase_p50_us=[90.0, integrate[0]],
                       phase_p99_us=[120.0, integrate[1]], phase_max_us=[150.0, integrate[2]])
    m.header.stamp = to_stamp(t)
    return m


def test_percentiles_of_nothing_are_none():
    assert percentiles([]) == {'p50': None, 'p99': None, 'p999': None, 'max': None}
    assert percentiles([1.0, 3.0])['p50'] == 2.0


def test_only_windows_inside_the_range_count():
    windows = [window(1.0, 0, 999, [100.0, 300.0], misses=2),
               window(2.0, 1000, 1999, [200.0], misses=1, overruns=4, rejected=3, dropped=5,
                      integrate=(300.0, 800.0, 1200.0)),
               window(3.0, 2000, 2999, [9000.0], misses=50, dropped=7)]
    s = loop_statistics(windows, 0.5, 2.5)
    assert s['windows'] == 2 and s['steps'] == 2000
    assert s['deadline_misses'] == 3 and s['deadline_miss_fraction'] == pytest.approx(0.0015)
    assert s['overruns'] == 4 and s['commands_rejected'] == 3 and s['commands'] == 3
    assert s['latency_us']['max'] == 300.0 and s['latency_us']['p50'] == 200.0
    # records dropped and the phases: the median of the windows' medians, the worst p99 and max
    assert s['records_dropped'] == 5
    assert s['phase_us']['integrate'] == {'p50': 250.0, 'p99_max': 800.0, 'max': 1200.0}
    assert list(s['phase_us']) == ['estimate', 'integrate']
    empty = loop_statistics(windows, 10.0, 11.0)
    assert empty['steps'] == 0 and empty['deadline_miss_fraction'] is None


def test_loop_thread_cpu_from_the_reports_inside_the_range():
    def report(t, cpu=None):
        values = [KeyValue(key='steps', value='5')]
        if cpu is not None:
            values.append(KeyValue(key='loop_thread_cpu_percent', value=f'{cpu:.1f}'))
        m = DiagnosticArray(status=[DiagnosticStatus(name='lambda_control_loop: loop',
                                                     values=values)])
        m.header.stamp = to_stamp(t)
        return 0, m
    reports = [report(1.0, 30.0), report(2.0, 40.0), report(2.5), report(3.0, 99.0)]
    assert loop_thread_cpu(reports, 0.5, 2.5) == pytest.approx(35.0)
    # values that are no number are left out, not raised
    garbled = report(1.5, 0.0)
    garbled[1].status[0].values[-1].value = 'n/a'
    assert loop_thread_cpu([*reports, garbled, report(1.7, math.nan)], 0.5, 2.5) == \
        pytest.approx(35.0)
    # the simulator's reports do not carry it
    assert loop_thread_cpu([report(1.0), report(2.0)]) is None


def test_missing_samples_are_counted_from_the_series_step():
    t = np.arange(400) * 1e-3                        # 20-sample chunks at 1 ms
    assert missing_samples(t) == 0 and missing_samples(t[:1]) == 0
    kept = np.r_[t[:40], t[80:300], t[320:]]          # two chunks, then one, lost
    assert missing_samples(kept) == 60


def test_a_recording_says_which_robot_it_holds(tmp_path):
    """/lambda/robot_parameters, written by the recorder as any topic, is read back as the
    robot the analysis uses; a recording without it is analysed with the default robot and
    says so; a malformed one is refused with the topic named."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from lambda_common.topics import ROBOT_PARAMETERS_TOPIC
    from lambda_dynamics.parameters import default_parameters
    from lambda_recording.mcap_writer import McapRecordingWriter
    from lambda_recording.run_analysis import read_topics, recorded_robot

    def recording(name, *texts):
        path = tmp_path / name
        out = McapRecordingWriter(path)
        out.add_topic(ROBOT_PARAMETERS_TOPIC, 'std_msgs/msg/String')
        for i, text in enumerate(texts):
            out.write(ROBOT_PARAMETERS_TOPIC, serialize_message(String(data=text)), i + 1)
        out.close()
        return path, read_topics(path)

    heavier = default_parameters().with_overrides({'arm1.tip_mass': 0.12})
    path, data = recording('heavier.mcap', heavier.to_json())
    robot, source = recorded_robot(path, data)
    assert source == 'recording' and robot.hash == heavier.hash != default_parameters().hash
    assert robot.data['arm1']['tip_mass'] == 0.12
    path, data = recording('none.mcap')
    robot, source = recorded_robot(path, data)
    assert source == 'default' and robot.hash == default_parameters().hash
    tampered = heavier.to_json().replace('"tip_mass": 0.12', '"tip_mass": 0.13')
    for text, words in ((tampered, 'does not match its data'), ('{}', 'not a robot parameter'),
                        ('[1, 2]', 'not a robot parameter')):
        path, data = recording('bad.mcap', text)
        with pytest.raises(ValueError, match=f'{ROBOT_PARAMETERS_TOPIC}: .*{words}'):
            recorded_robot(path, data)
