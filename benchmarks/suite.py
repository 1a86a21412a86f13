"""Benchmark the node suite: lockstep real-time factor and realtime timing (case 2).

First measures the machine's floor (benchmarks.floor: two bare rclpy
processes ping-ponging the loop's messages, raw and as objects on shared
memory, and raw with the echo on the controller's UDP-only transport, which
is the loop's own; same QoS and discovery), then runs scripts/run_suite.sh twice on the random road (integrated): lockstep
(four nodes + bag_recorder unless --no-record) and realtime, then prints
  lockstep: wall time of the loop, real-time factor, sample->valve latency;
  realtime: achieved tick rate, overruns/late ticks, drift of sim time vs wall
            time, 50/99/99.9th percentile of the sample->command->plant latency
(the plant stamps when it publishes sprung_accel k and when the valve command
stamped k arrives; see plant_stats.json in each run folder), and each figure
as a ratio to the floor: the lockstep tick rate over the bare round trip rate
(one tick is one round trip plant -> controller -> plant), the latency
percentiles over the bare RTT percentiles. The ratios hold across machines;
the absolute figures do not. It also prints the CPU: the floor's process CPU
a round trip (ping + echo), each node's CPU a tick over the lockstep loop
(/proc, over plant_stats' loop_start/end_monotonic_s), the messages
delivered a tick, and the tick rate that CPU allows with every CPU busy,
which bounds the tick rate / floor ratio before any latency counts.

Each suite figure is set against the floor in the same state of the CPUs'
idle: plant and pi_controller hold a 0 us PM QoS request while they run
(cpu_wake_latency auto, where /dev/cpu_dma_latency is writable: idle CPUs
poll, so a message wakes its reader at once; nodes/scheduling.py), so the
floor is measured with it too (floor --cpu-wake-latency on), and
without it for reference (the machine as it idles by itself; the figures of
earlier stops). --cpu-wake-latency on|off is run_suite.sh's option.

    python -m benchmarks.suite [--duration 20] [--no-record] [--sched-priority auto|N]
                               [--privileges both|as-is|non-root]
                               [--floor-seconds 5] [--out DIR] [--json FILE]
                               [--params FILE] [--fastdds-profile FILE] [--busy]
                               [--cpu-wake-latency auto|on|off]
                               [--controller python|ecu|both] [--pairs N]

--controller both (the default where ecu_controller is installed) runs the suite with
each controller (run_suite.sh --controller: the Python pi_controller and the C node
ecu_controller, docs/ECU.md), lockstep and realtime, --pairs times in alternating
order (the machine's load drifts: each pair is measured under the same), and prints
them side by side: the controller's CPU a tick, the lockstep rate and its ratio to the
floor, the realtime inside-window share and latency p50/p99/p99.9, each run's figure
and the range over the pairs, and the C controller's targets (<= 20 us of CPU a tick;
lockstep >= 1.3x the Python controller's rate in the same pair; realtime p99 below
its). The figures above the table are the first Python run's, as before.

--privileges both (the default) runs the realtime suite twice, side by side: as this
process is (as-is: root here, so SCHED_FIFO 20 under run_suite's default
--sched-priority auto, and the PM QoS request) and as an ordinary user gets it
(non-root: the run_suite command under prlimit --rtprio=0 and, as root, setpriv
dropping CAP_SYS_NICE and --cpu-wake-latency off, since root owns
/dev/cpu_dma_latency; common.non_root_cmd), in alternating order over --pairs, and
prints a table: each run's privileges and the scheduling plant and controller got
(plant_stats.json's scheduling, the controller's log), the share of answers inside
the window, late ticks and answers, the longest plant stall, the controller's
fail-safe trips (the run's end trips it once), latency p50/p99/p99.9, the real-time
factor and the load at start and end. The figures above it are the first case's.
A real unprivileged user: scripts/as_user.sh -- python -m benchmarks.suite ...

--busy runs the suite (not the floor) with one other busy process on the
machine (`python -c 'while 1: pass'`, started and killed here): the load
the "one busy process" target is stated for. Without it the target lines
judge whatever load the run had (printed beside them).

--params FILE runs the suite with that params file (e.g. a copy of
config/case2_random_integrated.yaml with plant: cpu_affinity: "off", to
measure one hot-path step); --fastdds-profile FILE sets
FASTDDS_DEFAULT_PROFILES_FILE for the floor and the suite alike (e.g.
config/fastdds_loop.xml; note nodes/dds_transport.py then leaves the
controller's transports to that file).
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from benchmarks.common import (
    AS_IS,
    NON_ROOT,
    PRIVILEGES,
    aligned,
    busy_process,
    failsafe_trips,
    non_root_cmd,
    parser,
    positive,
    privileges_text,
    run_figures,
    run_suite_cmd,
    sched_from_log,
    sched_of,
    table_head,
    table_row,
    write_json,
)
from benchmarks.floor import DEFAULT_VARIANTS, measure_floor, summary_lines
from benchmarks.procfs import NODES, CpuMonitor, node_processes, watch_cpu
from pneumatic_suspension_ros.launch.graph import CONTROLLER_EXES, CONTROLLERS, subscriber_counts
from pneumatic_suspension_ros.model.config_io import load_suite_config
from pneumatic_suspension_ros.model.laws import LAWS
from pneumatic_suspension_ros.nodes.scheduling import (
    CPU_DMA_LATENCY,
    SETTINGS,
    wake_latency_wanted,
)

#: re-exported: what the CPU accounting reads (tests use them from here)
__all__ = ["CpuMonitor", "node_processes"]

#: how often each node's /proc/<pid>/stat is read during a run
CPU_SAMPLE_S = 0.05
TARGETS = {"lockstep_rtf": 1.0, "realtime_tick_rate": 999.0, "realtime_drift_ms": 5.0}
#: the loop's targets: (text, the load it is stated for, met(lockstep, realtime, ratios)); a
#: quiet-machine one can only be judged when the load average printed with it is low
LOOP_TARGETS = (
    ("lockstep >= 2x real time (stretch 3x)", "quiet",
     lambda ls, rt, r: ls["real_time_factor"] >= 2.0),
    ("lockstep >= 0.5 of the raw ping-pong rate", "quiet",
     lambda ls, rt, r: r["lockstep_rate_raw"] >= 0.5),
    ("realtime >= 99 % answers inside the window (quiet machine)", "quiet",
     lambda ls, rt, r: inside_window(rt) >= 0.99),
    ("realtime sample->command p99 < 1 ms (quiet machine)", "quiet",
     lambda ls, rt, r: rt["latency_p99_ms"] < 1.0),
    ("realtime >= 97 % inside the window (one busy process)", "busy",
     lambda ls, rt, r: inside_window(rt) >= 0.97),
)


def inside_window(rt: dict) -> float:
    """Share of the answers that came inside answer_window (late and missing ones count)."""
    n = rt.get("answers_on_time", 0) + rt.get("answers_late", 0) + rt.get("answers_missing", 0)
    return rt["answers_on_time"] / n if n else math.nan


#: the C controller's targets against the Python one (issue: "faster where it counts")
ECU_CPU_TARGET_US = 20.0
ECU_LOCKSTEP_RATIO_TARGET = 1.3


def run(mode: str, args: argparse.Namespace, out: Path, controller: str = "python",
        case: str = AS_IS) -> dict:
    """One run_suite run; `case` NON_ROOT: with an ordinary user's privileges."""
    # always said: run_suite's realtime default (auto) is SCHED_FIFO 20 where allowed
    extra = ["--sched-priority", str(args.sched_priority),
             "--cpu-wake-latency", args.cpu_wake_latency, "--controller", controller]
    if args.params:
        extra += ["--params", str(args.params)]
    where = mode if case == AS_IS else f"{mode}_{case}"
    cmd = run_suite_cmd("2", mode, args.duration, out / where, record=not args.no_record,
                        extra=extra)
    if case == NON_ROOT:
        cmd = non_root_cmd(cmd)
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    (out / where).mkdir(parents=True, exist_ok=True)
    log = out / f"{where}_run_suite.log"
    with log.open("w") as sink:
        proc = subprocess.Popen(cmd, stdout=sink, stderr=subprocess.STDOUT, text=True)
        exe = CONTROLLER_EXES[controller]  # the process that runs as pi_controller
        monitors = watch_cpu(proc, [exe if n == "pi_controller" else n for n in NODES
                                    if not (args.no_record and n == "bag_recorder")],
                             CPU_SAMPLE_S)
        if exe in monitors and exe != "pi_controller":
            monitors["pi_controller"] = monitors.pop(exe)
    total = time.monotonic() - t0
    if proc.returncode != 0:
        sys.stderr.write(log.read_text())
        raise SystemExit(f"bench_suite: {mode} run ({case}) failed (exit {proc.returncode})")
    run_dir = sorted(d for d in (out / where).iterdir() if d.is_dir())[-1]
    stats, metrics = run_figures(run_dir)
    said = (run_dir / "pi_controller.log").read_text(errors="replace") \
        if (run_dir / "pi_controller.log").is_file() else ""
    stats.update(script_wall_s=total, run_dir=str(run_dir), missing=metrics["missing"],
                 controller=controller, case=case, privileges=privileges_text(case),
                 load_start=load, load_end=os.getloadavg()[0],
                 sched={"plant": sched_of(stats.get("scheduling", {})),
                        "pi_controller": sched_from_log(said)},
                 failsafe_trips=failsafe_trips(said),
                 complete=metrics["complete"], recorded=(run_dir / "bag").is_dir())
    stats.update(cpu_figures(monitors, stats, run_dir))
    return stats


