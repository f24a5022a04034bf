"""Stamps: ``builtin_interfaces/Time`` ↔ integer nanoseconds ↔ sample index ``k``.

The lockstep graph stamps every message of tick k with the sample time ``t_k = k dt`` in
integer nanoseconds, so ``k = round(t / dt)`` is exact. The one home of these conversions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the message package only where a Time is built: the bag tools import
    from builtin_interfaces.msg import Time  # this module and run without the ROS wheels

__all__ = ["dt_ns", "ns_to_time", "sample_of", "sample_time", "stamp_to_ns"]


def stamp_to_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` (or anything with ``sec``/``nanosec``) → int nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def dt_ns(dt: float) -> int:
    return round(dt * 1e9)


def ns_to_time(ns: int) -> Time:
    from builtin_interfaces.msg import Time

    sec, nsec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def sample_of(t: Time | int, dt: float) -> int:
    """Sample index ``k = round(t / dt)`` of a stamp (or integer nanoseconds)."""
    ns = t if isinstance(t, int) else stamp_to_ns(t)
    return round(ns / dt_ns(dt))


def sample_time(k: int, dt: float) -> Time:
    return ns_to_time(int(k) * dt_ns(dt))
