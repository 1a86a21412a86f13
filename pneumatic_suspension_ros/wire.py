"""CDR bytes of the per-tick loop messages, without rclpy: encode by patching, decode by offset.

Why: at 1 kHz, rclpy's message objects cost a conversion each way on every
hop (Python object <-> C struct <-> CDR). With a raw subscription
(`create_subscription(..., raw=True)`) and `Publisher.publish(bytes)` a node
moves CDR bytes itself; this module makes those bytes:

    sprung_accel        sensor_msgs/Imu          ImuEncoder / decode_imu
    valve_voltage       sensor_msgs/JointState   JointStateEncoder / decode_joint_state
    road_height,        geometry_msgs/           PointStampedEncoder / decode_point_stamped
    sprung_displacement   PointStamped

An encoder builds the whole message once, for the node's configured
frame_id, as a bytearray template (what the node sends today: for Imu the
default orientation w = 1 and orientation_covariance[0] =
angular_velocity_covariance[0] = -1; for JointState one name and one effort,
no position or velocity); `encode()` patches only header.stamp and the one
float64 at fixed offsets with struct.pack_into and returns bytes (publish()
takes bytes, not a bytearray).

A decoder reads only header.stamp and the one value. A peer's frame_id (and a
JointState's names, positions and velocities) may have any length, so the
offsets are computed from the lengths in the bytes, never assumed. Anything
that is not this layout in plain little-endian CDR raises ValueError naming
what is wrong: another encapsulation, a buffer too short for the lengths it
declares, a string without its NUL. Bytes after the last field are ignored, as
Fast CDR ignores them (rmw_serialize's own output of a JointState carries 8).

Padding bytes are written as zeros, as Fast DDS puts the message on the wire;
rclpy.serialization.serialize_message leaves them uninitialized.

Layout facts (XCDR1 / plain CDR, what rmw_fastrtps uses): a 4-byte
encapsulation header (0x00 0x01 = CDR little endian, 2 option bytes), then
each primitive aligned to its own size relative to the byte after that header;
a string is a uint32 length counting the NUL, its bytes and the NUL; a
sequence is a uint32 count, then its elements (aligned only when there are
any).
"""

from __future__ import annotations

import math
import struct

__all__ = [
    "CDR_LE",
    "ImuEncoder",
    "JointStateEncoder",
    "PointStampedEncoder",
    "decode_imu",
    "decode_joint_state",
    "decode_point_stamped",
]

#: encapsulation header of plain CDR, little endian (the only one accepted)
CDR_LE = b"\x00\x01"
_HEADER = 4  # encapsulation bytes before the CDR body
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: int32 sec, uint32 nanosec
_STAMP_LEN = struct.Struct("<iII")  # ... and the frame_id length after it
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")

# sensor_msgs/Imu after its header, in float64s: orientation (4),
# orientation_covariance (9), angular_velocity (3), angular_velocity_covariance (9),
# linear_acceleration (3), linear_acceleration_covariance (9)
_IMU_DOUBLES = 37
_IMU_Z = (4 + 9 + 3 + 9 + 2) * 8  # linear_acceleration.z, from the first float64
_POINT_DOUBLES = 3  # geometry_msgs/Point x, y, z
_POINT_Z = 2 * 8


class _CdrWriter:
    """A little-endian CDR body being built; records where the padding went."""

    def __init__(self) -> None:
        self.buf = bytearray(CDR_LE + b"\x00\x00")
        self.padding: list[int] = []

    def align(self, size: int) -> None:
        while (len(self.buf) - _HEADER) % size:
            self.padding.append(len(self.buf))
            self.buf.append(0)

    def u32(self, value: int) -> int:
        self.align(4)
        at = len(self.buf)
        self.buf += _U32.pack(value)
        return at

    def stamp(self) -> int:
        self.align(4)
        at = len(self.buf)
        self.buf += _STAMP.pack(0, 0)
        return at

    def f64(self, value: float) -> int:
        self.align(8)
        at = len(self.buf)
        self.buf += _F64.pack(value)
        return at

    def string(self, text: str, what: str) -> None:
        if not isinstance(text, str):
            raise ValueError(f"{what} {text!r}: not a string")
        data = text.encode("utf-8")
        if b"\x00" in data:
            raise ValueError(f"{what} {text!r}: contains a NUL character")
        self.u32(len(data) + 1)
        self.buf += data + b"\x00"

    def header(self, frame_id: str) -> int:
        """std_msgs/Header; the offset of its stamp."""
        at = self.stamp()
        self.string(frame_id, "frame_id")
        return at