def deliveries_per_tick(run_dir: Path, record: bool) -> int:
    """Messages delivered a tick: readers summed over the per-tick topics (not /clock)."""
    cfg = load_suite_config(run_dir / "params.yaml")
    configuration = str(cfg.run.configuration)
    needs = configuration == "integrated" and LAWS[cfg.controller.law].needs_actuator_state
    counts = subscriber_counts(configuration, record, needs)
    return sum(n for node in counts.values() for n in node.values())


def cpu_figures(monitors: dict[str, CpuMonitor], stats: dict, run_dir: Path) -> dict:
    """Each node's process CPU over the plant's loop, in µs a tick, and its total."""
    t0, t1 = stats.get("loop_start_monotonic_s", math.nan), stats.get("loop_end_monotonic_s",
                                                                        math.nan)
    ticks = max(stats["samples"] - 1, 0)
    if not (math.isfinite(t0) and math.isfinite(t1) and ticks):
        return {}
    per_node = {name: monitors[name].cpu(t0, t1) / ticks * 1e6 for name in NODES
                if name in monitors}
    return {"cpu_us_per_tick": per_node, "cpu_us_per_tick_total": sum(per_node.values()),
            "deliveries_per_tick": deliveries_per_tick(run_dir, "bag_recorder" in monitors)}


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 and math.isfinite(b) else math.nan


