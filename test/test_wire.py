"""pneumatic_suspension_ros.wire: its bytes are rclpy's, its decoders read rclpy's bytes.

Three references: rclpy.serialization.serialize_message (equal but for its
uninitialized padding and, for JointState, the slack of its size estimate),
deserialize_message (our bytes parse to exactly the message), and the bytes
a raw subscription receives when a publisher sends the message object over
Fast DDS (equal, byte for byte).
"""

from __future__ import annotations

import math
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import import_rclpy  # noqa: E402

rclpy = import_rclpy()

from geometry_msgs.msg import PointStamped  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402

from pneumatic_suspension_ros import wire  # noqa: E402

STAMPS = [(0, 0), (1, 999_999_999), (2**31 - 1, 2**32 - 1), (-(2**31), 0), (-1, 5),
          (1_000_000, 123), (1_765_000_000, 500_000_000)]
VALUES = [0.0, -0.0, 1.5, -9.81, 1e300, -5e-324, 2.0**-1074, math.inf, -math.inf, math.nan]
FRAMES = ["sprung_mass", "", "a", "ab", "abc", "abcd", "road", "abcdefg", "abcdefgh",
          "übung/日本", "x" * 101]


def imu(frame: str, sec: int, nanosec: int, z: float) -> Imu:
    """The plant's sprung_accel (nodes/plant.py)."""
    m = Imu()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.orientation_covariance[0] = -1.0
    m.angular_velocity_covariance[0] = -1.0
    m.linear_acceleration.z = z
    return m


def joint_state(frame: str, sec: int, nanosec: int, u: float, name: str = "servo_valve"
                ) -> JointState:
    """The controller's valve_voltage (nodes/pi_controller.py)."""
    m = JointState()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.name = [name]
    m.effort = [u]
    return m


def point(frame: str, sec: int, nanosec: int, z: float) -> PointStamped:
    m = PointStamped()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.point.z = z
    return m


CASES = [  # (encoder class, message builder, decoder, ROS type, exact length)
    (wire.ImuEncoder, imu, wire.decode_imu, Imu, True),
    (wire.PointStampedEncoder, point, wire.decode_point_stamped, PointStamped, True),
    (wire.JointStateEncoder, joint_state, wire.decode_joint_state, JointState, False),
]
IDS = ["Imu", "PointStamped", "JointState"]


def assert_same_bytes(ours: bytes, theirs: bytes, padding: tuple[int, ...], exact: bool) -> None:
    """Equal except at our (zero) padding bytes; JointState: theirs may have a tail."""
    if exact:
        assert len(theirs) == len(ours)
    else:  # rmw_serialize reports its size estimate, 8 bytes over for JointState
        assert len(ours) <= len(theirs) <= len(ours) + 8
    assert all(ours[i] == 0 for i in padding)
    differ = [i for i in range(len(ours)) if ours[i] != theirs[i]]
    assert set(differ) <= set(padding), f"bytes {differ} differ from serialize_message"


def same_value(a: float, b: float) -> bool:
    return struct.pack("<d", a) == struct.pack("<d", b)


@pytest.mark.parametrize("encoder, build, decode, ros_type, exact", CASES, ids=IDS)
@pytest.mark.parametrize("frame", FRAMES)
def test_encode_equals_rclpy_serialization(encoder, build, decode, ros_type, exact, frame):
    enc = encoder(frame)
    for sec, nanosec in STAMPS:
        for value in VALUES:
            ours = enc.encode(sec, nanosec, value)
            msg = build(frame, sec, nanosec, value)
            assert_same_bytes(ours, serialize_message(msg), enc.padding, exact)
            back = deserialize_message(ours, ros_type)
            if math.isnan(value):
                assert math.isnan(decode(ours)[2])
            else:
                assert back == msg
            got_sec, got_nanosec, got = decode(ours)
            assert (got_sec, got_nanosec) == (sec, nanosec)
            assert same_value(got, value)


@pytest.mark.parametrize("encoder, build, decode, ros_type, exact", CASES, ids=IDS)
def test_decode_reads_rclpy_serialization(encoder, build, decode, ros_type, exact):
    for frame in FRAMES:
        for sec, nanosec in STAMPS:
            for value in VALUES:
                got = decode(serialize_message(build(frame, sec, nanosec, value)))
                assert got[:2] == (sec, nanosec)
                assert same_value(got[2], value)