class _Encoder:
    """A template message with one stamp and one float64 to patch per tick."""

    _stamp_at: int
    _value_at: int
    template: bytearray
    padding: tuple[int, ...]

    def _finish(self, w: _CdrWriter, stamp_at: int, value_at: int) -> None:
        self.template = w.buf
        self.padding = tuple(w.padding)  # offsets of padding bytes (zeros), for tests
        self._stamp_at = stamp_at
        self._value_at = value_at

    def encode(self, sec: int, nanosec: int, value: float) -> bytes:
        """The message stamped sec.nanosec carrying value, as CDR bytes to publish."""
        buf = self.template
        try:
            _STAMP.pack_into(buf, self._stamp_at, sec, nanosec)
            _F64.pack_into(buf, self._value_at, value)
        except struct.error as exc:
            raise ValueError(f"{type(self).__name__}.encode(sec={sec!r}, nanosec={nanosec!r}, "
                             f"value={value!r}): sec must be an int32, nanosec a uint32 and "
                             f"value a float ({exc})") from None
        return bytes(buf)

    def __len__(self) -> int:
        return len(self.template)


class ImuEncoder(_Encoder):
    """sensor_msgs/Imu with only header.stamp and linear_acceleration.z set per tick.

    The rest as the plant sends it: orientation (0, 0, 0, 1) (the message
    default), orientation_covariance[0] = angular_velocity_covariance[0] = -1
    (no estimate of either), everything else 0.
    """

    def __init__(self, frame_id: str) -> None:
        w = _CdrWriter()
        stamp_at = w.header(frame_id)
        for v in (0.0, 0.0, 0.0, 1.0):           # orientation x, y, z, w
            w.f64(v)
        for i in range(9):                        # orientation_covariance
            w.f64(-1.0 if i == 0 else 0.0)
        for _ in range(3):                        # angular_velocity
            w.f64(0.0)
        for i in range(9):                        # angular_velocity_covariance
            w.f64(-1.0 if i == 0 else 0.0)
        w.f64(0.0)                                # linear_acceleration x, y
        w.f64(0.0)
        value_at = w.f64(0.0)                     # linear_acceleration.z
        for _ in range(9):                        # linear_acceleration_covariance
            w.f64(0.0)
        self._finish(w, stamp_at, value_at)


class PointStampedEncoder(_Encoder):
    """geometry_msgs/PointStamped with header.stamp and point.z set per tick (x = y = 0)."""

    def __init__(self, frame_id: str) -> None:
        w = _CdrWriter()
        stamp_at = w.header(frame_id)
        w.f64(0.0)
        w.f64(0.0)
        value_at = w.f64(0.0)
        self._finish(w, stamp_at, value_at)


class JointStateEncoder(_Encoder):
    """sensor_msgs/JointState: name = [name], effort = [value], no position or velocity.

    The controller's valve_voltage: frame_id "" and name "servo_valve" by default.
    """

    def __init__(self, frame_id: str = "", name: str = "servo_valve") -> None:
        w = _CdrWriter()
        stamp_at = w.header(frame_id)
        w.u32(1)
        w.string(name, "joint name")
        w.u32(0)                                  # position
        w.u32(0)                                  # velocity
        w.u32(1)                                  # effort
        value_at = w.f64(0.0)
        self._finish(w, stamp_at, value_at)


# -- decoding ------------------------------------------------------------------------
def _check(data: bytes | bytearray | memoryview, what: str) -> None:
    if len(data) < _HEADER + 12 or data[0:2] != CDR_LE:
        head = bytes(data[:4]).hex(" ")
        if len(data) < _HEADER + 12:
            raise ValueError(f"{what}: {len(data)} bytes ({head}) is too short for a header")
        raise ValueError(f"{what}: encapsulation {head} is not plain CDR little endian "
                         f"(00 01 ..)")


def _short(what: str, need: int, data: bytes | bytearray | memoryview, field: str) -> ValueError:
    return ValueError(f"{what}: {len(data)} bytes, but {field} needs {need}")


