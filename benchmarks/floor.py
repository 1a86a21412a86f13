"""The machine's floor: two bare rclpy processes ping-ponging one message as fast as they can.

Why: the suite's 1 kHz loop is one round trip per tick (plant -> sprung_accel ->
controller -> valve_voltage -> plant). Its tick rate and latency mean little
alone, because they depend on the machine and on its load; next to the round
trip rate of two processes that do nothing but answer each other, with the
same QoS and transport, they become a ratio that holds across machines.

Three variants, each in fresh processes, for --seconds (5) after a warm-up:
  raw     raw=True subscriptions, publish() of bytes serialized once (no
          per-message (de)serialization at all: the DDS + rclpy floor);
  object  message objects both ways, the stamp set and read per message;
  udp     raw, with the echo on the controller's transport: UDP on 127.0.0.1
          only (nodes/dds_transport.avoid_shared_memory, which pi_controller
          installs for its fail-safe: docs/HIL.md). The suite's loop crosses
          plant <-> controller on that transport, so this is its own floor;
          raw is what shared memory would give.
  c       udp, with the echo in C on rcl (benchmarks/c_echo.c, compiled here
          by ecu/node/build.py's compiler and rcl, as ecu_controller is): no
          Python at all on the answering side, so its CPU a message is the
          least any rcl node (ecu_controller too) pays a tick on this
          middleware and transport. Only with --variant c or all (it needs a C
          compiler); `both` stays raw, object, udp.
The ping sends the suite's loop pair by default (sensor_msgs/Imu out,
sensor_msgs/JointState back; --message float64 for std_msgs/Float64 both ways),
on QOS_SAMPLES of nodes/common.py (RELIABLE, KEEP_LAST 1000, VOLATILE), with
the caller's Fast DDS environment (FASTDDS_BUILTIN_TRANSPORTS and any profile
file pass through, as run_suite.sh passes them to the nodes), on a
ROS_DOMAIN_ID of its own (pneumatic_suspension_ros/domain_ids.py). Each
process waits on one reusable rcl wait set, as the suite's HotLoop does
(falling back to SingleThreadedExecutor.spin_once where that private API is
missing; the result says which).

    python -m benchmarks.floor [--seconds 5] [--variant raw|object|both]
                               [--message loop|float64] [--json [FILE]]
                               [--cpu-wake-latency on|off]

--cpu-wake-latency on holds the 0 us PM QoS request on /dev/cpu_dma_latency
while measuring (nodes/scheduling.hold_cpu_wake_latency, what plant and
pi_controller hold by default): idle CPUs poll instead of sleeping, so the
floor is measured as a realtime suite runs; off (default) as the machine
idles by itself. Refused (not root) is an error naming the file.

Printed: round trips/s and RTT p50/p99/p99.9 per variant; --json writes the
same dict (to FILE, or to stdout alone without FILE). As a module:
measure_floor(seconds) -> that dict (benchmarks.suite calls it first).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import (
    PAIR_DEADLINES,
    add_json_option,
    install_environ,
    last_json_line,
    load_text,
    pair_topics,
    parser,
    percentiles,
    ping_pong,
    positive,
    stop_requests,
    wait_matched,
    write_json,
)
from pneumatic_suspension_ros.domain_ids import reserve_domain_id
from pneumatic_suspension_ros.launch.procs import ProcessGroup
from pneumatic_suspension_ros.nodes.scheduling import hold_cpu_wake_latency

VARIANTS = ("raw", "object", "udp", "c")
#: what --variant both measures (c needs a C compiler: asked for by name, or all)
DEFAULT_VARIANTS = ("raw", "object", "udp")
#: the variants that publish pre-serialized bytes and take raw
RAW_VARIANTS = ("raw", "udp", "c")
#: the variants whose echo is on the controller's UDP-only participant
UDP_VARIANTS = ("udp", "c")
#: the C echo's source (built into the bench's work folder, on the node's rcl)
C_ECHO_SOURCE = Path(__file__).resolve().parent / "c_echo.c"
#: --message: (ping type, pong type) as "package/msg/Name"
MESSAGES = {
    "loop": ("sensor_msgs/msg/Imu", "sensor_msgs/msg/JointState"),
    "float64": ("std_msgs/msg/Float64", "std_msgs/msg/Float64"),
}
WARMUP_S = 0.5
#: no answer within this long: the ping is sent again (counted as a timeout)
ANSWER_TIMEOUT_S = 1.0
#: how long the two processes may take to start and discover each other
START_TIMEOUT_S = 60.0


# -- the two processes (run as `python -m benchmarks.floor --role ping|echo ...`) --
def _msg_class(name: str) -> type:
    import importlib
    pkg, _, cls = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), cls)


def _example(cls: type) -> Any:
    """The message the suite sends of this type (the small values set), else the default."""
    msg = cls()
    if cls.__name__ == "Imu":
        msg.header.frame_id = "sprung_mass"
        msg.orientation_covariance[0] = -1.0
        msg.angular_velocity_covariance[0] = -1.0
    elif cls.__name__ == "JointState":
        msg.name = ["servo_valve"]
        msg.effort = [0.0]
    return msg


def _set_seq(msg: Any, seq: int) -> None:
    """Carry the round trip number in the stamp (or the value), as the loop carries k."""
    if hasattr(msg, "header"):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(seq, 1_000_000_000)
    else:
        msg.data = float(seq)


def _get_seq(msg: Any) -> int:
    if hasattr(msg, "header"):
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    return int(msg.data)


class _Waiter:
    """Block until one subscription has data, then take everything it holds."""

    def __init__(self, node: Any, sub: Any) -> None:
        self.sub = sub
        self.taken: list[Any] = []
        self.kind = "waitset"
        try:
            from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
            self._ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
        except (ImportError, AttributeError, TypeError):
            from rclpy.executors import SingleThreadedExecutor
            self._ws = None
            self.kind = "spin_once"
            self.executor = SingleThreadedExecutor(context=node.context)
            self.executor.add_node(node)

    def wait(self, timeout_s: float) -> list[Any]:
        """Messages taken within timeout_s (empty on timeout)."""
        if self._ws is None:
            self.taken = []
            self.executor.spin_once(timeout_sec=timeout_s)
            return self.taken
        ws, handle = self._ws, self.sub.handle
        ws.clear_entities()
        ws.add_subscription(handle)
        ws.wait(int(timeout_s * 1e9))
        out = []
        if ws.get_ready_entities("subscription"):
            while True:
                taken = handle.take_message(self.sub.msg_type, self.sub.raw)
                if taken is None:
                    break
                out.append(taken[0])
        return out

    def on_message(self, msg: Any) -> None:  # the spin_once path's callback
        self.taken.append(msg)


def _open(role: str, variant: str, message: str, prefix: str) -> tuple[Any, ...]:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pneumatic_suspension_ros.nodes.qos import QOS_SAMPLES

    ping_t, pong_t = (_msg_class(n) for n in MESSAGES[message])
    out_t, in_t = (ping_t, pong_t) if role == "ping" else (pong_t, ping_t)
    out_topic, in_topic = pair_topics(role, prefix)
    if variant in UDP_VARIANTS and role == "echo":  # the controller's participant (before init)
        from pneumatic_suspension_ros.nodes.dds_transport import avoid_shared_memory
        avoid_shared_memory()
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f"floor_{role}", context=context)
    pub = node.create_publisher(out_t, out_topic, QOS_SAMPLES)
    raw = variant in RAW_VARIANTS
    waiter: _Waiter | None = None

    def callback(msg: Any) -> None:
        if waiter is not None:
            waiter.on_message(msg)

    sub = node.create_subscription(in_t, in_topic, callback, QOS_SAMPLES, raw=raw)
    waiter = _Waiter(node, sub)
    return context, node, pub, sub, waiter, _example(out_t)


def run_echo(variant: str, message: str, prefix: str, lifetime_s: float) -> int:
    """Answer every ping until SIGINT/SIGTERM or lifetime_s (never outlive the bench)."""
    from rclpy.serialization import serialize_message

    stop = stop_requests()
    context, node, pub, sub, waiter, pong = _open("echo", variant, message, prefix)
    end = time.monotonic() + lifetime_s
    wait_matched(pub, sub, end, "bench_floor")
    print("ready", flush=True)
    raw = serialize_message(pong) if variant in RAW_VARIANTS else None
    publish = pub.publish
    answers, cpu_first, cpu_last = 0, 0.0, 0.0
    while not stop and time.monotonic() < end:
        got = waiter.wait(0.1)
        if got and not answers:
            cpu_first = time.process_time()  # the process's CPU, every thread (Fast DDS's too)
        for msg in got:
            if raw is not None:
                publish(raw)
            else:
                _set_seq(pong, _get_seq(msg))
                publish(pong)
            answers += 1
        if got:
            cpu_last = time.process_time()
    # the CPU of answering (first to last answer), for the bench's CPU per round trip
    print(json.dumps({"answers": answers, "cpu_s": cpu_last - cpu_first}), flush=True)
    node.destroy_node()
    context.try_shutdown()
    return 0


def run_ping(variant: str, message: str, prefix: str, seconds: float, warmup_s: float) -> int:
    """Ping, wait for the answer, repeat; print one JSON line with the figures."""
    from rclpy.serialization import serialize_message

    context, node, pub, sub, waiter, ping = _open("ping", variant, message, prefix)
    wait_matched(pub, sub, time.monotonic() + START_TIMEOUT_S, "bench_floor")
    raw = serialize_message(ping) if variant in RAW_VARIANTS else None
    publish, wait, clock = pub.publish, waiter.wait, time.monotonic_ns
    rtts: list[int] = []
    timeouts = 0
    mismatched = 0
    seq = 0
    # warm-up: discovery of the echo's writer may finish after ours; resend until answered
    end = time.monotonic() + warmup_s
    answered = 0
    while time.monotonic() < end or answered == 0:
        publish(raw if raw is not None else ping)
        if wait(0.2):
            answered += 1
        elif time.monotonic() > end + START_TIMEOUT_S:
            raise SystemExit("bench_floor: no answer from the echo process")
    while wait(0.2):  # late answers to resent pings must not count as round trips
        pass
    t_start, cpu_start = clock(), time.process_time()
    t_end = t_start + int(seconds * 1e9)
    timeout_ns = int(ANSWER_TIMEOUT_S * 1e9)
    while True:
        seq += 1
        if raw is None:
            _set_seq(ping, seq)
        t0 = clock()
        if t0 >= t_end:
            break
        publish(raw if raw is not None else ping)
        got = wait(ANSWER_TIMEOUT_S)
        while not got and clock() - t0 < timeout_ns:
            got = wait(ANSWER_TIMEOUT_S)
        t1 = clock()
        if not got:
            timeouts += 1
            continue
        if raw is None and _get_seq(got[-1]) != seq:
            mismatched += 1
            continue
        rtts.append(t1 - t0)
    elapsed, cpu_s = (clock() - t_start) * 1e-9, time.process_time() - cpu_start
    node.destroy_node()
    context.try_shutdown()
    p50, p99, p999 = percentiles(rtts, (50, 99, 99.9))
    print(json.dumps({
        "round_trips": len(rtts), "seconds": elapsed,
        "round_trips_per_s": len(rtts) / elapsed if elapsed > 0 else math.nan,
        "rtt_p50_ms": p50 * 1e-6, "rtt_p99_ms": p99 * 1e-6, "rtt_p999_ms": p999 * 1e-6,
        "rtt_max_ms": max(rtts) * 1e-6 if rtts else math.nan,
        "timeouts": timeouts, "mismatched": mismatched, "loop": waiter.kind,
        "ping_cpu_s": cpu_s,
    }), flush=True)
    return 0


# -- the bench (parent) -------------------------------------------------------------
def transport_text(env: dict[str, str]) -> str:
    """What Fast DDS will use, from the variables that change it."""
    text = env.get("FASTDDS_BUILTIN_TRANSPORTS") or "DEFAULT (SHM + UDPv4)"
    if env.get("ROS_AUTOMATIC_DISCOVERY_RANGE"):
        text += f", discovery {env['ROS_AUTOMATIC_DISCOVERY_RANGE']}"
    profile = env.get("FASTDDS_DEFAULT_PROFILES_FILE") or env.get("FASTRTPS_DEFAULT_PROFILES_FILE")
    return f"{env.get('RMW_IMPLEMENTATION', 'rmw default')}, FASTDDS_BUILTIN_TRANSPORTS=" \
        f"{text}" + (f", profile {profile}" if profile else "")


def measure_variant(variant: str, seconds: float, env: dict[str, str], work: Path,
                    message: str = "loop", warmup_s: float = WARMUP_S) -> dict[str, Any]:
    """One variant in two fresh processes; the ping's figures."""
    if variant not in VARIANTS:
        raise ValueError(f"variant {variant!r}: one of {', '.join(VARIANTS)}")
    if message not in MESSAGES:
        raise ValueError(f"message {message!r}: one of {', '.join(MESSAGES)}")
    if not (seconds > 0 and math.isfinite(seconds)):
        raise ValueError(f"seconds {seconds!r}: need a positive number")
    if variant == "c" and message != "loop":
        raise ValueError(f"message {message!r}: the C echo answers the loop pair only")
    prefix = f"floor_{variant}_{os.getpid()}"
    args = ["--variant", variant, "--message", message, "--prefix", prefix]
    lifetime = seconds + warmup_s + 2 * START_TIMEOUT_S
    echo = (c_echo_cmd(work, prefix, lifetime), _udp_environ(env)) if variant == "c" else None
    # both in their own sessions, stopped SIGINT -> TERM -> KILL (launch.procs)
    with ProcessGroup(work, env, PAIR_DEADLINES) as group:
        figures, echo_said = ping_pong(
            group, "floor", args, variant, ["--lifetime", lifetime],
            ["--seconds", seconds, "--warmup", warmup_s], lifetime, echo=echo)
    figures.update(cpu_per_round_trip(figures, echo_said))
    return figures


