"""Realtime = model? Realtime runs with the defaults against their offline prediction.

For each paper case (sine 20 s, random 10 s, step 1 s) and a 60 s random run,
runs `scripts/run_suite.sh --case C --config integrated --mode realtime` (the
defaults: config/case*_integrated_realtime.yaml, d = 1, the rig law) --runs
times, then `run_closed_loop` on each run's own params.yaml (what
`pneumatic-suspension simulate --params <run>/params.yaml` computes), and prints
per case the realtime/offline deviation of RMS displacement, RMS acceleration
(target: within 10 %) and max displacement (within 25 %), min/median/max over
the runs, with the share of late answers (the plant's count). The same again
with one other busy process (`python -c 'while 1: pass'`, started and killed
here) unless --no-busy.

    python -m benchmarks.realtime_model [--runs 3] [--cases sine random step random60]
                                        [--no-busy] [--record] [--sched-priority N]
                                        [--json FILE]

A figure, not a test: it depends on this machine's load (say so when quoting it).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import (
    busy_process,
    parser,
    positive,
    run_figures,
    run_suite_cmd,
    table_head,
    table_row,
    write_json,
)
from pneumatic_suspension_ros.model.config_io import load_suite_config
from pneumatic_suspension_ros.model.simulate import run_closed_loop

#: label -> (run_suite case, duration s)
CASES = {"sine": ("sine", 20.0), "random": ("random", 10.0), "step": ("step", 1.0),
         "random60": ("random", 60.0)}
#: metric -> (column title, allowed |deviation|)
TARGETS = {"sprung_displacement_rms": ("RMS z1", 0.10), "sprung_accel_rms": ("RMS z1''", 0.10),
           "sprung_displacement_max": ("max |z1|", 0.25)}


def one_run(case: str, duration: float, out: Path, record: bool, prio: int = 0) -> dict:
    """One realtime run and its offline prediction from the run's params.yaml."""
    out.mkdir(parents=True)
    cmd = run_suite_cmd(case, "realtime", duration, out, record=record,
                        extra=["--sched-priority", str(prio)] if prio else [])
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID", None)  # run_suite picks one clear of the tests'
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.monotonic() - t0
    runs = list(out.iterdir())
    if proc.returncode != 0 or len(runs) != 1 or not (runs[0] / "metrics.json").exists():
        logs = "".join(f"--- {log.name}\n{log.read_text(errors='replace')[-1500:]}"
                       for log in sorted(out.glob("*/*.log")))
        raise RuntimeError(f"run_suite {case} {duration} s failed ({proc.returncode}):\n"
                           f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}\n{logs}")
    run = runs[0]
    stats, doc = run_figures(run)
    cfg = load_suite_config(run / "params.yaml")
    offline = run_closed_loop(cfg, record=False).metrics
    answers = stats["answers_on_time"] + stats["answers_late"] + stats["answers_missing"]
    return {"run": str(run), "wall_s": wall, "complete": doc["complete"],
            "law": cfg.controller.law, "delay_ticks": cfg.run.delay_ticks,
            "realtime": {k: doc["metrics"][k] for k in TARGETS},
            "offline": {k: offline[k] for k in TARGETS},
            "late_share": stats["answers_late"] / max(answers, 1),
            "real_time_factor": stats["real_time_factor"]}


def deviation(r: dict, key: str) -> float:
    return r["realtime"][key] / r["offline"][key] - 1.0


def table(results: dict[str, dict[str, list[dict]]]) -> str:
    lines = [table_head("load", "case", "runs", *(
        f"{title} dev. [%] min/med/max (±{100 * tol:g})" for title, tol in TARGETS.values()),
        "offline RMS z1 [mm] / RMS z1'' / max z1 [mm]", "late answers [%]", "within targets")]
    for load, by_case in results.items():
        for label, runs in by_case.items():
            if not runs:
                continue
            cells = [load, f"{label} ({CASES[label][1]:g} s)", str(len(runs))]
            for key in TARGETS:
                devs = [100 * deviation(r, key) for r in runs]
                cells.append(f"{min(devs):+.1f} / {statistics.median(devs):+.1f} / "
                             f"{max(devs):+.1f}")
            off = runs[0]["offline"]
            cells.append(f"{1e3 * off['sprung_displacement_rms']:.2f} / "
                         f"{off['sprung_accel_rms']:.3f} / "
                         f"{1e3 * off['sprung_displacement_max']:.2f}")
            late = [100 * r["late_share"] for r in runs]
            cells.append(f"{min(late):.0f}–{max(late):.0f}")
            ok = sum(all(abs(deviation(r, k)) <= tol for k, (_, tol) in TARGETS.items())
                     for r in runs)
            cells.append(f"{ok}/{len(runs)}")
            lines.append(table_row(cells))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__, full=True)
    p.add_argument("--runs", type=positive(int), default=3, help="realtime runs per case (>= 1)")
    p.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
    p.add_argument("--no-busy", action="store_true", help="skip the busy-process pass")
    p.add_argument("--record", action="store_true", help="record bags too (more load)")
    p.add_argument("--sched-priority", type=int, default=0, metavar="N",
                   help="run_suite --sched-priority N (SCHED_FIFO plant, controller, road); "
                        "0: run_suite's default (SCHED_FIFO 20 where allowed)")
    p.add_argument("--json", help="write every run's figures here (updated after each run)")
    args = p.parse_args(argv)
    loads = ["quiet"] + ([] if args.no_busy else ["+1 busy"])
    results: dict[str, dict[str, list[dict]]] = {}
    failed: list[str] = []
    with open("/proc/loadavg") as f:
        print(f"load average at start: {f.read().split()[:3]}", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench_rt_model_") as tmp:
        for load in loads:
            with busy_process(Path(tmp), wanted=load != "quiet"):
                by_case = results.setdefault(load, {})
                for label in args.cases:
                    case, duration = CASES[label]
                    for i in range(args.runs):
                        try:
                            r = one_run(case, duration, Path(tmp) / f"{load[:2]}_{label}_{i}",
                                        args.record, args.sched_priority)
                        except RuntimeError as exc:  # counted, and the bench goes on
                            failed.append(f"{load} {label} #{i + 1}")
                            print(f"{load} {label} #{i + 1}: FAILED\n{exc}", flush=True)
                            continue
                        by_case.setdefault(label, []).append(r)
                        print(f"{load} {label} #{i + 1}: " + ", ".join(
                            f"{TARGETS[k][0]} {100 * deviation(r, k):+.1f} %" for k in TARGETS)
                            + f", late {100 * r['late_share']:.0f} %, RTF "
                            f"{r['real_time_factor']:.3f}, wall {r['wall_s']:.0f} s", flush=True)
                        write_json(args.json, results)
    with open("/proc/loadavg") as f:
        print(f"load average at end: {f.read().split()[:3]}")
    print(table(results))
    if failed:
        print(f"failed runs ({len(failed)}): {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
