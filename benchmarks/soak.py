"""Soak benchmark (not in CI): the realtime suite for minutes; memory, overruns, drops.

    python -m benchmarks.soak                 # 10 minutes, the target run
    python -m benchmarks.soak --minutes 1     # a short look
    python -m benchmarks.soak --minutes 10 --bag --json soak.json

Runs road_profile, plant, pi_controller and rms_metrics (and bag_recorder with
--bag) from the colcon install in realtime mode with config/rig_accel_only.yaml,
on a ROS_DOMAIN_ID of its own (the lock scheme of test/conftest.py) and
localhost-only discovery. It listens to /diagnostics itself, samples each
node's resident memory (VmRSS) from /proc, and at the end prints RSS at start
(after the warm-up) and at the end of the run per node, the plant's overruns
and late ticks, and every kind of dropped message it can count:

    valve answers missing   plant samples - valve answers the plant received (but the
                            final one, which the plant does not wait for)
    metrics missing         samples rms_metrics never saw
    rejected voltages       answers the plant refused
    recorder lost           gaps in the writers' sequence numbers (bag_recorder)

Late is not lost: a realtime tick whose road sample had not arrived yet
holds the last one (reported as "road samples held").

Exit code 0 when every node's RSS grew by at most --max-growth-mb and nothing
was dropped, 1 otherwise, 2 when the suite could not run. Why not in CI: it
takes ten minutes of two busy cores, and its figures depend on the machine.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from benchmarks.common import (
    LIB,
    ROOT,
    install_environ,
    param_args,
    parser,
    positive,
    topic_list,
    write_json,
)
from benchmarks.procfs import rss_kib
from pneumatic_suspension_ros.domain_ids import reserve_domain_id
from pneumatic_suspension_ros.launch.graph import subscriber_counts
from pneumatic_suspension_ros.launch.procs import (
    LoggedProcess,
    StopDeadlines,
    ros_environ,
    stop_processes,
)

CONFIG = ROOT / "config" / "rig_accel_only.yaml"
BAG_TOPICS = ["sprung_accel", "valve_voltage", "road_height", "suspension_state",
              "/diagnostics"]


# -- the nodes ---------------------------------------------------------------------
@dataclass
class NodeProc:
    """A node (launch.procs: own session, log file) and its RSS over the soak."""

    name: str
    proc: LoggedProcess
    rss: list[tuple[float, int]] = field(default_factory=list)  # (t since start, KiB)

    @property
    def log(self) -> Path:
        return self.proc.log_path

    def sample(self, t: float) -> None:
        kib = rss_kib(self.proc.pid)
        if kib is not None and self.proc.poll() is None:
            self.rss.append((t, kib))

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGINT, then TERM, then KILL (the group); the exit code."""
        return stop_processes([self.proc], StopDeadlines(timeout, 5.0, 5.0))[self.proc.name]


def start(name: str, args: list[str], env: dict[str, str], work: Path) -> NodeProc:
    return NodeProc(name, LoggedProcess([str(LIB / name), *args], name=name,
                                        log_path=work / f"{name}.log", env=env))


