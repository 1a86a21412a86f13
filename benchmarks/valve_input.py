"""The plant's per-tick valve_voltage input: GID take + deserialize against GID take raw + wire.

Why: every tick the plant takes one valve command with its publisher's GID
(nodes/publisher_gid.py GidTaker, for the one-commander rule). rclpy could
deserialize the bytes into a JointState to read the stamp and effort[0]
from it; the plant's subscription is raw instead, and
wire.decode_joint_state reads just those. This times exactly that part, per
message, both ways alternating in one process (the machine's load drifts):
a publisher sends the controller's pre-serialized commands, two subscriptions
of the same topic (one raw) hold them, and each is drained message by
message, the garbage collector off as in the plant's run. The rest of the tick (the commander rule, the gate, the answers) is
the same code both ways and is not timed. On a ROS_DOMAIN_ID of its own.

    python -m benchmarks.valve_input [--messages 500] [--repeat 7]

Printed: per round, median and p99 µs a message for each path, and the load.
"""

from __future__ import annotations

import gc
import os
import statistics
import time

from benchmarks.common import load_text, parser, positive, table_head, table_row
from pneumatic_suspension_ros.domain_ids import reserve_domain_id

DT_NS = 1_000_000


def _drain(taker, handle_one, expect: int, timeout_s: float = 5.0) -> list[float]:
    """Take `expect` messages one at a time; µs of each take + decode."""
    times: list[float] = []
    clock = time.perf_counter_ns
    deadline = time.monotonic() + timeout_s
    while len(times) < expect and time.monotonic() < deadline:
        t0 = clock()
        taken = taker.take()
        if taken is None:
            time.sleep(0.001)  # not delivered yet
            continue
        handle_one(*taken)
        times.append((clock() - t0) * 1e-3)
    if len(times) < expect:
        raise RuntimeError(f"only {len(times)} of {expect} valve commands arrived")
    return times


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__, full=True)
    p.add_argument("--messages", type=positive(int), default=500, help="per path and round")
    p.add_argument("--repeat", type=positive(int), default=7)
    args = p.parse_args(argv)
    if args.messages > 1000:
        p.error(f"--messages {args.messages}: 1..1000 (the QoS keeps the last 1000)")
    domain, _fd = reserve_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)

    import rclpy
    from sensor_msgs.msg import JointState

    from pneumatic_suspension_ros.nodes.publisher_gid import GidTaker
    from pneumatic_suspension_ros.nodes.qos import QOS_SAMPLES
    from pneumatic_suspension_ros.nodes.stamps import index_of
    from pneumatic_suspension_ros.wire import JointStateEncoder, decode_joint_state

    rclpy.init()
    node = rclpy.create_node("bench_valve_input")
    pub = node.create_publisher(JointState, "valve_voltage", QOS_SAMPLES)
    subs = {raw: node.create_subscription(JointState, "valve_voltage", lambda m: None,
                                          QOS_SAMPLES, raw=raw) for raw in (False, True)}
    got: list[tuple[int, float]] = []

    def old(msg: JointState, gid: bytes) -> None:  # the plant's _on_valve before the change
        u = msg.effort[0] if len(msg.effort) else float("nan")
        got.append((index_of(msg.header.stamp, DT_NS), u))

    def new(data: bytes, gid: bytes) -> None:  # loop.plant_run.PlantRun.on_valve's decode
        sec, nanosec, u = decode_joint_state(data)
        got.append(((sec * 1_000_000_000 + nanosec + DT_NS // 2) // DT_NS, u))

    enc = JointStateEncoder()
    try:
        with subs[False].handle, subs[True].handle:
            takers = {raw: GidTaker(sub) for raw, sub in subs.items()}
            deadline = time.monotonic() + 10.0
            while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.3)  # the readers' side of discovery
            gc.collect()
            gc.freeze()
            gc.disable()  # as in the plant's run (nodes/hot_loop.py GcQuiet)
            print(f"{args.messages} valve commands a round, both paths in turn; {load_text()}")
            print(table_head("round", "deserialize median [µs]", "p99",
                             "raw + wire median [µs]", "p99"))
            meds: dict[bool, list[float]] = {False: [], True: []}
            for r in range(args.repeat):
                for k in range(args.messages):
                    pub.publish(enc.encode(*divmod(k * DT_NS, 1_000_000_000), 0.001 * k))
                row = []
                for raw in ((False, True) if r % 2 == 0 else (True, False)):
                    got.clear()
                    ts = sorted(_drain(takers[raw], new if raw else old, args.messages))
                    if got != [(k, 0.001 * k) for k in range(args.messages)]:
                        raise RuntimeError(f"{'raw' if raw else 'deserialize'}: decoded "
                                           f"commands differ from those sent")
                    meds[raw].append(statistics.median(ts))
                    row.append((raw, statistics.median(ts), ts[int(0.99 * len(ts))]))
                row.sort()
                print(table_row([r, f"{row[0][1]:.1f}", f"{row[0][2]:.1f}",
                                 f"{row[1][1]:.1f}", f"{row[1][2]:.1f}"]))
            ratio = [a / b for a, b in zip(meds[False], meds[True])]
            print(f"median of the rounds: deserialize {statistics.median(meds[False]):.1f} µs, "
                  f"raw + wire {statistics.median(meds[True]):.1f} µs "
                  f"({statistics.median(ratio):.2f}x, rounds {min(ratio):.2f}-"
                  f"{max(ratio):.2f}x); {load_text()}")
            for taker in takers.values():
                taker.close()
    finally:
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
