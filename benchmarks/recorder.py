"""Benchmark bag_recorder: CPU share and dropped messages at the suite's data rate.

A synthetic publisher (this module re-run with --publish) sends the suite's
five 1 kHz topics (road_height, sprung_accel, sprung_displacement,
air_spring_pressure, suspension_state with every PlantSample field) for
--duration seconds; bag_recorder records them. The suite runs record the real
nodes (road_profile, plant, pi_controller, rms_metrics) instead, six topics,
in lockstep (as fast as the loop goes) and in realtime mode (1 kHz wall clock). CPU share is (utime + stime) / wall time of the
recorder process from /proc/<pid>/stat, sampled every 0.1 s and taken over
the span of the bag's messages; dropped = published - recorded per topic.

    python -m benchmarks.recorder [--duration 20] [--runs synthetic,lockstep,realtime]
                                  [--rate 1000] [--params FILE] [--keep DIR] [--json [FILE]]

Run after `make setup` (uses the installed bag_recorder when present, else
`python -m pneumatic_suspension_ros.nodes.bag_recorder` from the source tree).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import (
    ROOT,
    add_json_option,
    node_cmd,
    param_args,
    parser,
    positive,
    start_helper,
    topic_list,
    write_json,
)
from benchmarks.procfs import CpuMonitor
from pneumatic_suspension_ros.bag import BagReader
from pneumatic_suspension_ros.domain_ids import reserve_domain_id
from pneumatic_suspension_ros.launch.graph import recorded_topics, subscriber_counts
from pneumatic_suspension_ros.launch.procs import LoggedProcess, ProcessGroup
from pneumatic_suspension_ros.model.config_io import load_suite_config

TOPICS = ("road_height", "sprung_accel", "sprung_displacement", "air_spring_pressure",
          "suspension_state")
STATE_NAMES = ("sprung_displacement", "sprung_velocity", "sprung_accel",
               "unsprung_displacement", "unsprung_velocity", "unsprung_accel",
               "air_mass_displacement", "air_mass_velocity", "load_pressure",
               "spool_position", "air_spring_pressure", "pneumatic_force", "actuator_force",
               "suspension_travel", "tyre_force", "road_height", "valve_voltage")


def publish(duration: float, rate: float, ready_file: str, done_file: str) -> int:
    """The synthetic suite: one process, five RELIABLE KEEP_LAST 1000 publishers."""
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import FluidPressure, Imu, JointState

    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                     depth=1000, durability=DurabilityPolicy.VOLATILE)
    types = {"road_height": PointStamped, "sprung_accel": Imu,
             "sprung_displacement": PointStamped, "air_spring_pressure": FluidPressure,
             "suspension_state": JointState}
    rclpy.init()
    node = Node("bench_publisher")
    pubs = {t: node.create_publisher(types[t], t, qos) for t in TOPICS}
    while any(p.get_subscription_count() == 0 for p in pubs.values()):
        time.sleep(0.02)
    time.sleep(0.5)
    msgs = {t: types[t]() for t in TOPICS}
    msgs["suspension_state"].name = list(STATE_NAMES)
    Path(ready_file).write_text(str(time.time()))
    n = round(duration * rate)
    period = 1.0 / rate
    start = time.monotonic()
    for k in range(n):
        delay = start + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        sec, nsec = divmod(round(k * period * 1e9), 1_000_000_000)
        for t, msg in msgs.items():
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            if t == "sprung_accel":
                msg.linear_acceleration.z = float(k)
            elif t == "air_spring_pressure":
                msg.fluid_pressure = 4e5 + k
            elif t == "suspension_state":
                msg.position = [float(k)] * len(STATE_NAMES)
            else:
                msg.point.z = float(k)
            pubs[t].publish(msg)
    for p in pubs.values():
        p.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
    Path(done_file).write_text(json.dumps({"published": n, "seconds": time.monotonic() - start}))
    node.destroy_node()
    rclpy.shutdown()
    return 0


def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return env


def _wait_log(path: Path, text: str, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while text not in path.read_text(errors="replace"):
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"{path.name}: no {text!r}:\n" + path.read_text()[-3000:])
        time.sleep(0.02)


def _result(bag: Path, rec_rc: int, monitor: CpuMonitor, expected: dict[str, int],
            duration: float, rate: float, extra: dict) -> dict:
    reader = BagReader(bag)
    counts = reader.topic_counts()
    size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
    t0, t1 = reader.start_ns * 1e-9, reader.end_ns * 1e-9
    return {
        "duration_s": duration, "rate_hz": rate, "topics": len(expected),
        "recorder_exit_code": rec_rc,
        "recorder_cpu_share": monitor.share(t0, t1),
        "window_s": t1 - t0,
        "expected": expected,
        "recorded": {t: counts.get(t, 0) for t in expected},
        "dropped": {t: n - counts.get(t, 0) for t, n in expected.items()},
        "bag_bytes": size, "bag_mb_per_s": size / 1e6 / max(t1 - t0, 1e-9),
        "bag": str(bag), **extra,
    }


def bench(duration: float, rate: float, keep: Path | None) -> dict:
    """Synthetic suite: this script as publisher of the five 1 kHz topics."""
    work = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    bag = (keep if keep is not None else work / "bag")
    domain, lock_fd = reserve_domain_id()
    env = _env(domain)
    ready, done = work / "ready", work / "done"
    group = ProcessGroup(work, env)  # own sessions; stopped SIGINT -> TERM -> KILL
    try:
        rec = group.start([*node_cmd("bag_recorder"), "--ros-args", *param_args(
            {"output": bag, "topics": topic_list(TOPICS)})], name="recorder")
        pub = start_helper(group, "recorder", ["--publish", "--duration", duration, "--rate",
                                               rate, "--ready", ready, "--done", done],
                           name="publisher")
        monitor, pub_monitor = CpuMonitor(rec.pid), CpuMonitor(pub.pid)
        deadline = time.monotonic() + 60
        while not done.exists():
            if time.monotonic() > deadline + duration or rec.poll() is not None or \
                    (pub.poll() is not None and not done.exists()):
                raise RuntimeError("publisher/recorder failed:\n"
                                   + (work / "recorder.log").read_text()
                                   + (work / "publisher.log").read_text())
            monitor.sample()
            pub_monitor.sample()
            time.sleep(0.1)
        pub.wait(timeout=30)
        time.sleep(0.5)  # the last drain
        monitor.sample()
        rc = group.stop(rec, interrupt=60.0)
        n = json.loads(done.read_text())["published"]
        r = _result(bag, rc, monitor, {"/" + t: n for t in TOPICS}, duration, rate, {})
        t0, t1 = float(ready.read_text()), time.time()
        r["publisher_cpu_share"] = pub_monitor.share(t0, t1)
        return r
    finally:
        group.stop_all()
        os.close(lock_fd)
        if keep is None:
            shutil.rmtree(work, ignore_errors=True)


def bench_suite(duration: float, keep: Path | None, params: Path, mode: str) -> dict:
    """The real nodes in `mode` (lockstep or realtime), the recorder on their topics."""
    work = Path(tempfile.mkdtemp(prefix="bench_recorder_suite_"))
    bag = (keep if keep is not None else work / "bag")
    domain, lock_fd = reserve_domain_id()
    env = _env(domain)
    common = ["--params-file", str(params), "-p", f"duration:={duration}",
              "-p", f"mode:={mode}"]
    # the suite's graph (launch.graph): the recorder on its sample topics, and every
    # lockstep writer waiting for its readers, the recorder among them
    configuration = load_suite_config(params).run.configuration
    topics = [t for t in recorded_topics(configuration) if t not in ("suspension_metrics",
                                                                     "/diagnostics")]
    counts = subscriber_counts(configuration, True, False)

    group = ProcessGroup(work, env)  # own sessions; stopped SIGINT -> TERM -> KILL
    procs: dict[str, LoggedProcess] = {}
    try:
        procs["recorder"] = group.start(
            [*node_cmd("bag_recorder"), "--ros-args",
             *param_args({"output": bag, "topics": topic_list(topics)})], name="recorder")
        monitor = CpuMonitor(procs["recorder"].pid)
        for name in ("pi_controller", "rms_metrics", "road_profile"):
            procs[name] = group.start([*node_cmd(name), "--ros-args", *common,
                                       *param_args(counts.get(name, {}))], name=name)
        for topic in ("road_height", "valve_voltage"):
            _wait_log(work / "recorder.log", f"subscribed to /{topic}", procs["recorder"], 60)
        procs["plant"] = group.start(
            [*node_cmd("plant"), "--ros-args", *common, *param_args(
                {**counts.get("plant", {}), "stats_path": work / "plant_stats.json"})], name="plant")
        deadline = time.monotonic() + duration + 90
        while procs["plant"].poll() is None:
            if time.monotonic() > deadline:
                raise RuntimeError("plant did not finish:\n" + (work / "plant.log").read_text())
            monitor.sample()
            time.sleep(0.1)
        if procs["plant"].returncode != 0:
            raise RuntimeError((work / "plant.log").read_text()[-3000:])
        time.sleep(1.0)  # the last answers and drains
        monitor.sample()
        group.stop_many([procs[n] for n in ("pi_controller", "road_profile", "rms_metrics")],
                        interrupt=30.0)
        rc = group.stop(procs["recorder"], interrupt=60.0)
        n = round(duration * 1000) + 1
        expected = {"/" + t: n for t in topics}
        # valve_voltage: what pi_controller published (answers + 0 V fail-safe/final)
        published = re.search(r"published (\d+) valve commands",
                              (work / "pi_controller.log").read_text(errors="replace"))
        if published:
            expected["/valve_voltage"] = int(published.group(1))
        stats = json.loads((work / "plant_stats.json").read_text())
        return _result(bag, rc, monitor, expected, duration, 1000.0,
                       {"plant_overruns": stats.get("overruns"),
                        "plant_late_ticks": stats.get("late_ticks")})
    finally:
        group.stop_all()
        os.close(lock_fd)
        if keep is None:
            shutil.rmtree(work, ignore_errors=True)


RUNS = ("synthetic", "lockstep", "realtime")


def report(what: str, r: dict) -> None:
    dropped = sum(r["dropped"].values())
    print(f"bag_recorder, {what}: {r['topics']} topics x {r['rate_hz']:g} Hz for "
          f"{r['duration_s']:g} s ({min(r['expected'].values())} messages per sample topic)")
    print(f"  recorder CPU share : {100 * r['recorder_cpu_share']:.1f} % of one core "
          f"(over the {r['window_s']:.1f} s the bag spans)")
    if "publisher_cpu_share" in r:
        print(f"  publisher CPU share: {100 * r['publisher_cpu_share']:.1f} % of one core")
    if "plant_overruns" in r:
        print(f"  plant              : {r['plant_overruns']} overruns, "
              f"{r['plant_late_ticks']} late ticks")
    print(f"  dropped messages   : {dropped} "
          + ", ".join(f"{t.lstrip('/')}={d}" for t, d in r["dropped"].items()))
    print(f"  bag                : {r['bag_bytes'] / 1e6:.1f} MB "
          f"({r['bag_mb_per_s']:.2f} MB/s), recorder exit {r['recorder_exit_code']}")


def main(argv: list[str] | None = None) -> int:
    ap = parser(__doc__)
    ap.add_argument("--duration", type=positive(), default=20.0)
    ap.add_argument("--runs", default=",".join(RUNS),
                    help="comma-separated, of " + ", ".join(RUNS) + " (default: all)")
    ap.add_argument("--rate", type=positive(), default=1000.0,
                    help="synthetic: messages/s per topic")
    ap.add_argument("--keep", type=Path, default=None,
                    help="keep the bag at this path (one run only)")
    add_json_option(ap, "the results")
    ap.add_argument("--params", type=Path,
                    default=ROOT / "config" / "case1_sine_integrated.yaml",
                    help="lockstep/realtime: the run's params file")
    ap.add_argument("--publish", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--ready", help=argparse.SUPPRESS)
    ap.add_argument("--done", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.publish:
        return publish(args.duration, args.rate, args.ready, args.done)
    runs = [r.strip() for r in args.runs.split(",") if r.strip()]
    bad = [r for r in runs if r not in RUNS]
    if bad or not runs:
        ap.error(f"--runs {args.runs!r}: unknown {', '.join(bad) or 'empty list'}; "
                 f"choose from {', '.join(RUNS)}")
    if args.keep is not None and len(runs) > 1:
        ap.error("--keep needs a single run (--runs lockstep, say)")
    results = {}
    for run in runs:
        if run == "synthetic":
            results[run] = bench(args.duration, args.rate, args.keep)
        else:
            results[run] = bench_suite(args.duration, args.keep, args.params, run)
        if args.json != "-":
            report("synthetic publisher" if run == "synthetic" else f"real suite ({run})",
                   results[run])
    write_json(args.json, results)
    ok = all(r["recorder_exit_code"] == 0 and not sum(r["dropped"].values())
             for r in results.values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