def test_decoders_ignore_the_fields_they_do_not_read():
    m = imu("rig", 3, 4, -2.5)
    m.orientation.x, m.orientation.w = 0.5, 0.25
    m.angular_velocity.y = 7.0
    m.linear_acceleration.x, m.linear_acceleration.y = 11.0, 12.0
    m.linear_acceleration_covariance = [float(i) for i in range(9)]
    assert wire.decode_imu(serialize_message(m)) == (3, 4, -2.5)
    p = point("ground", 5, 6, 0.125)
    p.point.x, p.point.y = -1.0, 2.0
    assert wire.decode_point_stamped(serialize_message(p)) == (5, 6, 0.125)


@pytest.mark.parametrize("names, position, velocity, effort", [
    ([], [], [], [0.5]),
    (["a"], [], [], [0.5]),
    (["a", "bb"], [1.0], [], [0.5, 9.0]),
    (["servo_valve", "x"], [1.0, 2.0], [3.0], [-4.0]),
    (["abc"], [], [1.0, 2.0, 3.0], [7.0]),
    (["a" * 13, "b" * 2, "c"], [1.0] * 5, [2.0] * 4, [3.25, 1.0]),
    (["servo_valve"], [1.0], [2.0], []),
    ([], [], [], []),
])
@pytest.mark.parametrize("frame", ["", "f", "frame_id"])
def test_joint_state_of_any_shape(names, position, velocity, effort, frame):
    m = JointState()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 345
    m.name, m.position, m.velocity, m.effort = names, position, velocity, effort
    sec, nanosec, u = wire.decode_joint_state(serialize_message(m))
    assert (sec, nanosec) == (12, 345)
    if effort:
        assert u == effort[0]
    else:
        assert math.isnan(u)


@pytest.mark.parametrize("names, position, velocity, effort", [
    (["suspension_actuator"], [0.01], [-0.25], [120.5]),
    ([], [1.0], [2.0], [3.0]),
    (["a", "bb", "ccc"], [1.0, 9.0], [2.0, 8.0, 7.0], [3.0]),
    (["suspension_actuator"], [], [2.0], [3.0]),
    (["suspension_actuator"], [1.0], [], [3.0]),
    (["suspension_actuator"], [1.0], [2.0], []),
    ([], [], [], []),
])
@pytest.mark.parametrize("frame", ["", "f", "sprung_mass", "abcdefgh"])
def test_joint_state_heads_read_what_the_laws_use(names, position, velocity, effort, frame):
    """actuator_state as the controller reads it: stamp and the first of each array."""
    from pneumatic_suspension_ros.wire_state import decode_joint_state_heads
    m = JointState()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = 2**31 - 1, 999_999_999
    m.name, m.position, m.velocity, m.effort = names, position, velocity, effort
    sec, nanosec, heads = decode_joint_state_heads(serialize_message(m))
    assert (sec, nanosec) == (2**31 - 1, 999_999_999)
    assert heads == tuple(v[0] if v else None for v in (position, velocity, effort))


def test_joint_state_heads_of_the_plants_actuator_state_and_bad_bytes():
    """The plant's own actuator_state bytes decode; every truncation is refused."""
    from pneumatic_suspension_ros.wire_state import (
        JointStateArrayEncoder,
        decode_joint_state_heads,
    )
    enc = JointStateArrayEncoder("sprung_mass", ("suspension_actuator",), 1, 1, 1)
    for sec, nanosec in STAMPS:
        for value in VALUES:
            data = enc.encode(sec, nanosec, (value, -1.5, 2.0))
            got_sec, got_nanosec, (travel, rate, force) = decode_joint_state_heads(data)
            assert (got_sec, got_nanosec, rate, force) == (sec, nanosec, -1.5, 2.0)
            assert same_value(travel, value)
    data = enc.encode(1, 2, (0.1, 0.2, 0.3))
    for n in range(len(data)):
        with pytest.raises(ValueError, match="JointState"):
            decode_joint_state_heads(data[:n])
    bad = bytearray(data)
    bad[0:2] = b"\x00\x00"
    with pytest.raises(ValueError, match="not plain CDR little endian"):
        decode_joint_state_heads(bytes(bad))