def floor_ratios(ls: dict, rt: dict, floor: dict) -> dict[str, float]:
    """Suite figure / floor figure: tick rate over round trips/s, latency over RTT."""
    out: dict[str, float] = {}
    for variant in ("raw", "object", "udp"):
        f = floor.get(variant)
        if f is None:
            continue
        out[f"lockstep_rate_{variant}"] = _ratio(ls["tick_rate_hz"], f["round_trips_per_s"])
        for mode, stats in (("lockstep", ls), ("realtime", rt)):
            for q in ("p50", "p99"):
                out[f"{mode}_{q}_{variant}"] = _ratio(stats[f"latency_{q}_ms"],
                                                      f[f"rtt_{q}_ms"])
    return out


def cpu_bound_ratio(ls: dict, floor: dict) -> float:
    """The tick rate the lockstep CPU a tick allows on every CPU, over the raw floor."""
    total = ls.get("cpu_us_per_tick_total", math.nan)
    if not math.isfinite(total) or total <= 0:
        return math.nan
    return _ratio((os.cpu_count() or 1) / (total * 1e-6), floor["raw"]["round_trips_per_s"])


def cpu_rows(ls: dict, floor: dict) -> list[tuple[str, str]]:
    """The lockstep run's CPU a tick beside the floor's a message, and the rate it bounds.

    Why: a tick's CPU over the machine's CPUs is a rate the loop cannot pass
    however its processes are scheduled, so it says how far the tick rate /
    floor ratio can go before any latency is counted.
    """
    total = ls.get("cpu_us_per_tick_total", math.nan)
    if not math.isfinite(total) or total <= 0:
        return [("lockstep CPU a tick", "not measured (no loop span or no node seen)")]
    cpus = os.cpu_count() or 1
    raw = floor["raw"]
    bound = cpu_bound_ratio(ls, floor)
    deliveries = ls["deliveries_per_tick"]
    per_message = f", the floor's raw {raw['cpu_us'] / 2:.1f} (2 a round trip)" \
        if math.isfinite(raw.get("cpu_us", math.nan)) else ""
    parts = " + ".join(f"{name} {us:.0f}" for name, us in ls["cpu_us_per_tick"].items())
    needed = cpus / (0.5 * raw["round_trips_per_s"]) * 1e6
    return [
        ("lockstep CPU a tick (processes, over the loop)",
         f"{total:.0f} us = {parts}; {deliveries} messages delivered a tick: "
         f"{total / deliveries:.1f} us a message{per_message}"),
        ("lockstep rate that CPU allows",
         f"{cpus} CPUs / {total:.0f} us = {cpus / (total * 1e-6):.0f} ticks/s (every CPU "
         f"on the suite): {bound:.3f} of raw; 0.5 of raw needs <= "
         f"{needed:.0f} us a tick"),
    ]