def build_c_echo(work: Path) -> Path:
    """benchmarks/c_echo.c compiled on ecu_controller's rcl; RuntimeError naming why not."""
    sys.path.insert(0, str(C_ECHO_SOURCE.parent.parent / "ecu" / "node"))
    try:
        import build as ecu_build  # ecu/node/build.py: standard library only
    finally:
        sys.path.pop(0)
    cc = ecu_build.find_compiler()
    if cc is None:
        raise RuntimeError(f"bench_floor: variant c: {ecu_build.NO_COMPILER}")
    out = work / "c_echo"
    cmd = ecu_build.command(cc, ecu_build.find_ros(), out, srcs=[C_ECHO_SOURCE])
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"bench_floor: variant c: {Path(cc).name} failed on {C_ECHO_SOURCE}:"
                           f"\n{done.stderr.strip()}")
    return out


def c_echo_cmd(work: Path, prefix: str, lifetime: float) -> list[str]:
    """The C echo's command line: its topics, the suite's pong as CDR hex, its lifetime."""
    from rclpy.serialization import serialize_message

    out_topic, in_topic = pair_topics("echo", prefix)
    pong = _example(_msg_class(MESSAGES["loop"][1]))
    return [str(build_c_echo(work)), in_topic, out_topic, serialize_message(pong).hex(),
            f"{lifetime:g}"]


