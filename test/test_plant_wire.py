"""The plant's pre-serialized samples are the messages it used to build, to the bit.

Why: the plant (loop/plant_run.py, SampleEncoders) publishes CDR bytes instead of
message objects; every reader (controller, metrics, recorder, replay) must
see exactly the same messages. The reference below is the message-object
code the plant ran before the change.
"""

from __future__ import annotations

import math
import re
import struct
from array import array

import pytest

from conftest import import_rclpy  # noqa: E402

import_rclpy()

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import FluidPressure, Imu, JointState  # noqa: E402

from pneumatic_suspension_ros.model.plant import PlantSample  # noqa: E402
from pneumatic_suspension_ros.loop.plant_run import SampleEncoders  # noqa: E402
from pneumatic_suspension_ros.wire import decode_point_stamped  # noqa: E402
from pneumatic_suspension_ros.wire_state import (  # noqa: E402
    FluidPressureEncoder,
    JointStateArrayEncoder,
    JointStatePositions,
)

FIELDS = PlantSample.field_names()


def _sample(seed: float) -> PlantSample:
    # distinct, non-round values (and a negative zero, a subnormal) in every field
    values = [seed * (i + 1) * 1.000000119 - 0.37 * i for i in range(len(FIELDS))]
    values[3] = -0.0
    values[5] = 5e-324
    return PlantSample(*values)


def _old_messages(frame: str, k: int, dt_ns: int, s: PlantSample) -> dict[str, object]:
    """What PlantNode.publish_sample published before it sent bytes."""
    stamp = Time()
    stamp.sec, stamp.nanosec = divmod(k * dt_ns, 1_000_000_000)
    accel, disp, pressure = Imu(), PointStamped(), FluidPressure()
    state, actuator = JointState(), JointState(name=["suspension_actuator"])
    for m in (accel, disp, pressure, state, actuator):
        m.header.frame_id = frame
        m.header.stamp = stamp
    accel.orientation_covariance[0] = -1.0
    accel.angular_velocity_covariance[0] = -1.0
    accel.linear_acceleration.z = s.sprung_accel
    actuator.position = array("d", (s.suspension_travel,))
    actuator.velocity = array("d", (s.unsprung_velocity - s.sprung_velocity,))
    actuator.effort = array("d", (s.actuator_force,))
    state.name = list(FIELDS)
    state.position = array("d", [getattr(s, name) for name in FIELDS])
    disp.point.z = s.sprung_displacement
    pressure.fluid_pressure = s.air_spring_pressure
    return {"accel": accel, "actuator": actuator, "state": state, "disp": disp,
            "pressure": pressure}


def _new_bytes(enc: SampleEncoders, k: int, dt_ns: int, s: PlantSample) -> dict[str, bytes]:
    sec, nanosec = divmod(k * dt_ns, 1_000_000_000)
    return {"accel": enc.accel.encode(sec, nanosec, s.sprung_accel),
            "actuator": enc.actuator_bytes(sec, nanosec, s),
            "state": enc.state_bytes(sec, nanosec, s),
            "disp": enc.displacement.encode(sec, nanosec, s.sprung_displacement),
            "pressure": enc.pressure.encode(sec, nanosec, s.air_spring_pressure)}


def _same_bits(a: float, b: float) -> bool:
    return struct.pack("<d", a) == struct.pack("<d", b)


@pytest.mark.parametrize("frame", ["sprung_mass", "", "a_frame_of_odd_length"])
@pytest.mark.parametrize("k", [0, 1, 999, 1000, 20_001, 2_147_483])
def test_bytes_deserialize_to_the_old_messages(frame: str, k: int) -> None:
    dt_ns = 1_000_000
    enc = SampleEncoders(frame)
    for seed in (0.125, -3.3, 7e5):  # one encoder, reused: nothing of a tick leaks into the next
        s = _sample(seed)
        old, new = _old_messages(frame, k, dt_ns, s), _new_bytes(enc, k, dt_ns, s)
        for name, msg in old.items():
            got = deserialize_message(new[name], type(msg))
            assert got == msg, name
            # the length of rclpy's own serialization (which appends 8 bytes to a
            # JointState, see wire.py)
            ref = serialize_message(msg)
            assert len(ref) - len(new[name]) in (0, 8), name
        state = deserialize_message(new["state"], JointState)
        assert all(_same_bits(a, getattr(s, f)) for a, f in zip(state.position, FIELDS))


