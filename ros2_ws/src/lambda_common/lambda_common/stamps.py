"""Conversion between ROS time stamps (builtin_interfaces/Time) and seconds, one pair for the
whole stack: the integer nanoseconds are rounded (never truncated), so a stamp made from t and
read back gives t to 0.5 ns."""
from __future__ import annotations

from builtin_interfaces.msg import Time


def to_seconds(stamp) -> float:
    """Seconds (float) of a builtin_interfaces/Time (or anything with sec and nanosec)."""
    return stamp.sec + stamp.nanosec * 1e-9


def to_nanoseconds(t: float) -> int:
    """Integer nanoseconds of ``t`` seconds, rounded."""
    return int(round(t * 1e9))


def to_stamp(t: float) -> Time:
    """builtin_interfaces/Time of ``t`` seconds (t >= 0), nanoseconds rounded."""
    sec, nanosec = divmod(to_nanoseconds(t), 1_000_000_000)
    return Time(sec=int(sec), nanosec=int(nanosec))
