"""The few CDR facts the recorder needs without deserializing a message."""

from __future__ import annotations

import struct

_LE = struct.Struct("<iI")
_BE = struct.Struct(">iI")


def header_stamp_ns(data: bytes | memoryview) -> int | None:
    """header.stamp in ns of a message whose first field is std_msgs/Header.

    CDR starts with a 4-byte encapsulation header (byte 1: 0/2 big, 1/3 little
    endian); builtin_interfaces/Time (int32 sec, uint32 nanosec) follows at
    offset 4 with no padding. None if the buffer is too short or the stamp is
    negative (not a valid publish time).
    """
    if len(data) < 12:
        return None
    sec, nsec = (_LE if data[1] & 1 else _BE).unpack_from(data, 4)
    stamp = sec * 1_000_000_000 + nsec
    return stamp if stamp >= 0 else None
