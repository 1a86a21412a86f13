"""Header stamps <-> sample indices: sim time is k*dt exactly, in integer nanoseconds."""

from __future__ import annotations

from builtin_interfaces.msg import Time


def stamp_of(t_ns: int, msg: Time | None = None) -> Time:
    """builtin_interfaces/Time of t_ns nanoseconds (filled into `msg` when given: no allocation)."""
    msg = Time() if msg is None else msg
    msg.sec, msg.nanosec = divmod(t_ns, 1_000_000_000)
    return msg


def index_of(stamp: Time, dt_ns: int) -> int:
    """Sample index k of a header stamp k*dt (rounded: a stamp off by < dt/2 is still k)."""
    return index_of_parts(stamp.sec, stamp.nanosec, dt_ns)


def index_of_parts(sec: int, nanosec: int, dt_ns: int) -> int:
    """index_of for a stamp decoded from CDR bytes (wire: sec and nanosec, no message)."""
    return (sec * 1_000_000_000 + nanosec + dt_ns // 2) // dt_ns


__all__ = ["index_of", "index_of_parts", "stamp_of"]