class DiagnosticsListener:
    """The newest /diagnostics status of every node, from a thread of this process."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("bench_soak", context=self.context)
        self.latest: dict[str, dict[str, Any]] = {}
        self.lock = threading.Lock()
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on, qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _on(self, msg: Any) -> None:
        with self.lock:
            for st in msg.status:
                node = st.name.split(":", 1)[0]
                values = {kv.key: kv.value for kv in st.values}
                self.latest[node] = {"level": st.level[0] if isinstance(st.level, bytes)
                                     else int(st.level), "message": st.message,
                                     "values": values, "t": time.monotonic()}

    def _spin(self) -> None:
        while not self._stop:
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # context shut down under us
                return

    def get(self, node: str) -> dict[str, Any]:
        with self.lock:
            return dict(self.latest.get(node, {}))

    def close(self) -> None:
        self._stop = True
        self.thread.join(2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def value(status: dict[str, Any], key: str, default: float = math.nan) -> float:
    try:
        return float(status.get("values", {}).get(key, default))
    except (TypeError, ValueError):
        return default


# -- the run -----------------------------------------------------------------------
def slope_mb_per_min(points: list[tuple[float, int]]) -> float:
    """Least-squares RSS trend; robust to the one-off jumps of a Python heap."""
    if len(points) < 3:
        return math.nan
    n = len(points)
    mt = sum(t for t, _ in points) / n
    mr = sum(r for _, r in points) / n
    var = sum((t - mt) ** 2 for t, _ in points)
    if var == 0:
        return math.nan
    cov = sum((t - mt) * (r - mr) for t, r in points)
    return cov / var * 60.0 / 1024.0


def run(args: argparse.Namespace) -> int:
    env = install_environ("bench_soak", needs="plant")
    try:
        domain_id, lock_fd = reserve_domain_id()
    except RuntimeError as exc:
        sys.exit(f"bench_soak: {exc}")
    env = ros_environ(env, domain_id, rmw="rmw_fastrtps_cpp")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "RMW_IMPLEMENTATION")})
    work = Path(args.work or tempfile.mkdtemp(prefix="psr-soak-"))
    work.mkdir(parents=True, exist_ok=True)
    duration = args.minutes * 60.0
    n_expected = int(round(duration / 1e-3)) + 1
    common = ["--ros-args", "--params-file", str(CONFIG), "-p", "mode:=realtime",
              "-p", f"duration:={duration}"]
    print(f"bench_soak: {args.minutes:g} min realtime, domain {domain_id}, logs in {work}",
          flush=True)
    diag = DiagnosticsListener()
    nodes: dict[str, NodeProc] = {}
    try:
        # the graph's reader count (launch.graph): the metrics node, + the recorder
        wait_state = subscriber_counts("integrated", args.bag, False)["plant"][
            "wait_state_subscribers"]
        nodes["pi_controller"] = start("pi_controller", common, env, work)
        nodes["rms_metrics"] = start("rms_metrics", common + param_args(
            {"summary_path": work / "metrics.json"}), env, work)
        if args.bag:
            nodes["bag_recorder"] = start("bag_recorder", ["--ros-args", *param_args(
                {"output": work / "bag", "topics": topic_list(BAG_TOPICS)})], env, work)
        nodes["road_profile"] = start("road_profile", common, env, work)
        nodes["plant"] = start("plant", common + param_args(
            {"stats_path": work / "plant_stats.json", "wait_state_subscribers": wait_state}),
            env, work)
        plant = nodes["plant"]
        t0 = time.monotonic()
        warmup = min(args.warmup, duration * 0.2)
        started_at: float | None = None
        next_report = 0.0
        while plant.proc.poll() is None:
            time.sleep(min(args.sample_every, 1.0))
            now = time.monotonic() - t0
            st = diag.get("plant")
            sim = value(st, "sim_time", 0.0)
            if started_at is None and sim >= warmup:
                started_at = now
            if started_at is not None and (not plant.rss or now - plant.rss[-1][0]
                                           >= args.sample_every - 0.5):
                for p in nodes.values():
                    p.sample(now)
            if now >= next_report:
                next_report = now + args.report_every
                rss = ", ".join(f"{n} {p.rss[-1][1] / 1024:.1f}" for n, p in nodes.items()
                                if p.rss)
                print(f"  t={now:7.1f} s sim={sim:8.1f} s overruns="
                      f"{value(st, 'overruns', 0):.0f} RSS MB: {rss or '(warming up)'}",
                      flush=True)
            if now > duration + args.warmup + 120:
                print("bench_soak: the plant did not finish; stopping", flush=True)
                break
        time.sleep(1.0)
        ctrl_status = diag.get("pi_controller")
        rec_status = diag.get("bag_recorder")
        for name in ("road_profile", "rms_metrics", "pi_controller", "bag_recorder", "plant"):
            if name in nodes:
                nodes[name].stop()
    finally:
        for p in nodes.values():
            p.stop(timeout=2.0)
        diag.close()
        os.close(lock_fd)
    return report(args, work, nodes, ctrl_status, rec_status, n_expected)


def report(args: argparse.Namespace, work: Path, nodes: dict[str, NodeProc],
           ctrl_status: dict[str, Any], rec_status: dict[str, Any], n_expected: int) -> int:
    try:
        stats = json.loads((work / "plant_stats.json").read_text())
    except (OSError, ValueError):
        print(f"bench_soak: no plant stats (see {work / 'plant.log'})")
        return 2
    try:
        metrics = json.loads((work / "metrics.json").read_text())
    except (OSError, ValueError):
        metrics = {}
    answered = None
    ctrl_log = nodes["pi_controller"].log.read_text(errors="replace")
    m = re.search(r"answered (\d+)", ctrl_log)
    if m:
        answered = int(m.group(1))
    elif ctrl_status:
        answered = int(value(ctrl_status, "answered", -1))
    m = re.search(r"stale (\d+) time", ctrl_log)
    stale_events = int(m.group(1)) if m else int(value(ctrl_status, "stale_events", -1))
    samples = int(stats.get("samples", 0))
    drops = {
        # the plant does not wait for the answer to its final sample (nothing to step)
        "valve answers missing": max(0, samples - 1 - int(stats.get("latency_samples", 0))),
        "metrics missing": int(metrics.get("missing", -1)) if metrics else -1,
        "rejected voltages": int(stats.get("rejected_voltages", 0)),
    }
    if "bag_recorder" in nodes:
        drops["recorder lost"] = int(value(rec_status, "lost_estimate", -1))
    print()
    print(f"{'node':<14} {'RSS start MB':>12} {'RSS end MB':>11} {'growth MB':>10} "
          f"{'trend MB/min':>13}")
    worst = 0.0
    for name, p in nodes.items():
        if not p.rss:
            print(f"{name:<14} {'-':>12} {'-':>11} {'-':>10} {'-':>13}")
            worst = math.inf
            continue
        start_mb, end_mb = p.rss[0][1] / 1024, p.rss[-1][1] / 1024
        growth = end_mb - start_mb
        worst = max(worst, growth)
        print(f"{name:<14} {start_mb:12.1f} {end_mb:11.1f} {growth:10.2f} "
              f"{slope_mb_per_min(p.rss):13.3f}")
    print()
    print(f"plant: {samples}/{n_expected} samples, overruns {stats.get('overruns')}, "
          f"late ticks {stats.get('late_ticks')}, max lag {stats.get('max_lag_ms', 0):.2f} ms, "
          f"drift {stats.get('drift_ms', math.nan):.2f} ms, RTF "
          f"{stats.get('real_time_factor', math.nan):.4f}")
    print(f"valve latency p50/p99/p99.9: {stats.get('latency_p50_ms', math.nan):.3f}/"
          f"{stats.get('latency_p99_ms', math.nan):.3f}/"
          f"{stats.get('latency_p999_ms', math.nan):.3f} ms; controller answered {answered}")
    print(f"controller: input stale {stale_events} time(s) (each: 0 V and a reset "
          f"integrator until fresh data), rejected {int(value(ctrl_status, 'rejected', -1))}")
    print("dropped: " + ", ".join(f"{k} {v}" for k, v in drops.items()))
    print(f"late (held, not lost): road samples {stats.get('road_held')}, "
          f"valve answers after their tick: see latency p99")
    ok = worst <= args.max_growth_mb and all(v == 0 for v in drops.values()) \
        and samples == n_expected
    print(f"verdict: {'PASS' if ok else 'FAIL'} (RSS growth <= {args.max_growth_mb:g} MB "
          f"per node, zero drops, every sample run)")
    write_json(args.json, {
        "minutes": args.minutes, "plant": stats, "metrics_missing": drops.get("metrics missing"),
        "drops": drops, "controller_answered": answered, "controller_stale_events": stale_events,
        "rss_kib": {n: p.rss for n, p in nodes.items()}, "pass": ok})
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = "\n".join((__doc__ or "").splitlines()[2:6])
    p.add_argument("--minutes", type=positive(), default=10.0, help="run length (default 10)")
    p.add_argument("--bag", action="store_true", help="also run bag_recorder")
    p.add_argument("--warmup", type=float, default=10.0,
                   help="sim seconds before the start RSS is taken (default 10, at "
                        "most 20%% of the run)")
    p.add_argument("--sample-every", type=float, default=10.0,
                   help="seconds between RSS samples (default 10)")
    p.add_argument("--report-every", type=float, default=60.0,
                   help="seconds between progress lines (default 60)")
    p.add_argument("--max-growth-mb", type=float, default=5.0,
                   help="RSS growth allowed per node (default 5)")
    p.add_argument("--work", help="directory for logs and outputs (default: a new tmp dir)")
    p.add_argument("--json", help="also write the figures as JSON here")
    args = p.parse_args(argv)
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
