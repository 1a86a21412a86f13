"""A bare test rig for test_hil_rig.py (not a test module): raw sensor samples, then silence.

Publishes rig/imu, rig/pressure and rig/displacement (raw units, stamps k*dt)
at 1 kHz once each has a subscriber, for --samples samples; then prints
"rig: published N" and stays alive without publishing until it is killed
(the test SIGKILLs it for "the rig disappears", leaves it for "the rig stops
publishing").
"""

from __future__ import annotations

import argparse
import time

import rclpy
from rclpy.duration import Duration
from geometry_msgs.msg import PointStamped
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import FluidPressure, Imu

from pneumatic_suspension_ros.nodes.qos import QOS_SAMPLES

DT_NS = 1_000_000


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--samples", type=int, required=True)
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node("rig_feeder")
    pubs = [node.create_publisher(Imu, "/rig/imu", QOS_SAMPLES),
            node.create_publisher(FluidPressure, "/rig/pressure", QOS_SAMPLES),
            node.create_publisher(PointStamped, "/rig/displacement", QOS_SAMPLES)]
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while any(p.get_subscription_count() < 1 for p in pubs):
        executor.spin_once(timeout_sec=0.02)
    imu, pressure, disp = Imu(), FluidPressure(), PointStamped()
    pressure.fluid_pressure = 3e5
    t0 = time.monotonic_ns()
    for k in range(args.samples):
        if k == 1:
            # sample 0 acknowledged by every reader: their side of the matching is done too
            # (a sample sent before it waits for the reliability repair, ~150 ms)
            for pub in pubs:
                if not pub.wait_for_all_acked(Duration(seconds=30.0)):
                    raise SystemExit(f"rig: sample 0 on {pub.topic_name} never acknowledged")
            t0 = time.monotonic_ns() - DT_NS
        for msg in (imu, pressure, disp):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * DT_NS, 1_000_000_000)
        imu.linear_acceleration.z = 0.1
        disp.point.z = 0.001
        for pub, msg in zip(pubs, (imu, pressure, disp)):
            pub.publish(msg)
        delay = (t0 + (k + 1) * DT_NS - time.monotonic_ns()) * 1e-9
        if delay > 0:
            time.sleep(delay)
    print(f"rig: published {args.samples}", flush=True)
    while True:  # silent, but alive (its readers and writers stay matched)
        executor.spin_once(timeout_sec=0.1)


if __name__ == "__main__":
    main()
