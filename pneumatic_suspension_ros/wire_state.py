"""CDR bytes of the plant's other per-tick messages: many-valued JointState, FluidPressure.

Why: pneumatic_suspension_ros.wire covers the loop's one-value messages. The
plant also sends suspension_state (a JointState naming every PlantSample
field: rclpy converts 18 name strings and the position array on every
publish), actuator_state (a JointState with one position, velocity and
effort) and air_spring_pressure (FluidPressure). As in wire.py, each
encoder builds the message once as a template (names and frame_id fixed)
and encode() patches header.stamp and the float64 values in place with
struct.pack_into; the result is what rclpy's serialize_message gives for
the same message, but with zero padding bytes. Plain Python, no ROS.

    JointStateArrayEncoder(frame_id, names, n_position, n_velocity, n_effort)
        .encode(sec, nanosec, values)   values: position + velocity + effort
    FluidPressureEncoder(frame_id).encode(sec, nanosec, pressure)   variance 0
    decode_joint_state_heads(data) -> (sec, nanosec, (position[0], velocity[0], effort[0]))
        what the controller reads of actuator_state (None for an empty array)
    JointStatePositions().decode(data) -> (sec, nanosec, names, positions)
        what rms_metrics reads of suspension_state (names parsed once per layout)
    decode_point_stamped_xyz(data) -> (sec, nanosec, (x, y, z))     rig_adapter's ride height
    decode_fluid_pressure(data) -> (sec, nanosec, fluid_pressure)   rig_adapter's dP
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from .wire import (
    _F64,
    _HEADER,
    _STAMP,
    _U32,
    _after_header,
    _align8,
    _CdrWriter,
    _Encoder,
    _short,
    joint_state_heads,
)

__all__ = ["FluidPressureEncoder", "JointStateArrayEncoder", "JointStatePositions",
           "decode_fluid_pressure",
           "decode_joint_state_heads", "decode_point_stamped_xyz"]

_XYZ = struct.Struct("<3d")


class JointStateArrayEncoder:
    """sensor_msgs/JointState with fixed names and fixed-length position/velocity/effort."""

    def __init__(self, frame_id: str, names: Sequence[str], n_position: int,
                 n_velocity: int = 0, n_effort: int = 0) -> None:
        counts = (n_position, n_velocity, n_effort)
        for what, n in zip(("position", "velocity", "effort"), counts):
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise ValueError(f"JointStateArrayEncoder: {what} count {n!r} is not an "
                                 f"integer >= 0")
        w = _CdrWriter()
        self._stamp_at = w.header(frame_id)
        w.u32(len(names))
        for i, name in enumerate(names):
            w.string(name, f"joint name[{i}]")
        self._arrays: list[tuple[struct.Struct, int, int, int]] = []
        start = 0
        for n in counts:
            w.u32(n)
            if n:
                at = w.f64(0.0)
                for _ in range(n - 1):
                    w.f64(0.0)
                self._arrays.append((struct.Struct(f"<{n}d"), at, start, start + n))
            start += n
        self.size = start  # how many values encode() takes
        self.template = w.buf
        self.padding = tuple(w.padding)
        self._single = self._arrays[0] if len(self._arrays) == 1 else None

    def encode(self, sec: int, nanosec: int, values: Sequence[float]) -> bytes:
        """The message stamped sec.nanosec: values = position + velocity + effort, in order."""
        buf = self.template
        if len(values) != self.size:
            raise ValueError(f"JointStateArrayEncoder.encode: {len(values)} values, "
                             f"expected {self.size} (position + velocity + effort)")
        try:
            _STAMP.pack_into(buf, self._stamp_at, sec, nanosec)
            single = self._single
            if single is not None:
                single[0].pack_into(buf, single[1], *values)
            else:
                for packer, at, lo, hi in self._arrays:
                    packer.pack_into(buf, at, *values[lo:hi])
        except struct.error as exc:
            raise ValueError(f"JointStateArrayEncoder.encode(sec={sec!r}, nanosec={nanosec!r}): "
                             f"sec must be an int32, nanosec a uint32 and the values floats "
                             f"({exc})") from None
        return bytes(buf)

    def __len__(self) -> int:
        return len(self.template)


class FluidPressureEncoder(_Encoder):
    """sensor_msgs/FluidPressure: header.stamp and fluid_pressure per tick, variance 0."""

    def __init__(self, frame_id: str) -> None:
        w = _CdrWriter()
        stamp_at = w.header(frame_id)
        value_at = w.f64(0.0)   # fluid_pressure, Pa
        w.f64(0.0)              # variance (unknown)
        self._finish(w, stamp_at, value_at)


#: (sec, nanosec, (position[0], velocity[0], effort[0])) of a sensor_msgs/JointState.
#: Why: the laws that read actuator_state use the first position (travel), velocity (its
#: rate) and effort (force) of the plant's one-joint message; the controller takes it raw
#: and reads just those. An empty array gives None (not this layout: the caller refuses the
#: reading); errors as wire.decode_joint_state's. The walk is wire's (one for both), named
#: here without a wrapper call on the controller's per-sample path.
decode_joint_state_heads = joint_state_heads


class JointStatePositions:
    """(sec, nanosec, names, positions) of sensor_msgs/JointState bytes; velocity and
    effort are not read.

    Why a class: rms_metrics reads the plant's suspension_state, 18 names and
    18 positions, every tick; rclpy's deserialization builds 18 strings and a
    message each time. Here the name block is walked once and kept with its
    bytes: a message whose name block is those same bytes has the same names
    and positions at the same offset, so only the stamp and one unpack remain.
    A message cut short or a name without its NUL is a ValueError naming the
    field (wire.joint_state_heads walks a new layout).
    """

    _WHAT = "sensor_msgs/JointState"

    def __init__(self) -> None:
        self._start = -1                 # where the name block starts
        self._block = b""                # its bytes: name count, lengths, names
        self._names: tuple[str, ...] = ()

    def decode(self, data: bytes | bytearray | memoryview
               ) -> tuple[int, int, tuple[str, ...], tuple[float, ...]]:
        sec, nanosec, at = _after_header(data, self._WHAT)
        start = at + (-(at - _HEADER) & 3)
        block = self._block
        if start != self._start or data[start:start + len(block)] != block:
            self._learn(data, start)
            block = self._block
        at = start + len(block)
        at += -(at - _HEADER) & 3
        size = len(data)
        if at + 4 > size:
            raise _short(self._WHAT, at + 4, data, "the position count")
        count = _U32.unpack_from(data, at)[0]
        at += 4
        if not count:
            return sec, nanosec, self._names, ()
        at = _align8(at)
        if at + 8 * count > size:
            raise _short(self._WHAT, at + 8 * count, data, f"{count} position values")
        return sec, nanosec, self._names, struct.unpack_from(f"<{count}d", data, at)

    def _learn(self, data: bytes | bytearray | memoryview, start: int) -> None:
        joint_state_heads(data)  # the whole layout is valid, or a ValueError naming why
        at, names = start + 4, []
        for _ in range(_U32.unpack_from(data, start)[0]):
            at += -(at - _HEADER) & 3
            n = _U32.unpack_from(data, at)[0]
            names.append(bytes(data[at + 4:at + 3 + n]).decode("utf-8", "replace"))
            at += 4 + n
        self._start, self._block, self._names = start, bytes(data[start:at]), tuple(names)


def decode_point_stamped_xyz(data: bytes | bytearray | memoryview
                             ) -> tuple[int, int, tuple[float, float, float]]:
    """(sec, nanosec, (point.x, point.y, point.z)) of a geometry_msgs/PointStamped.

    Why: rig_adapter maps a rig's sensor on any axis (ride height), so it
    needs all three; wire.decode_point_stamped reads z only.
    """
    what = "geometry_msgs/PointStamped"
    sec, nanosec, end = _after_header(data, what)
    first = _align8(end)
    if first + 24 > len(data):
        raise _short(what, first + 24, data, "point")
    return sec, nanosec, _XYZ.unpack_from(data, first)


def decode_fluid_pressure(data: bytes | bytearray | memoryview) -> tuple[int, int, float]:
    """(sec, nanosec, fluid_pressure) of a sensor_msgs/FluidPressure (variance not read)."""
    what = "sensor_msgs/FluidPressure"
    sec, nanosec, end = _after_header(data, what)
    first = _align8(end)
    if first + 16 > len(data):
        raise _short(what, first + 16, data, "fluid_pressure and variance")
    return sec, nanosec, _F64.unpack_from(data, first)[0]