def _udp_environ(env: dict[str, str]) -> dict[str, str]:
    """`env` with the controller's UDP-only participant: what avoid_shared_memory does
    inside a Python echo before rclpy.init, done for the C one before it starts."""
    from pneumatic_suspension_ros.nodes.dds_transport import avoid_shared_memory

    out = dict(env)
    avoid_shared_memory(out)
    return out


def cpu_per_round_trip(ping: dict[str, Any], echo_output: str) -> dict[str, float]:
    """CPU µs a round trip: the ping's over its round trips, the echo's over its answers.

    Both are process CPU (every thread: rclpy's and Fast DDS's), so the sum is
    what one round trip costs the machine, set beside the suite's CPU a tick.
    NaN where the echo said nothing (killed) or answered nothing.
    """
    echo = last_json_line(echo_output, '{"answers"') or {"answers": 0, "cpu_s": math.nan}
    n = ping["round_trips"]
    ping_us = ping["ping_cpu_s"] / n * 1e6 if n else math.nan
    echo_us = echo["cpu_s"] / echo["answers"] * 1e6 if echo["answers"] else math.nan
    return {"ping_cpu_us": ping_us, "echo_cpu_us": echo_us, "cpu_us": ping_us + echo_us}


class _Refusals:
    """hold_cpu_wake_latency's logger here: what it says, kept for the error."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, text: str) -> None:
        self.lines.append(text)

    warning = info


def measure_floor(seconds: float = 5.0, variants: tuple[str, ...] = DEFAULT_VARIANTS,
                  message: str = "loop", env: dict[str, str] | None = None,
                  wake: bool = False) -> dict[str, Any]:
    """Round trips/s and RTT percentiles of each variant, with what they were measured on.

    `wake`: with the 0 us PM QoS request held (RuntimeError where refused).
    """
    held = None
    if wake:
        said = _Refusals()
        held = hold_cpu_wake_latency("on", said)
        if held is None:
            raise RuntimeError(f"bench_floor: {'; '.join(said.lines)}")
    try:
        result = _measure_floor(seconds, variants, message, env)
    finally:
        if held is not None:
            held.close()
    result["cpu_wake_latency"] = "on" if wake else "off"
    return result


def _measure_floor(seconds: float, variants: tuple[str, ...], message: str,
                   env: dict[str, str] | None) -> dict[str, Any]:
    env = dict(install_environ("bench_floor") if env is None else env)
    domain_id, lock_fd = reserve_domain_id()
    work = Path(tempfile.mkdtemp(prefix="bench_floor_"))
    # discovery on this host, as run_suite.sh gives the nodes (rmw then sets up shared
    # memory + UDP on 127.0.0.1, and the udp variant's echo the controller's profile)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_LOG_DIR=str(work / "ros_log"),
               PYTHONUNBUFFERED="1", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("ROS_STATIC_PEERS", None)
    result: dict[str, Any] = {
        "seconds": seconds, "message": "->".join(MESSAGES[message]),
        "transport": transport_text(env), "domain_id": domain_id,
        "load": os.getloadavg()[0], "cpus": os.cpu_count(),
    }
    try:
        for variant in variants:
            result[variant] = measure_variant(variant, seconds, env, work, message)
    finally:
        os.close(lock_fd)
        shutil.rmtree(work, ignore_errors=True)  # a failure's log tails are in its error
    return result


def summary_lines(floor: dict[str, Any]) -> list[str]:
    """The printed table of measure_floor's result."""
    idle = ("0 us PM QoS request held: idle CPUs poll"
            if floor.get("cpu_wake_latency") == "on" else "idle CPUs as the machine has them")
    lines = [f"bench_floor: 2 bare rclpy processes, {floor['message']}, {floor['seconds']:g} s "
             f"per variant, QOS_SAMPLES, {floor['transport']}, {idle}, "
             f"{load_text(floor['load'])}"]
    for variant in VARIANTS:
        f = floor.get(variant)
        if f is None:
            continue
        lines.append(
            f"  {variant:<6}  {f['round_trips_per_s']:8.1f} round trips/s  RTT p50/p99/p99.9 "
            f"{f['rtt_p50_ms']:.3f}/{f['rtt_p99_ms']:.3f}/{f['rtt_p999_ms']:.3f} ms "
            f"(max {f['rtt_max_ms']:.3f}; {f['round_trips']} round trips, {f['timeouts']} "
            f"timeouts, {f['loop']})")
        if math.isfinite(f.get("cpu_us", math.nan)):
            lines.append(f"          CPU {f['cpu_us']:.1f} us a round trip (ping "
                         f"{f['ping_cpu_us']:.1f} + echo {f['echo_cpu_us']:.1f})")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--seconds", type=positive(), default=5.0,
                   help="measured seconds per variant (5)")
    p.add_argument("--variant", choices=(*VARIANTS, "both", "all"), default="both",
                   help="both: raw, object and udp; all: those and c (the C echo)")
    p.add_argument("--message", choices=tuple(MESSAGES), default="loop",
                   help="loop: Imu -> JointState (the suite's pair); float64: Float64 both ways")
    add_json_option(p)
    p.add_argument("--cpu-wake-latency", choices=("on", "off"), default="off",
                   help="hold the 0 us PM QoS request while measuring (off)")
    # the two processes' own arguments (the bench starts them)
    p.add_argument("--role", choices=("ping", "echo"), help=argparse.SUPPRESS)
    p.add_argument("--prefix", default="floor", help=argparse.SUPPRESS)
    p.add_argument("--warmup", type=float, default=WARMUP_S, help=argparse.SUPPRESS)
    p.add_argument("--lifetime", type=float, default=600.0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role == "echo":
        return run_echo(args.variant, args.message, args.prefix, args.lifetime)
    if args.role == "ping":
        return run_ping(args.variant, args.message, args.prefix, args.seconds, args.warmup)
    variants = {"both": DEFAULT_VARIANTS, "all": VARIANTS}.get(args.variant, (args.variant,))
    try:
        floor = measure_floor(args.seconds, variants, args.message,
                              wake=args.cpu_wake_latency == "on")
    except RuntimeError as exc:
        print(exc, file=sys.stderr)
        return 1
    if write_json(args.json, floor):
        return 0
    print("\n".join(summary_lines(floor)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
