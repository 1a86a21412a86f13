"""`pneumatic-suspension`: the offline runner (no ROS needed).

simulate     one configuration on one road, time series + metrics
reproduce    the paper's 3 cases x 3 configurations beside its Tables 3 and 4
tune         the Ziegler-Nichols experiment on the sampled loop
sweep        PI gains against the paper's cases (does I-Pn beat Pn?)
convergence  integrator sub-steps against scipy's Radau
make-configs write config/*.yaml for every paper run
report       tables and plots from recorded bags
bag-recover  re-index a bag whose recorder was killed
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from .model import (
    ControllerParams,
    ParameterError,
    PlantDivergedError,
    SuiteConfig,
    run_closed_loop,
)
from .model.batch import run_batch, run_limit_ladders
from .model.config_io import load_suite_config, save_suite_config
from .model.tuning import LoopMargins
from .progress import ProgressBar
from .model.paper import (
    CASES,
    CONFIGS,
    DEFAULT_KP,
    DEFAULT_TI,
    PAPER,
    PAPER_METRICS,
    case_name,
    config_file_name,
    paper_runs,
    paper_suite_config,
)

METRIC_LABELS = {
    "sprung_displacement_max_mm": "max dis [mm]",
    "sprung_accel_max": "max acc [m/s²]",
    "sprung_displacement_rms_mm": "RMS dis [mm]",
    "sprung_accel_rms": "RMS acc [m/s²]",
}
SHORT = {"passive": "Pa", "pneumatic": "Pn", "integrated": "I-Pn"}


def _progress(label: str):
    start = time.monotonic()

    def show(k: int, n: int) -> None:
        if n >= 5000 and sys.stderr.isatty() or n >= 5000 and k == n:
            pct = 100.0 * k / max(n, 1)
            sys.stderr.write(f"\r{label}: {pct:5.1f}% ({time.monotonic() - start:.1f} s)")
            if k >= n:
                sys.stderr.write("\n")
            sys.stderr.flush()
    return show


def _scenario(args: argparse.Namespace) -> SuiteConfig:
    if args.params:
        cfg = load_suite_config(args.params)
    else:
        cfg = paper_suite_config(case_name(args.case), args.config)
    run = cfg.run
    if args.config and args.params:
        run = run.replace(configuration=args.config)
    if args.duration is not None:
        run = run.replace(duration=args.duration)
    return cfg.replace(run=run)


def cmd_simulate(args: argparse.Namespace) -> int:
    cfg = _scenario(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result = run_closed_loop(cfg, progress=_progress(f"{cfg.run.configuration}"))
    stem = out / f"{cfg.run.configuration}_{cfg.road.profile}"
    if args.format == "npz":
        np.savez_compressed(f"{stem}.npz", **result.series)
    else:
        names = list(result.series)
        data = np.column_stack([result.series[n] for n in names])
        np.savetxt(f"{stem}.csv", data, delimiter=",", header=",".join(names), comments="",
                   fmt="%.10g")
    Path(f"{stem}_metrics.json").write_text(json.dumps(result.metrics, indent=2) + "\n")
    for key, label in METRIC_LABELS.items():
        print(f"{label:>16}: {result.metrics[key]:.4g}")
    print(f"wrote {stem}.{args.format} and {stem}_metrics.json")
    return 0


#: the series reproduce's plots draw; the workers send back only these
PLOTTED_SERIES = ("t", "sprung_displacement", "sprung_accel", "air_spring_pressure",
                  "valve_voltage", "road_height")


def paper_comparison(results: dict[tuple[str, str], dict[str, float]]) -> tuple[str, dict]:
    """Markdown of ours beside the paper's, cell by cell with the ratio."""
    lines: list[str] = []
    table: dict[str, dict] = {}
    for title, metrics in (("Maximum values (Table 3)", PAPER_METRICS[:2]),
                           ("RMS values (Table 4)", PAPER_METRICS[2:])):
        lines += [f"### {title}", "",
                  "| case | quantity | " + " | ".join(
                      f"{SHORT[c]} ours | {SHORT[c]} paper | ratio" for c in CONFIGS) + " |",
                  "|---|---|" + "---|---|---|" * len(CONFIGS)]
        for case in CASES:
            for m in metrics:
                cells = []
                for c in CONFIGS:
                    ours = results[(case, c)][m]
                    paper = PAPER[(case, c)][PAPER_METRICS.index(m)]
                    ratio = ours / paper
                    table.setdefault(f"{case}/{c}", {})[m] = {
                        "ours": ours, "paper": paper, "ratio": ratio}
                    flag = "" if abs(ratio - 1) <= 0.10 else " ✗"
                    cells.append(f"{ours:.4g} | {paper:g} | {ratio:.3f}{flag}")
                lines.append(f"| {case} | {METRIC_LABELS[m]} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines), table


#: reproduce.md's heading of the law table (what follows it is that table)
LAW_HEADING = "### I-Pn under other laws, delays and valve limits"


def paper_side_by_side(doc: dict[str, Any]) -> str:
    """Tables 3 and 4 in one, from reproduce.json: a row per case and configuration.

    Each cell is ours / the paper's (ratio), ✗ outside ±10 %; the README's
    block, so a newcomer reads both tables at one glance.
    """
    cells = doc["cells"]
    lines = ["| case | config | " + " | ".join(METRIC_LABELS[m] for m in PAPER_METRICS)
             + " |", "|---|---|" + "---|" * len(PAPER_METRICS)]
    for case in CASES:
        for c in CONFIGS:
            row = cells[f"{case}/{c}"]
            lines.append(f"| {case} | {SHORT[c]} | " + " | ".join(
                f"{row[m]['ours']:.4g} / {row[m]['paper']:g} ({row[m]['ratio']:.3f}"
                + (")" if abs(row[m]["ratio"] - 1) <= 0.10 else " ✗)") for m in PAPER_METRICS)
                + " |")
    lines += ["", f"{doc['pa_pn_within_10pct']} of {doc['pa_pn_cells']} Pa and Pn cells within "
              "±10 % of the paper; max and RMS of z1 [mm] and z1'' [m/s²]."]
    return "\n".join(lines)


def law_comparison(variants: dict[tuple[str, str], dict[str, float]],
                   results: dict[tuple[str, str], dict[str, float]]) -> tuple[str, dict]:
    """Markdown of I-Pn under each law of model.designs, as ratios to Pn, with wins counted."""
    from .model.designs import VARIANTS, wins

    by_config = {c: {case: results[(case, c)] for case in CASES} for c in CONFIGS}
    short = {"sprung_displacement_max_mm": "max dis", "sprung_accel_max": "max acc",
             "sprung_displacement_rms_mm": "RMS dis", "sprung_accel_rms": "RMS acc"}
    lines = ["| I-Pn law | " + " | ".join(f"{case}: max dis / max acc / RMS dis / RMS acc"
                                         for case in CASES)
             + " | lower than Pn | lower than Pa |", "|---|---|---|---|---|---|"]
    table: dict[str, dict] = {}
    for v in VARIANTS:
        ours = {case: variants[(case, v.label)] for case in CASES}
        cells = []
        for case in CASES:
            pn = by_config["pneumatic"][case]
            ratios = [ours[case][m] / pn[m] for m in PAPER_METRICS]
            cells.append(" / ".join(f"{r:.3f}" for r in ratios))
        vs_pn, vs_pa = wins(ours, by_config["pneumatic"]), wins(ours, by_config["passive"])
        lines.append(f"| {v.label} | " + " | ".join(cells)
                     + f" | {vs_pn[0]} of {vs_pn[1]} | {vs_pa[0]} of {vs_pa[1]} |")
        table[v.label] = {"metrics": ours, "lower_than_pn": vs_pn[0],
                          "lower_than_pa": vs_pa[0], "cells": vs_pn[1]}
    lines += ["", "Each cell is I-Pn / Pn under the same road (below 1: better than Pn); "
              + ", ".join(f"{v}" for v in short.values()) + " of z1 [mm] and z1'' [m/s²]."]
    return "\n".join(lines) + "\n", table


def _plot_case(case: str, series: dict[str, dict], out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    quantities = (("sprung_displacement", 1e3, "sprung displacement z1 [mm]", CONFIGS),
                  ("sprung_accel", 1.0, "sprung acceleration z1'' [m/s²]", CONFIGS),
                  ("air_spring_pressure", 1e-5, "air-spring pressure p_b [bar abs]",
                   ("pneumatic", "integrated")))
    for name, scale, label, configs in quantities:
        fig, ax = plt.subplots(figsize=(8, 3.6), dpi=110)
        for c in configs:
            s = series[c]
            ax.plot(s["t"], scale * s[name], label=SHORT[c], lw=1.0)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(label)
        ax.set_title(f"case {case}: {label.split(' [')[0]}")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        path = out / f"{case}_{name}.png"
        fig.savefig(path)
        plt.close(fig)
        files.append(path)
    return files


def _cpu_s() -> float:
    """CPU seconds of this process and of the workers it has reaped (a pool's, once shut)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def cmd_reproduce(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()

    from .model.designs import variant_ladders, variant_runs

    laws = variant_runs()
    paper = paper_runs()
    ladders = variant_ladders()
    bar = ProgressBar("reproduce", len(paper) + sum(map(len, ladders)))

    def done(key: tuple[str, str]) -> None:
        bar.advance()
        if not bar.enabled:  # a log keeps a line a run
            print(f"  {key[0]:>6} {SHORT.get(key[1], key[1])}: done", file=sys.stderr)

    def reused(key: tuple[str, str], source: tuple[str, str]) -> None:
        bar.advance()
        if not bar.enabled:
            print(f"  {key[0]:>6} {key[1]}: as {source[1]} (the limit never acted)",
                  file=sys.stderr)

    with bar:
        t0, c0 = time.monotonic(), _cpu_s()
        runs = run_batch(paper, workers=args.jobs,
                         keep=() if args.no_plots else PLOTTED_SERIES, done=done)
        t_paper, c_paper = time.monotonic() - t0, _cpu_s() - c0
        runs.update(run_limit_ladders(ladders, workers=args.jobs, keep=(), done=done,
                                      reused=reused))
        t_laws = time.monotonic() - t0 - t_paper
    results = {key: runs[key].metrics for key in paper}
    series: dict[str, dict[str, dict]] = {}
    for (case, c) in paper:
        series.setdefault(case, {})[c] = runs[(case, c)].series
    markdown, table = paper_comparison(results)
    pa_pn = [v for k, row in table.items() if not k.endswith("integrated") for v in row.values()]
    within = sum(abs(v["ratio"] - 1) <= 0.10 for v in pa_pn)
    summary = f"{within} of {len(pa_pn)} Pa and Pn cells within ±10 % of the paper"
    law_md, law_table = law_comparison({key: runs[key].metrics for key in laws}, results)
    text = (f"{markdown}\n{summary} (✗ marks a cell outside ±10 %).\n\n"
            f"{LAW_HEADING}\n\n{law_md}")
    print(text)
    (out / "reproduce.md").write_text(text)
    (out / "reproduce.json").write_text(json.dumps(
        {"cells": table, "pa_pn_within_10pct": within, "pa_pn_cells": len(pa_pn),
         "metrics": {f"{k[0]}/{k[1]}": v for k, v in results.items()},
         "laws": law_table,
         "timing": {"paper_runs_wall_s": t_paper, "paper_runs_cpu_s": c_paper,
                    "law_rows_wall_s": t_laws, "workers": args.jobs}}, indent=2) + "\n")
    if not args.no_plots:
        for case in CASES:
            _plot_case(case, series[case], out)
    print(f"wrote {out}/reproduce.md, reproduce.json and plots "
          f"({time.monotonic() - start:.1f} s)", file=sys.stderr)
    # the speed target (<= 1.5 s, benchmarks/plant.py) is the paper runs' wall time; the law
    # rows are extra
    print(f"timing: the {len(paper)} paper runs {t_paper:.2f} s wall ({c_paper:.2f} s CPU) on "
          f"{args.jobs} worker(s), the {len(laws)} law rows {t_laws:.2f} s, the command "
          f"after its imports {time.monotonic() - start:.2f} s", file=sys.stderr)
    return 0


def _margin_row(label: str, params: ControllerParams, m: LoopMargins) -> str:
    gains = {"pi": f"kp {params.kp:.4g}, Ti {params.Ti:.4g} s",
             "pi_ride_height": f"kp {params.kp:.4g}, Ti {params.Ti:.4g} s, "
                               f"k_h {params.height_gain:.4g} V/m, Ti_h {params.height_Ti:.4g} s",
             "skyhook": f"c_sky {params.sky_damping:.4g}, T_v {params.velocity_leak:.4g} s, "
                        f"k_f {params.force_gain:.3g}, k_r {params.travel_rate_gain:.4g}, "
                        f"k_h {params.height_gain:.4g}, Ti_h {params.height_Ti:.4g} s"}[params.law]
    return (f"| {label} | {params.law}: {gains} | {m.delay_ticks} | "
            f"{'yes' if m.stable else 'NO'} | {m.gain_margin:.3g} ({m.gain_margin_db:.1f} dB) | "
            f"{m.phase_margin_deg:.1f}° at {m.crossover_hz:.3g} Hz | "
            f"{m.delay_margin_ticks:.2f} | {m.extra_ticks_stable} | {m.largest_pole:.5f} |")


def cmd_tune(args: argparse.Namespace) -> int:
    from .model.tuning import (
        MIN_EXTRA_TICKS,
        MIN_GAIN_MARGIN,
        loop_margins,
        robust_pi,
        substep_check,
        tune_gains,
    )

    cfg = load_suite_config(args.params) if args.params else paper_suite_config("random",
                                                                               "integrated")
    if args.delay is not None:
        cfg = cfg.replace(run=cfg.run.replace(actuation_delay_ticks=args.delay))
    d = cfg.run.delay_ticks
    with ProgressBar("tune", 3) as bar:  # the three searches; the table is quick
        rep = tune_gains(cfg)
        bar.advance()
        check = substep_check(cfg, rep.zn.k_th)
        bar.advance()
        robust, robust_m = robust_pi(cfg, rep.zn)
        bar.advance()
    zn = rep.zn
    print(f"Ziegler-Nichols second method on the {1 / cfg.run.dt:g} Hz sampled loop "
          f"(P only, actuation delay d = {d}):")
    print(f"  critical gain    k_th = {zn.k_th:.4g} V/(m/s²)")
    print(f"  period           T_th = {1e3 * zn.T_th:.4g} ms ({zn.ultimate_frequency:.4g} Hz, "
          f"Nyquist {0.5 / cfg.run.dt:g} Hz)")
    print(f"  classic PI       kp = {zn.delta} k_th = {zn.kp:.4g}, "
          f"Ti = {zn.lam} T_th = {1e3 * zn.Ti:.4g} ms")
    print(f"  sub-step check   growth per window at k_th {check.coarse:.4f} with "
          f"{check.substeps} sub-steps, {check.fine:.4f} with {SWEEP_FINER * check.substeps}: "
          + ("converged" if check.change <= SWEEP_CONVERGENCE_TOL else
             f"WARNING: {100 * check.change:.2g} % apart (> {100 * SWEEP_CONVERGENCE_TOL:g} %)"))
    if check.change > SWEEP_CONVERGENCE_TOL:
        print(f"warning: tune: k_th is not converged in the sub-steps ({100 * check.change:.3g} %)",
              file=sys.stderr)
    print(f"\nMargins on the linearized loop (gain margin: the factor on the whole law at "
          f"which a pole leaves the unit circle; delay margin: the extra delay in ticks the poles "
          f"survive, whole ticks then a blend; extra ticks: its whole part). Default laws need "
          f"gain margin >= {MIN_GAIN_MARGIN:g} and >= {MIN_EXTRA_TICKS} extra tick.\n")
    print("| loop | law and gains | d | stable | gain margin | phase margin | delay margin "
          "[ticks] | extra ticks | largest pole |z| |")
    print("|---|---|---|---|---|---|---|---|---|")
    classic = cfg.controller.replace(law="pi", kp=zn.kp, Ti=zn.Ti, Td=0.0)
    print(_margin_row("classic ZN PI", classic, rep.classic))
    print(_margin_row(f"robust PI (d = {d})", robust, robust_m))
    print(_margin_row("configured", cfg.controller, rep.chosen))
    if cfg.controller.law != "pi" or cfg.controller.kp != DEFAULT_KP:
        paper_pi = cfg.controller.replace(law="pi", kp=DEFAULT_KP, Ti=DEFAULT_TI, Td=0.0)
        print(_margin_row("paper PI", paper_pi, loop_margins(cfg, paper_pi)))
    if args.json:
        out = rep.as_dict()
        out["robust_pi"] = {"kp": robust.kp, "Ti": robust.Ti, "margins": robust_m.as_dict()}
        Path(args.json).write_text(json.dumps(out, indent=2, default=float) + "\n")
    if args.write:
        chosen = cfg.controller if rep.chosen.meets(MIN_GAIN_MARGIN, MIN_EXTRA_TICKS) else robust
        save_suite_config(cfg.replace(controller=chosen), args.write,
                          header=f"written by pneumatic-suspension tune (d = {d}): "
                                 f"k_th={zn.k_th:.6g}, T_th={zn.T_th:.6g} s; law {chosen.law}")
        print(f"wrote {args.write} ({chosen.law}"
              + ("" if chosen is cfg.controller else ": the configured law misses the margins, "
                 "so the robust PI") + ")")
    return 0


#: a sweep's sub-steps count as converged when a 5x finer run moves no metric by more
SWEEP_CONVERGENCE_TOL = 1e-3
SWEEP_FINER = 5


def _sweep_one(job: tuple[float, float]) -> tuple[float, float, dict[str, dict[str, float]],
                                                 dict[str, float]]:
    """Metrics per case, and each case's largest relative change of the four paper
    metrics between the default sub-steps and 5x as many (the gains move the stiff
    actuator's dynamics, so convergence at the default gains says nothing here).
    Where they differ by more than the tolerance the finer run's metrics are kept."""
    from .model.plant import DEFAULT_SUBSTEPS

    kp, ti = job
    row: dict[str, dict[str, float]] = {}
    change: dict[str, float] = {}
    for case in CASES:
        cfg = paper_suite_config(case, "integrated", kp=kp, Ti=ti)
        finer = cfg.replace(run=cfg.run.replace(
            substeps=SWEEP_FINER * DEFAULT_SUBSTEPS[cfg.configuration]))
        try:
            row[case] = run_closed_loop(cfg, record=False).metrics
            fine = run_closed_loop(finer, record=False).metrics
        except PlantDivergedError:
            row[case] = {}
            continue
        change[case] = max(abs(row[case][m] / fine[m] - 1.0) for m in PAPER_METRICS)
        if change[case] > SWEEP_CONVERGENCE_TOL:
            row[case] = fine   # show the converged figures, flagged
    return kp, ti, row, change


def cmd_sweep(args: argparse.Namespace) -> int:
    jobs = [(kp, ti) for kp in args.kp for ti in args.ti]
    bar = ProgressBar("sweep", len(CASES) + len(jobs))
    with bar:
        pn = {case: run_closed_loop(paper_suite_config(case, "pneumatic"), record=False).metrics
              for case in bar.wrap(CASES)}
        return _sweep_table(args, jobs, pn, bar)


def _sweep_table(args: argparse.Namespace, jobs: list[tuple[float, float]],
                 pn: dict[str, dict[str, float]], bar: ProgressBar) -> int:
    from .model.tuning import loop_growth

    lines = ["| kp | Ti [s] | loop |z|max | " + " | ".join(
        f"{c} RMS dis / acc (vs Pn)" for c in CASES) + " |", "|---|---|---|---|---|---|"]
    cfg = paper_suite_config("random", "integrated")
    unconverged = 0
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for kp, ti, row, change in bar.wrap(pool.map(_sweep_one, jobs)):
            cells = []
            for case in CASES:
                m = row[case]
                if not m:
                    cells.append("diverged")
                    continue
                d = m["sprung_displacement_rms_mm"] / pn[case]["sprung_displacement_rms_mm"]
                a = m["sprung_accel_rms"] / pn[case]["sprung_accel_rms"]
                flag = ""
                if change[case] > SWEEP_CONVERGENCE_TOL:
                    unconverged += 1
                    flag = f" ‡{100 * change[case]:.2g} %"
                    print(f"warning: kp={kp:g}, Ti={ti:g}, {case}: {SWEEP_FINER}x the sub-steps "
                          f"moves a metric by {100 * change[case]:.3g} % (> "
                          f"{100 * SWEEP_CONVERGENCE_TOL:g} %)", file=sys.stderr)
                cells.append(f"{m['sprung_displacement_rms_mm']:.3g} / "
                             f"{m['sprung_accel_rms']:.3g} ({d:.2f} / {a:.2f}){flag}")
            growth = loop_growth(cfg, kp, ti)
            lines.append(f"| {kp:g} | {ti:g} | {growth:.4f}{' ✗' if growth > 1 else ''} | "
                         + " | ".join(cells) + " |")
    lines += ["", f"‡ x %: the default sub-steps are off by x % in one of the four metrics "
              f"against {SWEEP_FINER}x as many ({unconverged} cells); those cells show the "
              f"finer run."]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    return 0


def cmd_convergence(args: argparse.Namespace) -> int:
    from .model.reference import run_reference

    print("| run | sub-steps | " + " | ".join(METRIC_LABELS[m] for m in PAPER_METRICS)
          + " | (relative error vs Radau rtol=1e-10)")
    print("|---|---|" + "---|" * len(PAPER_METRICS))
    # the Radau reference and each sub-step count: one piece of the bar each
    with ProgressBar("convergence", len(CASES) * len(CONFIGS) * (1 + len(args.substeps))) as bar:
        for case in CASES:
            for c in CONFIGS:
                cfg = paper_suite_config(case, c)
                cfg = cfg.replace(run=cfg.run.replace(duration=min(cfg.run.duration,
                                                                    args.duration)))
                ref = run_reference(cfg)
                bar.advance()
                for sub in args.substeps:
                    run = cfg.replace(run=cfg.run.replace(substeps=sub))
                    try:
                        m = run_closed_loop(run, record=False).metrics
                        errs = [f"{abs(m[k] / ref[k] - 1):.1e}" for k in PAPER_METRICS]
                    except PlantDivergedError:
                        errs = ["diverged"] * len(PAPER_METRICS)
                    print(f"| {case}/{SHORT[c]} | {sub} | " + " | ".join(errs) + " |",
                          flush=True)
                    bar.advance()
    return 0


def write_paper_configs(out_dir: str | Path) -> list[Path]:
    """config/*.yaml: one file per paper case x configuration, the realtime integrated
    variants, the rig default and the rig skyhook config."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    gains = (f"PI gains (integrated): kp = {DEFAULT_KP:g} = 0.45 k_th of the Ziegler-Nichols\n"
             f"experiment at d = 0, Ti = {DEFAULT_TI:g} s (docs/MODEL_NOTES.md item 8, "
             "docs/CONTROL.md).")
    written = []
    for case in CASES:
        for c in CONFIGS:
            path = out / config_file_name(case, c)
            save_suite_config(paper_suite_config(case, c), path, header=(
                f"Paper case {case}, {c} configuration. Generated by "
                "`pneumatic-suspension make-configs`; do not edit by hand.\n"
                f"{gains}\nNo valve-voltage limit: the paper states none (MODEL.md, Controller)."
                "\nRun: scripts/run_suite.sh --params this_file"))
            written.append(path)
    from .model.designs import RIG_D1, ROBUST_PI_D1

    for case in CASES:  # what run_suite.sh --mode realtime --config integrated runs
        path = out / config_file_name(case, "integrated").replace(".yaml", "_realtime.yaml")
        cfg = paper_suite_config(case, "integrated", mode="realtime")
        save_suite_config(cfg.replace(controller=RIG_D1), path, header=(
            f"Paper case {case}, integrated, realtime. Generated by `pneumatic-suspension "
            "make-configs`; do not edit by hand.\nRealtime means d = 1 (auto): the paper's PI "
            "(kp 0.7665) diverges with one tick of\ndelay, so this runs the skyhook rig law "
            "(model.designs.RIG_D1, +-10 V; it reads\nactuator_state: gain margin >= 2, stable "
            "with two more ticks; docs/CONTROL.md).\n"
            "Run: scripts/run_suite.sh --case " f"{case} --mode realtime (picks this file)"))
        written.append(path)
    rig = paper_suite_config("random", "integrated", mode="realtime")
    path = out / "rig_default.yaml"
    save_suite_config(rig.replace(controller=RIG_D1), path, header=(
        "Defaults for a real rig: realtime mode, so actuation delay d = 1 (auto), a\n"
        "+-10 V servo-valve limit with anti-windup, and the skyhook rig law of\n"
        "model.designs.RIG_D1 (gain margin >= 2, stable with two more ticks of delay; holds\n"
        "ride height: docs/CONTROL.md). It reads sprung_accel and actuator_state: on a rig,\n"
        "rig_adapter maps a ride-height sensor and a dP transducer (actuator_enabled:=true,\n"
        "docs/HIL.md). A rig with only an accelerometer: config/rig_accel_only.yaml.\n"
        "Generated by `pneumatic-suspension make-configs`."))
    written.append(path)
    path = out / "rig_accel_only.yaml"
    save_suite_config(rig.replace(controller=ROBUST_PI_D1), path, header=(
        "A real rig with only an accelerometer: realtime mode, d = 1 (auto), +-10 V with\n"
        "anti-windup, PI gains kp = "
        f"{ROBUST_PI_D1.kp:g}, Ti = {ROBUST_PI_D1.Ti:g} s: the PI of\n"
        "`pneumatic-suspension tune --delay 1` (gain margin >= 2, stable with d = 2); the\n"
        "paper's PI (kp 0.7665) diverges with one tick of delay (docs/CONTROL.md).\n"
        "PI on acceleration holds no ride height (60 s of the random road: max |z1| 2.8x\n"
        "Pn's): config/rig_default.yaml does, with a ride-height sensor and a dP transducer.\n"
        "Generated by `pneumatic-suspension make-configs`."))
    written.append(path)
    return written


def cmd_make_configs(args: argparse.Namespace) -> int:
    for path in write_paper_configs(args.out):
        print(path)
    return 0


def _delegate(module: str, argv: Sequence[str]) -> int:
    import importlib

    return int(importlib.import_module(module).main(list(argv)) or 0)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pneumatic-suspension", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="one configuration on one road")
    s.add_argument("--params", help="config/*.yaml (ros__parameters layout)")
    s.add_argument("--case", default="random", help="1/2/3 or sine/random/step")
    s.add_argument("--config", choices=CONFIGS, default=None)
    s.add_argument("--duration", type=float, default=None)
    s.add_argument("--format", choices=("csv", "npz"), default="csv")
    s.add_argument("--out", default="results")
    s.set_defaults(func=cmd_simulate)

    r = sub.add_parser("reproduce", help="the paper's Tables 3 and 4 and Figures")
    r.add_argument("--out", default="results/reproduce")
    r.add_argument("--jobs", type=int, default=2)
    r.add_argument("--no-plots", action="store_true")
    r.set_defaults(func=cmd_reproduce)

    t = sub.add_parser("tune", help="Ziegler-Nichols second method")
    t.add_argument("--params", help="base config (default: case 2, integrated)")
    t.add_argument("--delay", type=int, help="actuation delay d in ticks (default: the config's)")
    t.add_argument("--write", help="write a config file with the chosen gains")
    t.add_argument("--json", help="write the tuning report as JSON")
    t.set_defaults(func=cmd_tune)

    w = sub.add_parser("sweep", help="PI gains vs the paper's cases")
    w.add_argument("--kp", type=float, nargs="+", default=[0.3, 0.7665, 1.2, 1.6])
    w.add_argument("--ti", type=float, nargs="+", default=[0.0053, 0.1499, 1.0, math.inf])
    w.add_argument("--jobs", type=int, default=2)
    w.add_argument("--out")
    w.set_defaults(func=cmd_sweep)

    c = sub.add_parser("convergence", help="RK4 sub-steps vs Radau")
    c.add_argument("--substeps", type=int, nargs="+", default=[1, 2, 3, 4, 8])
    c.add_argument("--duration", type=float, default=1.0)
    c.set_defaults(func=cmd_convergence)

    m = sub.add_parser("make-configs", help="write config/*.yaml")
    m.add_argument("--out", default="config")
    m.set_defaults(func=cmd_make_configs)

    for name, (_, text) in DELEGATED.items():
        sub.add_parser(name, help=text, add_help=False)   # parsed by its own module
    return p


#: sub-commands whose arguments their own module parses (main(argv) -> int)
DELEGATED = {
    "report": ("pneumatic_suspension_ros.report", "tables, CSV and plots from recorded bags"),
    "bag-recover": ("pneumatic_suspension_ros.bag.recover", "recover a killed recorder's bag"),
    "lifecycle": ("pneumatic_suspension_ros.nodes.lifecycle_client",
                  "get or change a managed node's lifecycle state (ros2 lifecycle's job)"),
}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in DELEGATED:
        return _delegate(DELEGATED[argv[0]][0], argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ParameterError as exc:
        print(f"pneumatic-suspension: error: {exc}", file=sys.stderr)
        return 2
    except PlantDivergedError as exc:
        print(f"pneumatic-suspension: the model diverged: {exc}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