def test_nonfinite_values_survive() -> None:
    enc = SampleEncoders("sprung_mass")
    values = [math.nan, math.inf, -math.inf] + [1.0] * (len(FIELDS) - 3)
    s = PlantSample(*values)
    got = deserialize_message(enc.state_bytes(0, 0, s), JointState)
    assert math.isnan(got.position[0]) and got.position[1] == math.inf
    assert got.position[2] == -math.inf


def test_padding_is_zero_and_templates_hold_no_tick() -> None:
    enc = JointStateArrayEncoder("f", ("a", "bc"), 2, 1, 3)
    data = enc.encode(5, 7, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    assert all(data[i] == 0 for i in enc.padding)
    msg = deserialize_message(data, JointState)
    assert list(msg.name) == ["a", "bc"] and msg.header.stamp.sec == 5
    assert list(msg.position) == [1.0, 2.0] and list(msg.velocity) == [3.0]
    assert list(msg.effort) == [4.0, 5.0, 6.0]
    empty = deserialize_message(JointStateArrayEncoder("", (), 0).encode(1, 2, []), JointState)
    assert list(empty.name) == [] and list(empty.position) == []
    p = deserialize_message(FluidPressureEncoder("x").encode(3, 4, 101325.0), FluidPressure)
    assert (p.fluid_pressure, p.variance, p.header.frame_id) == (101325.0, 0.0, "x")


def test_bad_arguments_name_the_value() -> None:
    enc = JointStateArrayEncoder("f", ("a",), 1)
    with pytest.raises(ValueError, match="2 values, expected 1"):
        enc.encode(0, 0, [1.0, 2.0])
    with pytest.raises(ValueError, match="sec=2147483648"):
        enc.encode(2**31, 0, [1.0])
    with pytest.raises(ValueError, match="position count -1"):
        JointStateArrayEncoder("f", (), -1)
    with pytest.raises(ValueError, match="joint name\\[1\\]"):
        JointStateArrayEncoder("f", ("a", "b\x00"), 0)


def test_road_height_raw_decodes_like_the_message() -> None:
    """The plant's raw road_height input reads what the message object held."""
    msg = PointStamped()
    msg.header.frame_id = "road"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345_000_000
    msg.point.x, msg.point.y, msg.point.z = 1.0, 2.0, -0.0123
    assert decode_point_stamped(serialize_message(msg)) == (12, 345_000_000, -0.0123)


def test_the_cores_report_levels_are_diagnostic_msgs_levels() -> None:
    """loop.plant_run reports OK/WARN/ERROR as ints; /diagnostics must read them as such."""
    from pneumatic_suspension_ros.loop import plant_run
    from pneumatic_suspension_ros.nodes import diagnostics

    assert (plant_run.OK, plant_run.WARN, plant_run.ERROR) == (
        diagnostics.OK, diagnostics.WARN, diagnostics.ERROR)


@pytest.mark.parametrize("names,positions,velocities,efforts", [
    ([], [], [], [2.5]),                                         # the least a command can be
    (["servo_valve"], [], [], [-1.25]),                          # the controller's
    (["a", "odd_len", ""], [1.0, 2.0, 3.0], [4.0], [7e-3, 9.0]),  # effort after everything
    (["v"], [0.5], [], []),                                      # no effort: NaN, refused
])
def test_the_plants_raw_valve_input_reads_what_the_message_held(
        names: list[str], positions: list[float], velocities: list[float],
        efforts: list[float]) -> None:
    """loop.plant_run decodes valve_voltage's bytes (rclpy's serialization) as the node read
    the deserialized message before: index_of(header.stamp), effort[0] (NaN if none)."""
    from test_loop_plant_run import GID, make, short

    from pneumatic_suspension_ros.nodes.stamps import index_of

    cfg = short("step", "integrated", 0.1)
    for k, frame in ((0, ""), (7, "valve"), (99, "a_longer_frame_id")):
        msg = JointState(name=names, position=positions, velocity=velocities, effort=efforts)
        msg.header.frame_id = frame
        # a stamp off by less than dt/2 is still sample k
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000 + 400_000,
                                                                1_000_000_000)
        raw, _, _ = make(cfg)
        raw.on_valve(serialize_message(msg), GID)
        old, _, _ = make(cfg)
        old.on_valve_command(index_of(msg.header.stamp, old.dt_ns),
                             msg.effort[0] if len(msg.effort) else math.nan, GID)
        for run in (raw, old):
            assert run.inputs.answers.answered_through(k) and not run.inputs.answers.has(k + 1)
        assert raw.inputs.valve_gate.summary() == old.inputs.valve_gate.summary()
        assert raw.inputs.answers.take(k) == old.inputs.answers.take(k)
        assert raw.inputs.stats == old.inputs.stats and raw.valve_undecodable == 0


