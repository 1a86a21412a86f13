"""Fail-safe benchmark: how late does the controller's 0 V leave after its input dies?

    python -m benchmarks.failsafe                       # 100 trials over UDP and over SHM
    python -m benchmarks.failsafe --trials 20 --transports udp --json failsafe.json

One pi_controller (the colcon install, realtime, config/rig_accel_only.yaml,
`stale_ticks` 5 by default), a bag_recorder on sprung_accel, valve_voltage
and /diagnostics, and a probe (an rclpy node in this process) stay up for the
whole run. Each trial starts a fresh feeder process (this module with
--feeder) that plays the plant: it subscribes valve_voltage like the plant
does and publishes sprung_accel at 1 kHz until, after a random 0.2-2.5 s (the
window in which discovery and matching of the new participant are still
going on), its process group is SIGKILLed: no last message, a dead reader
left matched on the controller's valve_voltage writer.

Two figures per trial:
  controller  last good sample -> 0 V publish returned, on the controller's
              steady clock, from its log line "fail-safe: 0 V sent X ms after
              the last good sample" (the send time, not the detection time)
  probe       last sprung_accel received -> first 0 V received at the probe
              (an rclpy executor in Python: includes its own delivery delay)

Transports (discovery limited to this host, as in the tests): udp = every
process on UDP only (nodes/dds_transport.py; with ROS_AUTOMATIC_DISCOVERY_RANGE
=LOCALHOST, rmw_fastrtps ignores FASTDDS_BUILTIN_TRANSPORTS=UDPv4 and uses
shared memory anyway); shm = rmw_fastrtps's LOCALHOST default for the others
(shared memory among them, plus UDP), the controller keeping itself on UDP.

Prints p50/p99/max per transport and the number of trials over the limit
(`stale_ticks` + --limit-slack-ms, default 5 ms). Exit code 0 when every trial
of every transport is within the limit, 1 otherwise, 2 when it could not run.
A test (test/test_hil_plant_kill.py) runs the same trials, fewer of them, via
run_trials().
"""

from __future__ import annotations

import argparse
import math
import os
import random
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.common import (
    LIB,
    ROOT,
    install_environ,
    load_text,
    parser as common_parser,
    percentiles,
    positive,
    start_helper,
    topic_list,
    write_json,
)
from pneumatic_suspension_ros.domain_ids import reserve_domain_id
from pneumatic_suspension_ros.launch.procs import LoggedProcess, ProcessGroup, ros_environ
from pneumatic_suspension_ros.nodes.dds_transport import avoid_shared_memory
from pneumatic_suspension_ros.nodes.pi_controller import FAILSAFE_LOG_RE

CONFIG = ROOT / "config" / "rig_accel_only.yaml"
DT_NS = 1_000_000
#: the detection line (every controller version): ROS log wall time, age at detection
DETECT_RE = re.compile(r"\[ERROR\] \[([0-9.]+)\] \[pi_controller\]: sprung_accel stale: "
                       r"no good sample for ([0-9.]+) ms")
TRANSPORTS = ("udp", "shm")


# -- environment ---------------------------------------------------------------------
def transport_env(base: dict[str, str], transport: str, domain_id: int,
                  log_dir: Path) -> dict[str, str]:
    """The nodes' environment: own domain, this host only, the transport under test."""
    if transport not in TRANSPORTS:
        raise ValueError(f"transport: {transport!r} is not one of {', '.join(TRANSPORTS)}")
    env = ros_environ({k: v for k, v in base.items() if k != "FASTDDS_BUILTIN_TRANSPORTS"},
                      domain_id, rmw="rmw_fastrtps_cpp")
    env["ROS_LOG_DIR"] = str(log_dir)
    if transport == "udp":  # every process: FASTDDS_BUILTIN_TRANSPORTS alone is not enough
        avoid_shared_memory(env)
    return env


# -- the feeder (a plant stand-in, run as its own process) ------------------------------
def _realtime_priority(priority: int) -> bool:
    """SCHED_FIFO for every thread of this process (False: not permitted, or 0)."""
    if priority <= 0:
        return False
    try:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        return False
    return True


