"""Stamps and seconds convert both ways with rounded nanoseconds."""
import pytest

from lambda_common.stamps import to_nanoseconds, to_seconds, to_stamp


@pytest.mark.parametrize('t', [0.0, 0.001, 1.9999999996, 12.345678901, 1.7e9 + 0.25])
def test_round_trip(t):
    stamp = to_stamp(t)
    assert 0 <= stamp.nanosec < 1_000_000_000
    assert to_seconds(stamp) == pytest.approx(t, abs=1e-9 + 1e-15 * t)


def test_nanoseconds_are_rounded_not_truncated():
    assert to_nanoseconds(0.0029999999999) == 3_000_000
    stamp = to_stamp(1.9999999996)          # rounds up into the next second
    assert (stamp.sec, stamp.nanosec) == (2, 0)
