"""HotLoop's private rcl wait set against its public fallback (SingleThreadedExecutor.spin_once).

Why: nodes/hot_loop.py HotLoop uses rclpy's private WaitSet API to wait on the
1 kHz subscriptions; this says whether that is worth depending on. Two fresh
processes ping-pong the loop pair raw (Imu out, JointState back, bytes from
pneumatic_suspension_ros.wire, raw subscriptions) through HotLoop itself,
each process with a node that also holds the parameter services (as every
suite node does), once with private=True and once with private=False,
alternating --repeat times (the machine's load drifts; alternation keeps the
comparison fair). On a ROS_DOMAIN_ID of its own.

    python -m benchmarks.hotloop [--seconds 3] [--repeat 3] [--json [FILE]]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import (PAIR_DEADLINES, add_json_option, install_environ, load_text,
                               pair_topics, parser, percentiles, ping_pong, positive,
                               stop_requests, wait_matched, write_json)
from pneumatic_suspension_ros.domain_ids import reserve_domain_id
from pneumatic_suspension_ros.launch.procs import ProcessGroup

START_TIMEOUT_S = 20.0


def _open(role: str, private: bool, prefix: str) -> tuple[Any, ...]:
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import Imu, JointState

    from pneumatic_suspension_ros.nodes.hot_loop import HotLoop
    from pneumatic_suspension_ros.nodes.qos import QOS_SAMPLES

    out_t, in_t = (Imu, JointState) if role == "ping" else (JointState, Imu)
    out_topic, in_topic = pair_topics(role, prefix)
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"hotloop_{role}", context=context)
    pub = node.create_publisher(out_t, out_topic, QOS_SAMPLES)
    got: list[bytes] = []
    sub = node.create_subscription(in_t, in_topic, got.append, QOS_SAMPLES, raw=True)
    hot = HotLoop(node, [sub], private=private)
    wait_matched(pub, sub, time.monotonic() + START_TIMEOUT_S, "bench_hotloop")
    return context, node, pub, hot, got


def _close(context: Any, node: Any, hot: Any) -> int:
    hot.close()
    node.destroy_node()
    context.try_shutdown()
    return 0


def run_echo(private: bool, prefix: str, lifetime_s: float) -> int:
    from pneumatic_suspension_ros.wire import JointStateEncoder

    stop = stop_requests()
    end = time.monotonic() + lifetime_s
    context, node, pub, hot, got = _open("echo", private, prefix)
    enc = JointStateEncoder()
    while not stop and time.monotonic() < end:
        hot.spin(0.1)
        while got:
            got.pop()
            pub.publish(enc.encode(0, 0, 1.0))
    return _close(context, node, hot)


def run_ping(private: bool, prefix: str, seconds: float) -> int:
    import json

    from pneumatic_suspension_ros.wire import ImuEncoder

    context, node, pub, hot, got = _open("ping", private, prefix)
    enc = ImuEncoder("x")
    data = enc.encode(0, 0, 1.0)
    end = time.monotonic() + START_TIMEOUT_S
    while not got:  # warm-up: resend until the echo answers
        pub.publish(data)
        hot.spin(0.2)
        if time.monotonic() > end:
            raise SystemExit("bench_hotloop: no answer from the echo process")
    for _ in range(20):
        hot.spin(0.05)
    got.clear()
    clock = time.monotonic_ns
    rtts: list[int] = []
    t_end = clock() + int(seconds * 1e9)
    t_start = clock()
    while clock() < t_end:
        t0 = clock()
        pub.publish(data)
        while not got and clock() - t0 < 1_000_000_000:
            hot.spin(1.0)
        if got:
            got.clear()
            rtts.append(clock() - t0)
    elapsed = (clock() - t_start) * 1e-9
    p50, p99 = percentiles(rtts, (50, 99))
    print(json.dumps({"private": private, "loop": "waitset" if hot._ws is not None
                      else "spin_once", "round_trips_per_s": len(rtts) / elapsed,
                      "rtt_p50_ms": p50 * 1e-6, "rtt_p99_ms": p99 * 1e-6}), flush=True)
    return _close(context, node, hot)


def measure(private: bool, seconds: float, work: Path, env: dict[str, str]) -> dict[str, Any]:
    """One ping-pong through HotLoop(private=...) in two fresh processes; the ping's figures."""
    domain, fd = reserve_domain_id()
    args = ["--prefix", f"hotloop_{os.getpid()}", "--private", int(private)]
    # both in their own sessions, stopped SIGINT -> TERM -> KILL (launch.procs), before
    # the domain id is released
    try:
        with ProcessGroup(work, {**env, "ROS_DOMAIN_ID": str(domain)},
                          PAIR_DEADLINES) as group:
            figures, _ = ping_pong(group, "hotloop", args, f"p{int(private)}",
                                   ["--lifetime", seconds + 2 * START_TIMEOUT_S],
                                   ["--seconds", seconds], seconds + 3 * START_TIMEOUT_S)
            return figures
    finally:
        os.close(fd)


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--seconds", type=positive(), default=3.0)
    p.add_argument("--repeat", type=positive(int), default=3)
    add_json_option(p)
    p.add_argument("--role", choices=("ping", "echo"), help=argparse.SUPPRESS)
    p.add_argument("--prefix", default="", help=argparse.SUPPRESS)
    p.add_argument("--private", type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--lifetime", type=float, default=60.0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role == "echo":
        return run_echo(bool(args.private), args.prefix, args.lifetime)
    if args.role == "ping":
        return run_ping(bool(args.private), args.prefix, args.seconds)
    work = Path(tempfile.mkdtemp(prefix="bench_hotloop_"))
    env = install_environ("bench_hotloop")
    results: dict[str, list[dict[str, Any]]] = {"waitset": [], "spin_once": []}
    try:
        for _ in range(args.repeat):
            for private in (True, False):
                r = measure(private, args.seconds, work, env)
                results["waitset" if private else "spin_once"].append(r)
    except RuntimeError as exc:
        print(exc, file=sys.stderr)
        return 1
    ratios = [a["round_trips_per_s"] / b["round_trips_per_s"]
              for a, b in zip(results["waitset"], results["spin_once"])]
    if write_json(args.json, {**results, "ratios": ratios}):
        return 0
    print(f"bench_hotloop: raw Imu/JointState ping-pong through HotLoop, {args.seconds:g} s x "
          f"{args.repeat}, {load_text()}")
    for kind, runs in results.items():
        rates = ", ".join(f"{r['round_trips_per_s']:.0f}" for r in runs)
        p50 = ", ".join(f"{r['rtt_p50_ms']:.3f}" for r in runs)
        print(f"  {kind:<9} round trips/s {rates}; RTT p50 {p50} ms")
    print("  waitset / spin_once, pairwise: " + ", ".join(f"{x:.2f}" for x in ratios))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