def _after_header(data: bytes | bytearray | memoryview, what: str) -> tuple[int, int, int]:
    """(sec, nanosec, offset after frame_id) of a message that starts with std_msgs/Header."""
    _check(data, what)
    sec, nanosec, n = _STAMP_LEN.unpack_from(data, _HEADER)
    end = _HEADER + 12 + n
    if n < 1 or end > len(data):
        raise ValueError(f"{what}: frame_id length {n} does not fit in {len(data)} bytes"
                         if n else f"{what}: frame_id length 0 (a CDR string counts its NUL)")
    if data[end - 1] != 0:
        raise ValueError(f"{what}: frame_id of length {n} does not end in NUL")
    return sec, nanosec, end


def _align8(offset: int) -> int:
    return offset + (-(offset - _HEADER) & 7)


def decode_imu(data: bytes | bytearray | memoryview) -> tuple[int, int, float]:
    """(header.stamp.sec, header.stamp.nanosec, linear_acceleration.z) of a sensor_msgs/Imu."""
    sec, nanosec, end = _after_header(data, "sensor_msgs/Imu")
    first = _align8(end)
    if first + _IMU_DOUBLES * 8 > len(data):
        raise _short("sensor_msgs/Imu", first + _IMU_DOUBLES * 8, data, "the body")
    return sec, nanosec, _F64.unpack_from(data, first + _IMU_Z)[0]


def decode_point_stamped(data: bytes | bytearray | memoryview) -> tuple[int, int, float]:
    """(header.stamp.sec, header.stamp.nanosec, point.z) of a geometry_msgs/PointStamped."""
    sec, nanosec, end = _after_header(data, "geometry_msgs/PointStamped")
    first = _align8(end)
    if first + _POINT_DOUBLES * 8 > len(data):
        raise _short("geometry_msgs/PointStamped", first + _POINT_DOUBLES * 8, data, "point")
    return sec, nanosec, _F64.unpack_from(data, first + _POINT_Z)[0]


def decode_joint_state(data: bytes | bytearray | memoryview) -> tuple[int, int, float]:
    """(header.stamp.sec, header.stamp.nanosec, effort[0]) of a sensor_msgs/JointState.

    effort[0] is NaN when effort is empty (a value the valve gate refuses,
    as the plant treats such a message today). Any number of names,
    positions and velocities is walked over.
    """
    sec, nanosec, (_, _, effort) = joint_state_heads(data)
    return sec, nanosec, math.nan if effort is None else effort


def joint_state_heads(data: bytes | bytearray | memoryview
                      ) -> tuple[int, int, tuple[float | None, float | None, float | None]]:
    """(sec, nanosec, (position[0], velocity[0], effort[0])) of a sensor_msgs/JointState.

    An empty array gives None. Any number of names and values is walked
    over; a message cut short or a name without its NUL is a ValueError
    naming the field.
    """
    what = "sensor_msgs/JointState"
    sec, nanosec, at = _after_header(data, what)
    size = len(data)
    at += -(at - _HEADER) & 3
    if at + 4 > size:
        raise _short(what, at + 4, data, "the name count")
    names = _U32.unpack_from(data, at)[0]
    at += 4
    for i in range(names):
        at += -(at - _HEADER) & 3
        if at + 4 > size:
            raise _short(what, at + 4, data, f"the length of name[{i}] (of {names})")
        n = _U32.unpack_from(data, at)[0]
        at += 4 + n
        if n < 1 or at > size or data[at - 1] != 0:
            raise ValueError(f"{what}: name[{i}] (of {names}) of length {n} is not a "
                             f"NUL-terminated string inside {size} bytes")
    heads: list[float | None] = []
    for field in ("position", "velocity", "effort"):
        at += -(at - _HEADER) & 3
        if at + 4 > size:
            raise _short(what, at + 4, data, f"the {field} count")
        count = _U32.unpack_from(data, at)[0]
        at += 4
        if count:
            at = _align8(at)
            if at + 8 * count > size:
                raise _short(what, at + 8 * count, data, f"{count} {field} values")
            heads.append(_F64.unpack_from(data, at)[0])
            at += 8 * count
        else:
            heads.append(None)
    return sec, nanosec, (heads[0], heads[1], heads[2])
