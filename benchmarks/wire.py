"""Micro-benchmark: pneumatic_suspension_ros.wire against rclpy's (de)serialization, per message.

For each per-tick loop message (Imu, JointState, PointStamped) it times, in
one process with no DDS:
  encode   wire encoder .encode(sec, nanosec, value)            -> bytes
           vs setting the stamp and value on a prebuilt message object and
           rclpy.serialization.serialize_message (the conversion publish()
           of an object does before the bytes reach DDS)
  decode   wire decode_*(bytes) -> (sec, nanosec, value)
           vs deserialize_message(bytes, type) and reading the same fields
           (what a non-raw subscription does before the callback)
Each figure is the median over --repeat runs of --number calls, in µs per call.

    python -m benchmarks.wire [--number 20000] [--repeat 7] [--json [FILE]]
"""

from __future__ import annotations

import os
import statistics
import timeit
from typing import Any, Callable

from benchmarks.common import add_json_option, load_text, parser, positive, write_json
from pneumatic_suspension_ros import wire


def _time(fn: Callable[[], Any], number: int, repeat: int) -> float:
    """Median µs per call."""
    runs = timeit.repeat(fn, number=number, repeat=repeat)
    return statistics.median(runs) / number * 1e6


def cases() -> list[tuple[str, Callable[[], Any], Callable[[], Any], Callable[[], Any],
                          Callable[[], Any]]]:
    """(name, wire encode, rclpy encode, wire decode, rclpy decode) closures."""
    from geometry_msgs.msg import PointStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Imu, JointState

    sec, nanosec, value = 1_765_000_000, 123_000_000, -9.81
    imu = Imu()
    imu.header.frame_id = "sprung_mass"
    imu.orientation_covariance[0] = -1.0
    imu.angular_velocity_covariance[0] = -1.0
    js = JointState()
    js.name = ["servo_valve"]
    js.effort = [0.0]
    pt = PointStamped()
    pt.header.frame_id = "sprung_mass"

    def ser_imu() -> bytes:
        imu.header.stamp.sec, imu.header.stamp.nanosec = sec, nanosec
        imu.linear_acceleration.z = value
        return serialize_message(imu)

    def ser_js() -> bytes:
        js.header.stamp.sec, js.header.stamp.nanosec = sec, nanosec
        js.effort[0] = value
        return serialize_message(js)

    def ser_pt() -> bytes:
        pt.header.stamp.sec, pt.header.stamp.nanosec = sec, nanosec
        pt.point.z = value
        return serialize_message(pt)

    def des(data: bytes, cls: type, read: Callable[[Any], float]) -> Callable[[], Any]:
        def run() -> tuple[int, int, float]:
            m = deserialize_message(data, cls)
            return m.header.stamp.sec, m.header.stamp.nanosec, read(m)
        return run

    e_imu = wire.ImuEncoder("sprung_mass")
    e_js = wire.JointStateEncoder()
    e_pt = wire.PointStampedEncoder("sprung_mass")
    b_imu, b_js, b_pt = (e.encode(sec, nanosec, value) for e in (e_imu, e_js, e_pt))
    return [
        ("sensor_msgs/Imu", lambda: e_imu.encode(sec, nanosec, value), ser_imu,
         lambda: wire.decode_imu(b_imu), des(b_imu, Imu, lambda m: m.linear_acceleration.z)),
        ("sensor_msgs/JointState", lambda: e_js.encode(sec, nanosec, value), ser_js,
         lambda: wire.decode_joint_state(b_js), des(b_js, JointState, lambda m: m.effort[0])),
        ("geometry_msgs/PointStamped", lambda: e_pt.encode(sec, nanosec, value), ser_pt,
         lambda: wire.decode_point_stamped(b_pt), des(b_pt, PointStamped, lambda m: m.point.z)),
    ]


def measure(number: int = 20000, repeat: int = 7) -> dict[str, Any]:
    out: dict[str, Any] = {"number": number, "repeat": repeat, "load": os.getloadavg()[0],
                           "cpus": os.cpu_count(), "messages": {}}
    for name, w_enc, r_enc, w_dec, r_dec in cases():
        out["messages"][name] = {
            "wire_encode_us": _time(w_enc, number, repeat),
            "rclpy_encode_us": _time(r_enc, number, repeat),
            "wire_decode_us": _time(w_dec, number, repeat),
            "rclpy_decode_us": _time(r_dec, number, repeat),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--number", type=positive(int), default=20000, help="calls per run (20000)")
    p.add_argument("--repeat", type=positive(int), default=7,
                   help="runs; the median is printed (7)")
    add_json_option(p)
    args = p.parse_args(argv)
    res = measure(args.number, args.repeat)
    if write_json(args.json, res):
        return 0
    print(f"bench_wire: µs per call, median of {args.repeat} x {args.number}, "
          f"{load_text(res['load'])}")
    print(f"  {'message':<28} {'encode wire':>11} {'rclpy':>8} {'x':>6}   "
          f"{'decode wire':>11} {'rclpy':>8} {'x':>6}")
    for name, r in res["messages"].items():
        print(f"  {name:<28} {r['wire_encode_us']:11.2f} {r['rclpy_encode_us']:8.2f} "
              f"{r['rclpy_encode_us'] / r['wire_encode_us']:6.1f}   "
              f"{r['wire_decode_us']:11.2f} {r['rclpy_decode_us']:8.2f} "
              f"{r['rclpy_decode_us'] / r['wire_decode_us']:6.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
