#!/usr/bin/env python3
"""HotLoop's private rcl wait set against its public fallback (SingleThreadedExecutor.spin_once).

Why: nodes/common.py HotLoop uses rclpy's private WaitSet API to wait on the
1 kHz subscriptions; this says whether that is worth depending on. Two fresh
processes ping-pong the loop pair raw (Imu out, JointState back, bytes from
pneumatic_suspension_ros.wire, raw subscriptions) through HotLoop itself,
each process with a node that also holds the parameter services (as every
suite node does), once with private=True and once with private=False,
alternating --repeat times (the machine's load drifts; alternation keeps the
comparison fair). On a ROS_DOMAIN_ID of its own.

    python scripts/bench_hotloop.py [--seconds 3] [--repeat 3] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))
from bench_floor import percentiles, ros_environ  # noqa: E402

from pneumatic_suspension_ros.domain_ids import reserve_domain_id  # noqa: E402
from pneumatic_suspension_ros.launch.procs import ProcessGroup, StopDeadlines  # noqa: E402

START_TIMEOUT_S = 20.0


def _open(role: str, private: bool, prefix: str) -> tuple[Any, ...]:
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import Imu, JointState

    from pneumatic_suspension_ros.nodes.hot_loop import HotLoop
    from pneumatic_suspension_ros.nodes.qos import QOS_SAMPLES

    out_t, in_t = (Imu, JointState) if role == "ping" else (JointState, Imu)
    out_topic, in_topic = (f"{prefix}_ping", f"{prefix}_pong")
    if role == "echo":
        out_topic, in_topic = in_topic, out_topic
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"hotloop_{role}", context=context)
    pub = node.create_publisher(out_t, out_topic, QOS_SAMPLES)
    got: list[bytes] = []
    sub = node.create_subscription(in_t, in_topic, got.append, QOS_SAMPLES, raw=True)
    hot = HotLoop(node, [sub], private=private)
    return context, node, pub, sub, hot, got


def _matched(pub: Any, sub: Any, deadline: float) -> None:
    while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
        if time.monotonic() > deadline:
            raise SystemExit("bench_hotloop: the other process was not discovered in time")
        time.sleep(0.01)


def run_echo(private: bool, prefix: str, lifetime_s: float) -> int:
    from pneumatic_suspension_ros.wire import JointStateEncoder

    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    context, node, pub, sub, hot, got = _open("echo", private, prefix)
    end = time.monotonic() + lifetime_s
    _matched(pub, sub, end)
    enc = JointStateEncoder()
    while not stop and time.monotonic() < end:
        hot.spin(0.1)
        while got:
            got.pop()
            pub.publish(enc.encode(0, 0, 1.0))
    hot.close()
    node.destroy_node()
    context.try_shutdown()
    return 0


def run_ping(private: bool, prefix: str, seconds: float) -> int:
    from pneumatic_suspension_ros.wire import ImuEncoder

    context, node, pub, sub, hot, got = _open("ping", private, prefix)
    _matched(pub, sub, time.monotonic() + START_TIMEOUT_S)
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
    hot.close()
    node.destroy_node()
    context.try_shutdown()
    return 0


def measure(private: bool, seconds: float, work: Path) -> dict[str, Any]:
    domain, fd = reserve_domain_id()
    env = {**ros_environ(), "ROS_DOMAIN_ID": str(domain)}
    prefix = f"hotloop_{os.getpid()}"
    py = str(ROOT / ".venv" / "bin" / "python")
    base = [py if Path(py).exists() else sys.executable, str(Path(__file__).resolve()),
            "--prefix", prefix, "--private", "1" if private else "0"]
    # both in their own sessions, stopped SIGINT -> TERM -> KILL (launch.procs), before
    # the domain id is released
    try:
        with ProcessGroup(work, env, StopDeadlines(interrupt=5.0, terminate=2.0,
                                                   kill=5.0)) as group:
            group.start([*base, "--role", "echo", "--lifetime",
                         str(seconds + 2 * START_TIMEOUT_S)], name=f"echo_{int(private)}")
            ping = group.start([*base, "--role", "ping", "--seconds", str(seconds)],
                               name=f"ping_{int(private)}")
            try:
                ping.wait(seconds + 3 * START_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                raise SystemExit(f"bench_hotloop: ping still running after "
                                 f"{seconds + 3 * START_TIMEOUT_S} s:\n"
                                 f"{ping.output()[-2000:]}") from None
            lines = [ln for ln in ping.output().splitlines() if ln.startswith("{")]
            if ping.returncode != 0 or not lines:
                raise SystemExit(f"bench_hotloop: ping failed:\n{ping.output()[-2000:]}")
            return json.loads(lines[-1])
    finally:
        os.close(fd)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--role", choices=("ping", "echo"), help=argparse.SUPPRESS)
    p.add_argument("--prefix", default="", help=argparse.SUPPRESS)
    p.add_argument("--private", type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--lifetime", type=float, default=60.0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role == "echo":
        return run_echo(bool(args.private), args.prefix, args.lifetime)
    if args.role == "ping":
        return run_ping(bool(args.private), args.prefix, args.seconds)
    if not (args.seconds > 0) or args.repeat < 1:
        p.error(f"--seconds {args.seconds!r} / --repeat {args.repeat!r}: need positive values")
    work = Path(tempfile.mkdtemp(prefix="bench_hotloop_"))
    results: dict[str, list[dict[str, Any]]] = {"waitset": [], "spin_once": []}
    for _ in range(args.repeat):
        for private in (True, False):
            r = measure(private, args.seconds, work)
            results["waitset" if private else "spin_once"].append(r)
    print(f"bench_hotloop: raw Imu/JointState ping-pong through HotLoop, {args.seconds:g} s x "
          f"{args.repeat}, load {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    for kind, runs in results.items():
        rates = ", ".join(f"{r['round_trips_per_s']:.0f}" for r in runs)
        p50 = ", ".join(f"{r['rtt_p50_ms']:.3f}" for r in runs)
        print(f"  {kind:<9} round trips/s {rates}; RTT p50 {p50} ms")
    ratios = [a["round_trips_per_s"] / b["round_trips_per_s"]
              for a, b in zip(results["waitset"], results["spin_once"])]
    print("  waitset / spin_once, pairwise: " + ", ".join(f"{x:.2f}" for x in ratios))
    if args.json:
        args.json.write_text(json.dumps({**results, "ratios": ratios}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