def controller_cpu(stats: dict) -> float:
    """The controller's process CPU a tick over the lockstep loop (µs)."""
    return stats.get("cpu_us_per_tick", {}).get("pi_controller", math.nan)


def serial_ratio_bound(pair: dict[str, tuple[dict, dict]]) -> float:
    """The ecu / python lockstep rate the pair's CPU a tick predicts, in series.

    Why: a lockstep tick is the plant's step, then the controller's answer,
    one after the other (the plant waits for it), so a tick takes about
    plant CPU + controller CPU; the C controller can shorten only its own
    part. (plant + python) / (plant + ecu), each run's own plant CPU, is what
    its speed can give; a run's measured ratio lands near it (2026-12-22:
    1.45-1.46 measured against 1.42-1.44 predicted: the plant's own CPU a tick
    differs a little between the two runs).
    """
    def tick_us(stats: dict) -> float:
        return stats.get("cpu_us_per_tick", {}).get("plant", math.nan) + controller_cpu(stats)

    return _ratio(tick_us(pair["python"][0]), tick_us(pair["ecu"][0]))


def _spread(values: list[float], fmt: str) -> str:
    """Each run's figure and, with several, their range."""
    each = ", ".join(format(v, fmt) for v in values)
    finite = [v for v in values if math.isfinite(v)]
    if len(finite) < 2:
        return each
    return f"{each} (range {format(min(finite), fmt)}-{format(max(finite), fmt)})"