def _joint_state(names: list[str], position: list[float], k: int = 7,
                 frame: str = "sprung_mass", velocity: list[float] | None = None) -> bytes:
    msg = JointState()
    msg.header.stamp = Time(sec=k // 1000, nanosec=(k % 1000) * 1_000_000)
    msg.header.frame_id = frame
    msg.name, msg.position = names, position
    msg.velocity = [1.5] * min(len(names), 2) if velocity is None else velocity
    return serialize_message(msg)


def test_metrics_reads_suspension_state_as_rclpy_wrote_it() -> None:
    """rms_metrics' raw decode: the plant's bytes and rclpy's give the same names and
    positions; a new layout (other names, other frame) is walked again, not misread."""
    s = _sample(3.0)
    plant_bytes = SampleEncoders("sprung_mass").state_bytes(0, 3_000_000, s)
    decoder = JointStatePositions()
    for data in (plant_bytes, _joint_state(list(PlantSample.field_names()), s.values(), 3)):
        sec, nanosec, names, values = decoder.decode(data)
        assert (sec, nanosec) == (0, 3_000_000)
        assert names == PlantSample.field_names() and list(values) == s.values()
    for names, position, frame in ((["a", "bb"], [1.0, 2.0], "f"), (["a", "bc"], [3.0], "f"),
                                   (["a", "bc"], [], "longer_frame"), ([], [], "f")):
        got = decoder.decode(_joint_state(names, position, frame=frame))
        assert got == (0, 7_000_000, tuple(names), tuple(position)), (names, position, frame)


def test_metrics_decode_refuses_bytes_that_are_not_a_joint_state() -> None:
    data = _joint_state(["a", "bb"], [1.0, 2.0], velocity=[])
    decoder = JointStatePositions()
    decoder.decode(data)  # learnt: the cut below must still be seen
    # where the positions end (velocity and effort are not read), found by both values:
    # rclpy's bytes end in 8 bytes of whatever its buffer held (0000000060000000,
    # c67f000060000000 in two processes); a search for 2.0 alone can match there with the
    # effort count's zeros (a 0x40 first byte), and then cuts holding every position
    # were expected to fail (one fresh-clone CI run: DID NOT RAISE)
    end = data.index(struct.pack("<2d", 1.0, 2.0)) + 16
    for cut in range(end):
        try:
            decoder.decode(data[:cut])
        except ValueError as exc:
            assert re.search("sensor_msgs/JointState|too short", str(exc)), (cut, exc)
        else:  # the bytes say where the search for the positions' end went wrong
            pytest.fail(f"cut {cut} of {len(data)} decoded: {data.hex()}")
    with pytest.raises(ValueError, match="sensor_msgs/JointState: name"):
        JointStatePositions().decode(data.replace(b"bb\x00", b"bbb"))