def feeder(subscribers: int, priority: int) -> int:
    """Publish sprung_accel at 1 kHz (stamps k*dt) once `subscribers` listen; until killed."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import Imu, JointState

    from pneumatic_suspension_ros.nodes.qos import QOS_SAMPLES

    # started ahead of its trial (imports take a second): the participant, and with it
    # discovery, begins when the bench says go
    if not sys.stdin.readline():
        return 0
    rclpy.init()
    node = rclpy.create_node("failsafe_feeder")
    pub = node.create_publisher(Imu, "sprung_accel", QOS_SAMPLES)
    # like the plant: a reader of valve_voltage and road_height, which die with this process
    # (the road keeps writing to the dead reader at 1 kHz, as in the real suite)
    node.create_subscription(JointState, "valve_voltage", lambda _m: None, QOS_SAMPLES)
    node.create_subscription(PointStamped, "road_height", lambda _m: None, QOS_SAMPLES)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    # a plant runs at real-time priority on a rig host; without it, on a loaded machine
    # the feeder's own stalls (> stale_ticks) would be what the controller reacts to
    fifo = _realtime_priority(priority)
    while pub.get_subscription_count() < subscribers:
        executor.spin_once(timeout_sec=0.01)
    print(f"feeder: {pub.get_subscription_count()} subscribers, publishing"
          + (f", SCHED_FIFO {priority}" if fifo else ""), flush=True)
    msg = Imu()
    msg.orientation_covariance[0] = -1.0
    t0 = time.monotonic_ns()
    base = t0 // DT_NS * DT_NS  # every feeder's stamps are newer than the last one's
    k = 0
    while True:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(base + k * DT_NS,
                                                                1_000_000_000)
        msg.linear_acceleration.z = 0.5 * math.sin(2 * math.pi * k * 1e-3)
        pub.publish(msg)
        k += 1
        executor.spin_once(timeout_sec=0.0)
        delay = (t0 + k * DT_NS - time.monotonic_ns()) * 1e-9
        if delay > 0:
            time.sleep(delay)


# -- the probe ---------------------------------------------------------------------------
class Probe:
    """In-process listener: receive times of sprung_accel and of valve_voltage 0 V."""

    def __init__(self, env: dict[str, str]) -> None:
        for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION",
                    "FASTDDS_BUILTIN_TRANSPORTS", "FASTRTPS_DEFAULT_PROFILES_FILE"):
            if key in env:
                os.environ[key] = env[key]
            else:
                os.environ.pop(key, None)
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import Imu, JointState

        from pneumatic_suspension_ros.nodes.qos import QOS_SAMPLES

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("failsafe_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.last_accel: tuple[float, int] | None = None   # (receive time, stamp ns)
        self.zeros: list[tuple[float, int]] = []
        self.node.create_subscription(Imu, "sprung_accel", self._on_accel, QOS_SAMPLES)
        self.node.create_subscription(JointState, "valve_voltage", self._on_volts, QOS_SAMPLES)

    def _on_accel(self, msg: Any) -> None:
        s = msg.header.stamp
        self.last_accel = (time.monotonic(), s.sec * 1_000_000_000 + s.nanosec)

    def _on_volts(self, msg: Any) -> None:
        if msg.effort[0] == 0.0:
            s = msg.header.stamp
            self.zeros.append((time.monotonic(), s.sec * 1_000_000_000 + s.nanosec))

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.005, max(end - time.monotonic(), 0.0)))

    def spin_until(self, predicate: Any, timeout: float) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            got = predicate()
            if got:
                return got
            self.executor.spin_once(timeout_sec=0.005)
        return predicate()

    def count_subscribers(self, topic: str) -> int:
        return self.node.count_subscribers(topic)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


# -- trials -------------------------------------------------------------------------------
@dataclass
class Trial:
    """One SIGKILL of the feeder and what the controller and the probe saw."""

    transport: str
    index: int
    run_s: float                   # how long the feeder published before its SIGKILL
    sent_ms: float = math.nan      # controller: last good sample -> 0 V publish returned
    detected_ms: float = math.nan  # controller: last good sample -> stale detected
    probe_ms: float = math.nan     # probe: last sprung_accel -> first 0 V received
    killed_at: float = math.nan    # wall clock (the nodes' log lines carry it too)
    error: str = ""


@dataclass
class TrialSet:
    transport: str
    stale_ticks: int
    trials: list[Trial] = field(default_factory=list)
    controller_log: str = ""

    def sent(self) -> list[float]:
        return [t.sent_ms for t in self.trials]

    def within(self, limit_ms: float) -> bool:
        return all(not t.error and t.sent_ms <= limit_ms for t in self.trials)


def run_trials(transport: str, trials: int, work: Path, base_env: dict[str, str] | None = None,
               stale_ticks: int = 5, recorder: bool = True, seed: int = 1,
               min_run_s: float = 0.2, max_run_s: float = 2.5,
               progress: bool = False, controller: list[str] | None = None,
               extra_params: tuple[str, ...] = (), feeder_priority: int = 40,
               road: bool = True) -> TrialSet:
    """Run `trials` feeder kills against one controller; nothing raises on a late 0 V."""
    work.mkdir(parents=True, exist_ok=True)
    domain_id, lock_fd = reserve_domain_id()
    env = transport_env(install_environ("bench_failsafe", needs="pi_controller")
                        if base_env is None else base_env, transport, domain_id,
                        work / "ros_log")
    rng = random.Random(seed)
    # every process in its own session, stopped SIGINT -> TERM -> KILL (launch.procs)
    group = ProcessGroup(work, env)
    result = TrialSet(transport, stale_ticks)
    ctrl_log = work / f"pi_controller_{transport}.log"
    probe: Probe | None = None
    try:
        common = ["--ros-args", "--params-file", CONFIG, "-p", "mode:=realtime",
                  "-p", "duration:=3600.0"]
        ctrl = group.start([*(controller or [LIB / "pi_controller"]), *common,
                            "-p", f"stale_ticks:={stale_ticks}", *extra_params],
                           name=ctrl_log.stem)
        if road:
            group.start([LIB / "road_profile", *common, "-p", "wait_subscribers:=1"],
                        name=f"road_profile_{transport}")
        listeners = 2  # the controller and the probe
        if recorder:
            topics = topic_list(["sprung_accel", "valve_voltage", "/diagnostics"])
            group.start([LIB / "bag_recorder", "--ros-args", "-p",
                         f"output:={work / ('bag_' + transport)}", "-p",
                         f"topics:={topics}", "-p", "flush_period:=0.2"],
                        name=f"bag_recorder_{transport}")
            listeners += 1
        probe = Probe(env)

        def start_feeder() -> LoggedProcess:
            return start_helper(group, "failsafe", ["--feeder", "--subscribers", listeners,
                                                    "--feeder-priority", feeder_priority],
                                name=f"feeder_{transport}", stdin=subprocess.PIPE)

        ahead: LoggedProcess | None = None
        previous_stamp = -1
        for i in range(trials):
            trial = Trial(transport, i, rng.uniform(min_run_s, max_run_s))
            result.trials.append(trial)
            if ctrl.poll() is not None:
                trial.error = f"pi_controller exited with {ctrl.returncode}"
                break
            if recorder and i == 0:  # the recorder subscribes once it has seen the publisher
                probe.spin_until(lambda: probe.count_subscribers("/valve_voltage") >= 2, 30.0)
            feed = ahead or start_feeder()
            assert feed.stdin is not None
            feed.stdin.write(b"go\n")
            feed.stdin.flush()
            ahead = start_feeder() if i + 1 < trials else None
            # a sample of this feeder (stamps grow across feeders), not a late one of the last
            first = probe.spin_until(
                lambda: probe.last_accel and probe.last_accel[1] > previous_stamp, 60.0)
            if not first:
                trial.error = "the feeder never published"
                group.stop(feed)
                continue
            probe.spin(trial.run_s)
            probe.zeros.clear()
            feed.signal_group(signal.SIGKILL)
            trial.killed_at = time.time()
            feed.wait(5.0)
            probe.spin(0.05)  # the last samples in flight
            last_t, last_stamp = probe.last_accel
            previous_stamp = last_stamp
            zero = probe.spin_until(
                lambda: next((z for z in probe.zeros if z[1] > last_stamp), None), 5.0)
            if zero:
                trial.probe_ms = (zero[0] - last_t) * 1e3
            # the controller's line about the feeder's last sample: the first trip at or
            # after the newest sample the probe saw (stamps grow across feeders); polled,
            # no fixed wait: a line is matched whole, and one trip follows each death
            deadline = time.monotonic() + 5.0
            line = None
            while line is None and time.monotonic() < deadline:
                after = [f for f in FAILSAFE_LOG_RE.findall(ctrl_log.read_text(errors="replace"))
                         if int(f[1]) >= last_stamp]
                if after:
                    line = min(after, key=lambda f: int(f[1]))
                else:
                    probe.spin(0.02)
            old = [float(v) for t, v in DETECT_RE.findall(ctrl_log.read_text(errors="replace"))
                   if float(t) > trial.killed_at] if line is None else []
            if line is not None:
                trial.sent_ms, trial.detected_ms = float(line[0]), float(line[2])
            elif old:  # a controller that logs its detection only: the send came after it
                trial.sent_ms = trial.detected_ms = old[0]
            else:
                trial.error = f"no fail-safe log line about the last sample {last_stamp}"
            if not zero and not trial.error:
                trial.error = "the probe never received the 0 V"
            probe.last_accel = None
            probe.zeros.clear()
            group.stop(feed)  # reaped, its log closed (already dead: nothing to wait for)
            if progress:
                print(f"  {transport} #{i:3d}: run {trial.run_s:4.2f} s, 0 V sent "
                      f"{trial.sent_ms:7.2f} ms, probe {trial.probe_ms:7.2f} ms, killed at "
                      f"{trial.killed_at:.3f}"
                      + (f"  ERROR {trial.error}" if trial.error else ""), flush=True)
    finally:
        if probe is not None:
            probe.close()
        group.stop_all()
        os.close(lock_fd)
        result.controller_log = ctrl_log.read_text(errors="replace") if ctrl_log.exists() else ""
    return result


# -- report --------------------------------------------------------------------------------
def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile (q in [0, 100]) of the finite values; nan when none."""
    return percentiles(values, (q,))[0]


