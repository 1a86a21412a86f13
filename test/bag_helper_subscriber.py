"""Test helper: receive topics serialized and dump payloads and arrival times as JSON.

    python bag_helper_subscriber.py OUT.json /topic:pkg/msg/Type:COUNT ... [--clock]

Exits when every topic has its COUNT messages (or after --timeout / --idle seconds
without news), writing {"topics": {name: [[arrival_s, hex], ...]}, "clock": [ns...]}.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("specs", nargs="+")
    ap.add_argument("--clock", action="store_true")
    ap.add_argument("--timeout", type=float, default=40.0)
    ap.add_argument("--idle", type=float, default=0.0,
                    help="exit this long after the last message (0: wait for the counts)")
    args = ap.parse_args()
    rclpy.init()
    node = Node("bag_test_subscriber")
    got: dict[str, list] = {}
    want: dict[str, int] = {}
    last = [time.monotonic()]
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    for spec in args.specs:
        topic, typename, count = spec.split(":")
        pkg, _, name = typename.split("/")
        cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
        got[topic] = []
        want[topic] = int(count)

        def cb(data: bytes, topic: str = topic) -> None:
            got[topic].append((time.monotonic(), data.hex()))
            last[0] = time.monotonic()

        node.create_subscription(cls, topic, cb, qos, raw=True)
    clock: list[int] = []
    if args.clock:
        node.create_subscription(
            Clock, "/clock",
            lambda m: clock.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec),
            QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    print("subscribed", flush=True)
    end = time.monotonic() + args.timeout
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
        if all(len(got[t]) >= want[t] for t in want) and want:
            break
        if args.idle and any(got.values()) and time.monotonic() - last[0] > args.idle:
            break
    t_end = time.monotonic() + 0.3  # a few more /clock ticks
    while args.clock and time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.01)
    with open(args.out, "w") as f:
        json.dump({"topics": got, "clock": clock}, f)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
