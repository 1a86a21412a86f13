"""Test helper: publish numbered messages on suite-like topics at a fixed rate.

Sample k carries k in its payload (Imu linear_acceleration.z, PointStamped
point.z, JointState position) and header stamp k*period, so a recording can be
checked message by message. Waits until every publisher has a subscriber (the
recorder) before the first sample and, before it exits, until they acknowledged
every sample (exit 4 if not within --ack-timeout); writes the per-topic count to --progress
every 50 samples and prints a JSON summary at the end.

    python bag_helper_publisher.py --duration 2 --rate 1000 --progress p.txt
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import rclpy
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                 depth=1000, durability=DurabilityPolicy.VOLATILE)
TOPICS = (("sprung_accel", Imu), ("road_height", PointStamped), ("suspension_state", JointState))


def fill(msg, k: int, period_ns: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * period_ns, 1_000_000_000)
    if isinstance(msg, Imu):
        msg.linear_acceleration.z = float(k)
    elif isinstance(msg, PointStamped):
        msg.point.z = float(k)
    else:
        msg.name = ["k", "twice_k"]
        msg.position = [float(k), 2.0 * k]
    return msg


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--topics", type=int, default=3)
    ap.add_argument("--progress", default="")
    ap.add_argument("--wait-timeout", type=float, default=30.0)
    ap.add_argument("--ack-timeout", type=float, default=10.0,
                    help="seconds to wait for every acknowledgement (0: do not wait)")
    args = ap.parse_args()
    rclpy.init()
    node = Node("bag_test_publisher")
    pubs = [(node.create_publisher(cls, name, QOS), cls) for name, cls in TOPICS[:args.topics]]
    deadline = time.monotonic() + args.wait_timeout
    while any(p.get_subscription_count() == 0 for p, _ in pubs):
        if time.monotonic() > deadline:
            print("no subscriber", file=sys.stderr)
            return 3
        time.sleep(0.02)
    period = 1.0 / args.rate
    period_ns = round(period * 1e9)
    n = round(args.duration * args.rate)
    msgs = [cls() for _, cls in pubs]
    start = time.monotonic()
    for k in range(n):
        if k == 1:
            # sample 0 acknowledged by every reader: the match settled on both ends (a
            # sample sent before their side matched waits for the reliability repair)
            for pub, _ in pubs:
                if not pub.wait_for_all_acked(rclpy.duration.Duration(
                        seconds=args.wait_timeout)):
                    print(f"{pub.topic_name}: sample 0 never acknowledged", file=sys.stderr)
                    return 3
            start = time.monotonic() - period
        due = start + k * period
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        for (pub, _), msg in zip(pubs, msgs):
            pub.publish(fill(msg, k, period_ns))
        if args.progress and k % 50 == 0:
            tmp = args.progress + ".tmp"
            with open(tmp, "w") as f:
                f.write(str(k + 1))
            os.replace(tmp, args.progress)
    if args.progress:
        with open(args.progress, "w") as f:
            f.write(str(n))
    # every reader has every sample (a test stops its recorder right after this exits)
    for pub, _ in pubs:
        if args.ack_timeout > 0 and not pub.wait_for_all_acked(
                rclpy.duration.Duration(seconds=args.ack_timeout)):
            print(f"{pub.topic_name}: not every sample acknowledged within "
                  f"{args.ack_timeout} s", file=sys.stderr)
            return 4
    print(json.dumps({"published": {node.resolve_topic_name(name): n
                                    for name, _ in TOPICS[:args.topics]},
                      "seconds": time.monotonic() - start}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