def describe(values: list[float]) -> str:
    return (f"p50 {percentile(values, 50):7.2f}  p99 {percentile(values, 99):7.2f}  "
            f"max {percentile(values, 100):7.2f} ms")


def main(argv: list[str] | None = None) -> int:
    parser = common_parser(__doc__)
    parser.add_argument("--trials", type=positive(int), default=100,
                        help="kills per transport (100)")
    parser.add_argument("--transports", default="udp,shm",
                        help="comma-separated: udp, shm (default both)")
    parser.add_argument("--stale-ticks", type=int, default=5)
    parser.add_argument("--limit-slack-ms", type=float, default=5.0,
                        help="allowed lateness after stale_ticks (5 ms)")
    parser.add_argument("--no-recorder", action="store_true", help="no bag_recorder listening")
    parser.add_argument("--no-road", action="store_true",
                        help="no road_profile writing road_height to the feeder")
    parser.add_argument("--json", type=Path, help="write every trial here")
    parser.add_argument("--keep", type=Path,
                        help="keep the node logs and bags in this folder (default: a temp one)")
    parser.add_argument("--quiet", action="store_true", help="no line per trial")
    parser.add_argument("--controller", help="command that starts the controller instead of "
                        "the installed pi_controller (e.g. an instrumented copy)")
    parser.add_argument("-p", "--param", action="append", default=[],
                        help="extra controller parameter NAME:=VALUE (repeatable)")
    parser.add_argument("--feeder", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--subscribers", type=int, default=3, help=argparse.SUPPRESS)
    parser.add_argument("--feeder-priority", type=int, default=40,
                        help="SCHED_FIFO priority of the feeder when permitted (0: normal)")
    args = parser.parse_args(argv)
    if args.feeder:
        return feeder(args.subscribers, args.feeder_priority)
    transports = [t.strip() for t in args.transports.split(",") if t.strip()]
    for t in transports:
        if t not in TRANSPORTS:
            parser.error(f"--transports: {t!r} is not one of {', '.join(TRANSPORTS)}")
    limit = args.stale_ticks * DT_NS * 1e-6 + args.limit_slack_ms
    base = install_environ("bench_failsafe", needs="pi_controller")
    load = os.getloadavg()
    print(f"bench_failsafe: {args.trials} trials per transport, stale_ticks "
          f"{args.stale_ticks}, limit {limit:g} ms, recorder {not args.no_recorder}, "
          f"{load_text(load[0])}")
    sets: list[TrialSet] = []
    with tempfile.TemporaryDirectory(prefix="bench_failsafe_") as tmp:
        work = args.keep or Path(tmp)
        for transport in transports:
            sets.append(run_trials(transport, args.trials, work / transport, base,
                                   args.stale_ticks, not args.no_recorder,
                                   progress=not args.quiet,
                                   controller=shlex.split(args.controller)
                                   if args.controller else None,
                                   extra_params=tuple(x for p in args.param for x in ("-p", p)),
                                   feeder_priority=args.feeder_priority,
                                   road=not args.no_road))
    ok = True
    print(f"\nlast good sample -> 0 V (limit {limit:g} ms on the controller's clock)")
    for s in sets:
        bad = [t for t in s.trials if t.error or not t.sent_ms <= limit]
        ok = ok and not bad and len(s.trials) == args.trials
        print(f"  {s.transport:4s} controller {describe(s.sent())}   "
              f"({len(s.trials) - len(bad)}/{args.trials} within)")
        print(f"  {s.transport:4s} probe      {describe([t.probe_ms for t in s.trials])}")
        for t in bad:
            print(f"    trial {t.index}: sent {t.sent_ms:.2f} ms {t.error}")
    write_json(args.json, {"limit_ms": limit, "load_average": load,
                           "trials": [asdict(t) for s in sets for t in s.trials]})
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