def test_joint_state_name_and_frame_are_the_configured_ones():
    enc = wire.JointStateEncoder("valve_frame", "other_valve")
    msg = deserialize_message(enc.encode(1, 2, 3.0), JointState)
    assert (msg.header.frame_id, list(msg.name), list(msg.effort)) == (
        "valve_frame", ["other_valve"], [3.0])
    assert (list(msg.position), list(msg.velocity)) == ([], [])
    assert wire.JointStateEncoder().encode(0, 0, 0.0) == wire.JointStateEncoder(
        "", "servo_valve").encode(0, 0, 0.0)


def test_encode_returns_new_bytes_each_time():
    enc = wire.ImuEncoder("sprung_mass")
    first = enc.encode(1, 0, 1.0)
    second = enc.encode(2, 0, 2.0)
    assert isinstance(first, bytes) and isinstance(second, bytes)
    assert wire.decode_imu(first) == (1, 0, 1.0)
    assert wire.decode_imu(second) == (2, 0, 2.0)


# -- bad input -------------------------------------------------------------------------
@pytest.mark.parametrize("encoder, build, decode, ros_type, exact", CASES, ids=IDS)
def test_every_truncation_is_refused(encoder, build, decode, ros_type, exact):
    data = encoder("sprung_mass").encode(1, 2, 3.0)
    for n in range(len(data)):
        with pytest.raises(ValueError, match=ros_type.__name__):
            decode(data[:n])


@pytest.mark.parametrize("encoder, build, decode, ros_type, exact", CASES, ids=IDS)
def test_other_encapsulations_are_refused(encoder, build, decode, ros_type, exact):
    data = bytearray(encoder("sprung_mass").encode(1, 2, 3.0))
    for head in (b"\x00\x00", b"\x00\x07", b"\x00\x03", b"\x01\x01"):
        data[0:2] = head
        with pytest.raises(ValueError, match="not plain CDR little endian"):
            decode(bytes(data))


@pytest.mark.parametrize("encoder, build, decode, ros_type, exact", CASES, ids=IDS)
def test_bad_frame_id_is_refused(encoder, build, decode, ros_type, exact):
    data = bytearray(encoder("sprung_mass").encode(1, 2, 3.0))
    for length, match in ((0, "frame_id length 0"), (10_000, "does not fit"),
                          (11, "does not end in NUL")):
        bad = bytearray(data)
        struct.pack_into("<I", bad, 12, length)
        with pytest.raises(ValueError, match=match):
            decode(bytes(bad))


def test_bad_joint_state_lengths_are_refused():
    data = wire.JointStateEncoder("", "servo_valve").encode(1, 2, 3.0)
    # payload offsets (after the 4-byte encapsulation): frame_id 8..12, pad, name count
    # at 16, name length at 20, name 24..35, position/velocity/effort counts at 36/40/44
    cases = [(20, 4, 10_000, "name\\[0\\] \\(of 1\\) of length 10000"),
             (20, 4, 0, "name\\[0\\] \\(of 1\\) of length 0"),
             (20, 4, 11, "name\\[0\\] \\(of 1\\) of length 11"),
             (16, 4, 2, "name\\[1\\]"),
             (36, 4, 1000, "1000 position values"),
             (44, 4, 3, "3 effort values")]
    for offset, _, value, match in cases:
        bad = bytearray(data)
        struct.pack_into("<I", bad, 4 + offset, value)
        with pytest.raises(ValueError, match=match):
            wire.decode_joint_state(bytes(bad))


def test_bad_encode_arguments_are_refused():
    enc = wire.PointStampedEncoder("road")
    for sec, nanosec, value in ((2**31, 0, 0.0), (0, -1, 0.0), (0, 2**32, 0.0),
                                (0, 0, "1.0"), (0.5, 0, 0.0)):
        with pytest.raises(ValueError, match=r"PointStampedEncoder.encode\(sec="):
            enc.encode(sec, nanosec, value)
    with pytest.raises(ValueError, match="contains a NUL"):
        wire.ImuEncoder("a\x00b")
    with pytest.raises(ValueError, match="not a string"):
        wire.PointStampedEncoder(5)
    with pytest.raises(ValueError, match="joint name"):
        wire.JointStateEncoder("", None)