def comparison_rows(pairs: list[dict[str, tuple[dict, dict]]],
                    floor: dict) -> list[tuple[str, str]]:
    """The controllers side by side: per pair (python, ecu) the figures of issue 19."""
    raw = floor["raw"]["round_trips_per_s"]
    rows: list[tuple[str, str]] = []
    names = [c for c in CONTROLLERS if all(c in p for p in pairs)]
    for c in names:
        ls = [p[c][0] for p in pairs]
        rt = [p[c][1] for p in pairs]
        rows += [
            (f"{c}: controller CPU a tick (lockstep)",
             _spread([controller_cpu(s) for s in ls], ".0f") + " us"),
            (f"{c}: lockstep tick rate (/ raw floor)",
             _spread([s["tick_rate_hz"] for s in ls], ".0f") + " ticks/s ("
             + _spread([_ratio(s["tick_rate_hz"], raw) for s in ls], ".3f") + ")"),
            (f"{c}: realtime inside the window",
             _spread([100 * inside_window(s) for s in rt], ".2f") + " %"),
            (f"{c}: realtime p50 / p99 / p99.9",
             " / ".join(_spread([s[f"latency_{q}_ms"] for s in rt], ".3f")
                        for q in ("p50", "p99", "p999")) + " ms"),
        ]
    if len(names) == 2:
        rows.append(("ecu / python lockstep rate (same pair)",
                     _spread([_ratio(p["ecu"][0]["tick_rate_hz"], p["python"][0]["tick_rate_hz"])
                              for p in pairs], ".2f")))
    return rows


def ecu_targets(pairs: list[dict[str, tuple[dict, dict]]], floor: dict | None = None
                ) -> list[tuple[str, bool]]:
    """The C controller's targets, judged on every pair (met only if met in each).

    With the floor's C echo measured (`floor["c"]`), the CPU target's line says
    what a bare rcl echo costs a message here: the least any rcl node pays a tick.
    """
    both = [p for p in pairs if "ecu" in p and "python" in p]
    if not both:
        return []
    bounds = [serial_ratio_bound(p) for p in both]
    bound_text = _spread(bounds, ".2f") + "x" if any(math.isfinite(b) for b in bounds) else ""
    echo_us = (floor or {}).get("c", {}).get("echo_cpu_us", math.nan)
    echo = (f" (a bare C rcl echo here: {echo_us:.1f} us a message)"
            if math.isfinite(echo_us) else "")
    return [
        (f"ecu_controller CPU a tick <= {ECU_CPU_TARGET_US:g} us{echo}",
         all(controller_cpu(p["ecu"][0]) <= ECU_CPU_TARGET_US for p in both)),
        (f"lockstep >= {ECU_LOCKSTEP_RATIO_TARGET:g}x the Python controller's rate (same pair"
         + (f"; plant + controller CPU a tick in series predicts {bound_text})"
            if bound_text else ")"),
         all(_ratio(p["ecu"][0]["tick_rate_hz"], p["python"][0]["tick_rate_hz"])
             >= ECU_LOCKSTEP_RATIO_TARGET for p in both)),
        ("realtime p99 below the Python controller's (same pair)",
         all(p["ecu"][1]["latency_p99_ms"] < p["python"][1]["latency_p99_ms"] for p in both)),
    ]


