#!/usr/bin/env python3
"""Benchmark the node suite: lockstep real-time factor and realtime timing (case 2).

Runs scripts/run_suite.sh twice on the random road (integrated): lockstep
(four nodes + bag_recorder unless --no-record) and realtime, then prints
  lockstep: wall time of the loop, real-time factor, sample->valve latency;
  realtime: achieved tick rate, overruns/late ticks, drift of sim time vs wall
            time, 50/99/99.9th percentile of the sample->command->plant latency
(the plant stamps when it publishes sprung_accel k and when the valve command
stamped k arrives; see plant_stats.json in each run folder).

    python scripts/bench_suite.py [--duration 20] [--no-record] [--sched-priority N]
                                  [--out DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"lockstep_rtf": 1.0, "realtime_tick_rate": 999.0, "realtime_drift_ms": 5.0}


def run(mode: str, args: argparse.Namespace, out: Path) -> dict:
    cmd = [str(ROOT / "scripts" / "run_suite.sh"), "--case", "2", "--config", "integrated",
           "--mode", mode, "--duration", str(args.duration), "--out", str(out / mode)]
    if args.no_record:
        cmd.append("--no-record")
    if args.sched_priority:
        cmd += ["--sched-priority", str(args.sched_priority)]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    total = time.monotonic() - t0
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout)
        raise SystemExit(f"bench_suite: {mode} run failed (exit {proc.returncode})")
    run_dir = sorted((out / mode).iterdir())[-1]
    stats = json.loads((run_dir / "plant_stats.json").read_text())
    metrics = json.loads((run_dir / "metrics.json").read_text())
    stats.update(script_wall_s=total, run_dir=str(run_dir), missing=metrics["missing"],
                 complete=metrics["complete"], recorded=(run_dir / "bag").is_dir())
    return stats


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds (20)")
    p.add_argument("--no-record", action="store_true", help="without bag_recorder")
    p.add_argument("--sched-priority", type=int, default=0,
                   help="SCHED_FIFO priority of plant/controller/road (0: normal)")
    p.add_argument("--out", type=Path, default=None, help="run folders (default: a temp dir)")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_suite_"))
    load = os.getloadavg()[0]
    ls = run("lockstep", args, out)
    rt = run("realtime", args, out)
    rows = [
        ("lockstep loop wall time", f"{ls['wall_time_s']:.2f} s for {ls['sim_time_s']:.1f} s "
         f"simulated (whole script {ls['script_wall_s']:.1f} s)"),
        ("lockstep real-time factor", f"{ls['real_time_factor']:.3f} "
         f"(target >= {TARGETS['lockstep_rtf']})"),
        ("lockstep sample->valve latency p50/p99/p99.9",
         f"{ls['latency_p50_ms']:.3f}/{ls['latency_p99_ms']:.3f}/{ls['latency_p999_ms']:.3f} ms"),
        ("realtime tick rate", f"{rt['tick_rate_hz']:.2f} ticks/s "
         f"(target >= {TARGETS['realtime_tick_rate']})"),
        ("realtime overruns / late ticks", f"{rt['overruns']} / {rt['late_ticks']}, "
         f"lag mean/max {rt['mean_lag_ms']:.3f}/{rt['max_lag_ms']:.3f} ms"),
        ("realtime drift (wall - sim at the end)", f"{rt['drift_ms']:.3f} ms "
         f"(target < {TARGETS['realtime_drift_ms']})"),
        ("realtime sample->command->plant p50/p99/p99.9",
         f"{rt['latency_p50_ms']:.3f}/{rt['latency_p99_ms']:.3f}/{rt['latency_p999_ms']:.3f} ms"),
        ("realtime answers later than answer_window", f"{rt['late_answers']}"),
        ("recorded / samples missing", f"{ls['recorded']}/{rt['recorded']}, "
         f"{ls['missing']}/{rt['missing']}"),
        ("load average at start", f"{load:.2f} on {os.cpu_count()} CPUs"),
    ]
    width = max(len(name) for name, _ in rows)
    print(f"bench_suite: case 2 random, integrated, {args.duration:g} s, "
          f"{'no recorder' if args.no_record else '+ bag_recorder'}, "
          f"sched_priority {args.sched_priority}")
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")
    ok = (ls["real_time_factor"] >= TARGETS["lockstep_rtf"]
          and rt["tick_rate_hz"] >= TARGETS["realtime_tick_rate"]
          and abs(rt["drift_ms"]) < TARGETS["realtime_drift_ms"])
    print(f"  targets {'met' if ok else 'NOT met'}; run folders in {out}")
    if args.json:
        args.json.write_text(json.dumps({"lockstep": ls, "realtime": rt, "load": load}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