def test_wire_imports_no_ros():
    """The codec is plain Python: importing it loads no rclpy and no message package."""
    code = ("import sys; import pneumatic_suspension_ros.wire; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('rclpy', 'sensor_msgs', 'geometry_msgs', 'std_msgs', 'builtin_interfaces')); "
            "print(bad); sys.exit(1 if bad else 0)")
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(root)}, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr


# -- over Fast DDS -------------------------------------------------------------------
def test_bytes_equal_what_a_publisher_puts_on_the_wire(ros_env, monkeypatch):
    """A raw subscription receives from an object publisher exactly our bytes, and an
    object subscription receives our raw bytes as the message."""
    from rclpy.executors import SingleThreadedExecutor

    from pneumatic_suspension_ros.nodes.qos import QOS_SAMPLES

    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION"):
        monkeypatch.setenv(key, ros_env[key])
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node("wire_test", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        sent = [(1, 2, 0.5), (2**31 - 1, 999_999_999, -math.inf), (7, 0, 1e-300)]
        checks = []
        for enc, build, ros_type, frame in (
                (wire.ImuEncoder("sprung_mass"), imu, Imu, "sprung_mass"),
                (wire.PointStampedEncoder("road"), point, PointStamped, "road"),
                (wire.JointStateEncoder(), joint_state, JointState, "")):
            name = f"wire_{ros_type.__name__}"
            raw_in: list[bytes] = []
            obj_in: list = []
            node.create_subscription(ros_type, name, raw_in.append, QOS_SAMPLES, raw=True)
            node.create_subscription(ros_type, name + "_raw", obj_in.append, QOS_SAMPLES)
            pub = node.create_publisher(ros_type, name, QOS_SAMPLES)
            pub_raw = node.create_publisher(ros_type, name + "_raw", QOS_SAMPLES)
            checks.append((enc, build, frame, pub, pub_raw, raw_in, obj_in))
        deadline = time.monotonic() + 20
        while any(c[3].get_subscription_count() < 1 or c[4].get_subscription_count() < 1
                  for c in checks):
            assert time.monotonic() < deadline, "publishers never matched their subscriptions"
            executor.spin_once(timeout_sec=0.05)
        for enc, build, frame, pub, pub_raw, _, _ in checks:
            for sec, nanosec, value in sent:
                pub.publish(build(frame, sec, nanosec, value))
                pub_raw.publish(enc.encode(sec, nanosec, value))
        while any(len(c[5]) < len(sent) or len(c[6]) < len(sent) for c in checks):
            assert time.monotonic() < deadline, "messages did not arrive"
            executor.spin_once(timeout_sec=0.05)
        for enc, build, frame, _, _, raw_in, obj_in in checks:
            assert raw_in == [enc.encode(*s) for s in sent]
            assert obj_in == [build(frame, *s) for s in sent]
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_rig_adapter_decoders_read_rclpy_serialization():
    """rig_adapter's raw actuator inputs: PointStamped x, y, z and FluidPressure's value."""
    from sensor_msgs.msg import FluidPressure

    from pneumatic_suspension_ros.wire_state import decode_fluid_pressure, decode_point_stamped_xyz
    for frame in FRAMES:
        for sec, nanosec in STAMPS:
            p = point(frame, sec, nanosec, -7.0)
            p.point.x, p.point.y = 250.5, 3.0
            data = serialize_message(p)
            assert decode_point_stamped_xyz(data) == (sec, nanosec, (250.5, 3.0, -7.0))
            f = FluidPressure()
            f.header.frame_id = frame
            f.header.stamp.sec, f.header.stamp.nanosec = sec, nanosec
            f.fluid_pressure, f.variance = 0.125, 9.0
            assert decode_fluid_pressure(serialize_message(f)) == (sec, nanosec, 0.125)
    from pneumatic_suspension_ros.wire_state import FluidPressureEncoder
    for decode, data, what in (
            (decode_point_stamped_xyz, wire.PointStampedEncoder("rig").encode(1, 2, 3.0),
             "PointStamped"),
            (decode_fluid_pressure, FluidPressureEncoder("rig").encode(1, 2, 3.0),
             "FluidPressure")):
        assert decode(data)[:2] == (1, 2)
        for n in range(len(data)):
            with pytest.raises(ValueError, match=what):
                decode(data[:n])
