"""The loop monitor's figures from a scripted sequence of publishes, commands and latches."""
import pytest

from lambda_hardware.loop_monitor import LoopMonitor


def test_latency_deadline_misses_and_windows():
    m = LoopMonitor(ring=8)
    assert not m.deadline_check(answered=-1, required=0)    # loop not closed yet: no miss
    for k in range(4):
        m.sample_published(k, now=k * 1e-3)
        m.step_done(100e-6)
    assert m.command_received(2, now=2e-3 + 400e-6) == pytest.approx(400e-6)
    assert m.deadline_check(answered=2, required=2) is False
    assert m.deadline_check(answered=2, required=3) is True
    m.overrun(2)
    w = m.take_window()
    assert (w.first_counter, w.last_counter, w.deadline_misses, w.overruns) == (0, 3, 1, 2)
    assert w.latency_us == [pytest.approx(400.0)] and len(w.step_time_us) == 4
    m.sample_published(4, now=4e-3)
    assert m.command_received(4 - 8, now=5e-3) is None      # older than the ring: unknown
    w = m.take_window()
    assert (w.first_counter, w.last_counter, w.latency_us) == (4, 4, [])
    assert (m.total_steps, m.total_deadline_misses, m.total_overruns) == (4, 1, 2)
    m.reset()                                                # robot reset: counter restarts
    assert not m.loop_closed and m.command_received(3, now=1.0) is None


def test_two_windows_merge_into_one_back_to_back():
    from lambda_hardware.loop_monitor import LoopWindow
    a = LoopWindow(0, 99, 2, 3, [10.0], [50.0], {'read': [1.0], 'law': [2.0]}, 1, 40.0)
    b = LoopWindow(100, 199, 1, 0, [20.0], [60.0], {'read': [3.0], 'law': [4.0]}, 0, 45.0)
    m = a.merged(b)
    assert (m.first_counter, m.last_counter, m.overruns, m.deadline_misses, m.dropped) == \
        (0, 199, 3, 3, 1)
    assert m.latency_us == [10.0, 20.0] and m.step_time_us == [50.0, 60.0]
    assert m.phase_us == {'read': [1.0, 3.0], 'law': [2.0, 4.0]}
    assert list(m.phase_us) == ['read', 'law'] and m.thread_cpu_percent == 45.0