def _fmt(value: object, fmt: str, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(value, fmt) + unit


#: the realtime figures set side by side for each privilege case: (name, figure of a run)
PRIVILEGE_FIGURES: tuple[tuple[str, Callable[[dict], str]], ...] = (
    ("privileges", lambda rt: rt.get("privileges", "-")),
    ("plant scheduling (sched_got)", lambda rt: rt.get("sched", {}).get("plant", "-")),
    ("controller scheduling", lambda rt: rt.get("sched", {}).get("pi_controller", "-")),
    ("plant PM QoS / timer slack",
     lambda rt: f"{rt.get('scheduling', {}).get('cpu_wake_latency', '-')} / "
                f"{rt.get('scheduling', {}).get('timer_slack', '-')}"),
    ("answers inside the window", lambda rt: _fmt(100 * inside_window(rt), ".2f", " %")),
    ("late ticks / late answers",
     lambda rt: f"{rt['late_ticks']} / {rt['late_answers']} of {rt['samples']}"),
    ("longest plant stall", lambda rt: _fmt(rt.get("max_lag_ms"), ".1f", " ms")),
    ("fail-safe trips (the run's end: 1)", lambda rt: _fmt(rt.get("failsafe_trips"), "d")),
    ("sample->command->plant p50/p99/p99.9",
     lambda rt: "/".join(_fmt(rt.get(f"latency_{q}_ms"), ".2f") for q in ("p50", "p99", "p999"))
     + " ms"),
    ("real-time factor", lambda rt: _fmt(rt.get("real_time_factor"), ".3f")),
    ("load average at start / end",
     lambda rt: f"{_fmt(rt.get('load_start'), '.2f')} / {_fmt(rt.get('load_end'), '.2f')} "
                f"on {os.cpu_count()} CPUs"),
)


def privilege_table(cases: dict[str, list[dict]]) -> list[str]:
    """The realtime runs of each privilege case side by side (Markdown), one column a run.

    Why one table: what only a grant delivers (docs/INSTALL.md, "Realtime
    priority") is the difference between two columns taken under the same
    load, minutes apart.
    """
    heads = [f"{case} #{i + 1}" if len(runs) > 1 else case
             for case, runs in cases.items() for i in range(len(runs))]
    columns = [rt for runs in cases.values() for rt in runs]
    lines = table_head("realtime", *heads).splitlines()
    lines += [table_row([name, *(figure(rt) for rt in columns)])
              for name, figure in PRIVILEGE_FIGURES]
    return lines


def wake_held(setting: str) -> bool:
    """Whether the suite's loop nodes hold the PM QoS request (as they decide it)."""
    return wake_latency_wanted(setting) and os.access(CPU_DMA_LATENCY, os.W_OK)


def _controllers(choice: str | None) -> list[str]:
    """The controllers to run: both by default where ecu_controller is installed."""
    if choice in CONTROLLERS:
        return [choice]
    lib = (Path(__file__).resolve().parent.parent / "install" / "pneumatic_suspension_ros"
           / "lib" / "pneumatic_suspension_ros")
    if choice == "both" or (lib / CONTROLLER_EXES["ecu"]).is_file():
        return list(CONTROLLERS)
    print(f"bench_suite: no {lib / CONTROLLER_EXES['ecu']}: the Python controller only")
    return ["python"]


def sched_priority(text: str) -> str:
    """--sched-priority: auto or 0..99 (what run_suite.sh takes)."""
    if text == "auto" or (text.isdigit() and int(text) <= 99):
        return text
    raise argparse.ArgumentTypeError(f"{text!r}: expected auto or 0-99")


def privilege_cases(choice: str) -> list[str]:
    """The privilege cases of --privileges, in the order of the first pair."""
    return list(PRIVILEGES) if choice == "both" else [choice]


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--duration", type=positive(), default=20.0, help="simulated seconds (20)")
    p.add_argument("--no-record", action="store_true", help="without bag_recorder")
    p.add_argument("--sched-priority", type=sched_priority, default="auto",
                   help="SCHED_FIFO priority of plant/controller/road (0: normal; auto, "
                        "run_suite's default: 20 in realtime where permitted)")
    p.add_argument("--privileges", choices=(*PRIVILEGES, "both"), default="both",
                   help="realtime as this process is (as-is), as an ordinary user would run it "
                        "(non-root: CAP_SYS_NICE dropped, RLIMIT_RTPRIO 0, no PM QoS), or both "
                        "side by side (default)")
    p.add_argument("--floor-seconds", type=positive(), default=5.0,
                   help="seconds of each bare ping-pong variant (5)")
    p.add_argument("--out", type=Path, default=None, help="run folders (default: a temp dir)")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    p.add_argument("--params", type=Path, default=None,
                   help="params file for the suite (default: case 2 integrated's)")
    p.add_argument("--fastdds-profile", type=Path, default=None,
                   help="FASTDDS_DEFAULT_PROFILES_FILE for floor and suite")
    p.add_argument("--busy", action="store_true",
                   help="one busy process beside the suite (not the floor)")
    p.add_argument("--cpu-wake-latency", choices=SETTINGS, default="auto",
                   help="plant's and pi_controller's cpu_wake_latency (auto: where "
                        f"{CPU_DMA_LATENCY} is writable)")
    p.add_argument("--controller", choices=(*CONTROLLERS, "both"), default=None,
                   help="which controller runs as pi_controller (default: both where "
                        "ecu_controller is installed, else python)")
    p.add_argument("--pairs", type=int, default=1,
                   help="runs of each controller, in alternating order (1)")
    args = p.parse_args(argv)
    if args.pairs < 1:
        p.error(f"--pairs {args.pairs}: must be >= 1")
    controllers = _controllers(args.controller)
    for opt, path in (("--params", args.params), ("--fastdds-profile", args.fastdds_profile)):
        if path is not None and not path.is_file():
            p.error(f"{opt} {str(path)!r}: no such file")
    if args.fastdds_profile is not None:
        os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = str(args.fastdds_profile.resolve())
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_suite_"))
    out.mkdir(parents=True, exist_ok=True)
    held = wake_held(args.cpu_wake_latency)
    floors: dict[bool, dict] = {}
    try:
        for wake in sorted({held, False}):
            # with the C controller, the C echo too: what an rcl node pays a message
            floors[wake] = measure_floor(args.floor_seconds, wake=wake, variants=(
                *DEFAULT_VARIANTS, *(("c",) if "ecu" in controllers else ())))
            print("\n".join(summary_lines(floors[wake])), flush=True)
    except RuntimeError as exc:
        raise SystemExit(str(exc)) from exc
    floor = floors[held]  # the suite's own state
    with busy_process(out, wanted=args.busy):
        if args.busy:
            time.sleep(1.0)  # on the CPU before the suite starts
        load = os.getloadavg()[0]
        pairs: list[dict[str, tuple[dict, dict]]] = []
        cases: dict[str, list[dict]] = {case: [] for case in privilege_cases(args.privileges)}
        for i in range(args.pairs):
            pair: dict[str, tuple[dict, dict]] = {}
            for c in (controllers if i % 2 == 0 else controllers[::-1]):
                lockstep = run("lockstep", args, out / f"{c}{i}", c)
                # the privilege cases in alternating order too, each right after the other
                for case in (list(cases) if i % 2 == 0 else list(cases)[::-1]):
                    cases[case].append(run("realtime", args, out / f"{c}{i}", c, case))
                pair[c] = (lockstep, cases[list(cases)[0]][-1])
            pairs.append(pair)
        ls, rt = pairs[0][controllers[0]]
    ratios = floor_ratios(ls, rt, floor)
    ratios["lockstep_cpu_bound_raw"] = cpu_bound_ratio(ls, floor)
    bare = floors[False]["raw"]["round_trips_per_s"]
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
        ("realtime privileges and scheduling",
         f"{rt['case']} ({rt['privileges']}): plant {rt['sched']['plant']}, controller "
         f"{rt['sched']['pi_controller']}"),
        ("realtime answers later than answer_window", f"{rt['late_answers']} "
         f"({100 * inside_window(rt):.1f} % inside)"),
        ("idle CPUs (PM QoS request)",
         f"{'polling' if held else 'sleeping'} (cpu_wake_latency {args.cpu_wake_latency}); "
         "the ratios are to the floor measured so"),
        ("lockstep tick rate / floor round trip rate",
         f"{ls['tick_rate_hz']:.1f} ticks/s: {ratios['lockstep_rate_raw']:.3f} of raw "
         f"({floor['raw']['round_trips_per_s']:.1f}/s), {ratios['lockstep_rate_object']:.3f} "
         f"of object ({floor['object']['round_trips_per_s']:.1f}/s), "
         f"{ratios['lockstep_rate_udp']:.3f} of udp, the loop's transport "
         f"({floor['udp']['round_trips_per_s']:.1f}/s)"
         + (f"; {_ratio(ls['tick_rate_hz'], bare):.3f} of raw with idle CPUs sleeping "
            f"({bare:.1f}/s)" if held else "")),
        *cpu_rows(ls, floor),
        ("lockstep latency p50/p99 / floor RTT p50/p99",
         f"{ratios['lockstep_p50_raw']:.2f}/{ratios['lockstep_p99_raw']:.2f} x raw, "
         f"{ratios['lockstep_p50_object']:.2f}/{ratios['lockstep_p99_object']:.2f} x object"),
        ("realtime latency p50/p99 / floor RTT p50/p99",
         f"{ratios['realtime_p50_raw']:.2f}/{ratios['realtime_p99_raw']:.2f} x raw, "
         f"{ratios['realtime_p50_object']:.2f}/{ratios['realtime_p99_object']:.2f} x object, "
         f"{ratios['realtime_p50_udp']:.2f}/{ratios['realtime_p99_udp']:.2f} x udp"),
        ("recorded / samples missing", f"{ls['recorded']}/{rt['recorded']}, "
         f"{ls['missing']}/{rt['missing']}"),
        ("load average at start", f"{load:.2f} on {os.cpu_count()} CPUs (floor: "
         f"{floor['load']:.2f})"),
    ]
    print(f"bench_suite: case 2 random, integrated, {args.duration:g} s, "
          f"{'no recorder' if args.no_record else '+ bag_recorder'}, "
          f"sched_priority {args.sched_priority}, cpu_wake_latency {args.cpu_wake_latency}"
          + (f", params {args.params}" if args.params else "")
          + (", one busy process" if args.busy else "")
          + (f", Fast DDS profile {args.fastdds_profile}" if args.fastdds_profile else ""))
    print("\n".join(aligned(rows)))
    ok = (ls["real_time_factor"] >= TARGETS["lockstep_rtf"]
          and rt["tick_rate_hz"] >= TARGETS["realtime_tick_rate"]
          and abs(rt["drift_ms"]) < TARGETS["realtime_drift_ms"])
    print(f"  targets {'met' if ok else 'NOT met'}; run folders in {out}")
    print(f"  loop targets (load average {load:.2f} on {os.cpu_count()} CPUs"
          + (", one busy process started here" if args.busy else "")
          + f"; realtime judged on the {rt['case']} run: plant {rt['sched']['plant']}):")
    for text, load_kind, met in LOOP_TARGETS:
        if (load_kind == "busy") != args.busy:  # stated for the other load
            verdict = "n/a    "
            text += " (run with --busy)" if load_kind == "busy" else " (not judged: --busy)"
        else:
            verdict = "met    " if met(ls, rt, ratios) else "NOT met"
            bound = ratios["lockstep_cpu_bound_raw"]
            if "of the raw ping-pong rate" in text and math.isfinite(bound):
                text += f" (reached {ratios['lockstep_rate_raw']:.2f}; the CPU a tick " \
                    f"allows {bound:.2f} with every CPU busy)"
        print(f"    {verdict}  {text}")
    if len(cases) > 1 or args.privileges == NON_ROOT:
        print(f"  realtime by privileges ({', '.join(cases)}; {controllers[0]} controller"
              + (f", then {', '.join(controllers[1:])}" if len(controllers) > 1 else "")
              + (", one busy process" if args.busy else "") + "; fail-safe trips count the "
              "one at the run's end):")
        print("\n".join("  " + line for line in privilege_table(cases)))
    if len(controllers) > 1 or args.pairs > 1:
        print(f"  controllers side by side ({args.pairs} pair(s), alternating order; load "
              f"average now {os.getloadavg()[0]:.2f}):")
        print("\n".join("  " + line for line in aligned(comparison_rows(pairs, floor))))
        for text, met in ecu_targets(pairs, floor):
            print(f"    {'met    ' if met else 'NOT met'}  {text}")
    write_json(args.json, {"lockstep": ls, "realtime": rt, "load": load, "floor": floor,
                           "pairs": [{c: {"lockstep": a, "realtime": b}
                                      for c, (a, b) in pair.items()} for pair in pairs],
                           "floors": {"off": floors[False], "on": floors.get(True)},
                           "held": held, "ratios": ratios, "privileges": cases})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
