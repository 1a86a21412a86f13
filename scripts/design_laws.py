#!/usr/bin/env python3
"""How the skyhook gains of model/designs.py were found, rerunnable.

    python scripts/design_laws.py rig       # grid on 60 s of the random road, d = 1, +-10 V
    python scripts/design_laws.py comfort   # Nelder-Mead on the three paper roads, d = 0
        [--limit V] [--min-gm 2] [--extra-ticks 0] [--start COMFORT_D0] [--evals N]
        [--cap C] [--x0 JSON]                   # C: clip each cell's hinge (count the wins)
    python scripts/design_laws.py verify    # margins and the 12 cells of every d = 0 design
                                            # at +-10 V, +-30 V, unlimited, 20 and 100 sub-steps

Every candidate must first pass margins on the linearized loop (gain margin on
the whole law, stable at half gain, and the extra ticks of delay asked: 2 for
the rig law; for the comfort laws --extra-ticks, 1 for COMFORT_D0_LATE_SAFE);
only then is it simulated. Figures are ratios to Pn on the same road: max |z1|,
max |z1''|, RMS z1, RMS z1''. The comfort search is nine-dimensional (skyhook
c_sky and T_v, force loop k_f, Ti_F, T_F, feedforward alpha = -k_r kv, target
c_rel, ride height k_h, Ti_h) and local: the shipped designs came from chains
of restarts (docs/CONTROL.md). The laws that cancel the actuator's own
flow make its flow law stiff: they are searched with 20 RK4 sub-steps
(--substeps), and `verify` counts a cell as won only if it is below Pn with
20 and with 100, and warns where the two differ by more than 0.1 %.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from pneumatic_suspension_ros.model import ControllerParams, run_closed_loop  # noqa: E402
from pneumatic_suspension_ros.model.designs import (  # noqa: E402
    COMFORT_DESIGNS,
    COMFORT_SUBSTEPS,
    RIG_D1,
)
from pneumatic_suspension_ros.model.paper import CASES, PAPER_METRICS, paper_suite_config  # noqa: E402
from pneumatic_suspension_ros.model.plant import PlantDivergedError  # noqa: E402
from pneumatic_suspension_ros.progress import ProgressBar  # noqa: E402
from pneumatic_suspension_ros.model.tuning import (  # noqa: E402
    loop_margins,
    loop_model,
    spectral_growth,
)

#: the travel rate the valve passes per volt with the paper's numbers (docs/CONTROL.md)
KV = 0.0979


def robust(params: ControllerParams, delay: int, extra: int) -> bool:
    model = loop_model(paper_suite_config("random", "integrated"), params)
    if any(spectral_growth(model.closed_loop(delay, g)) >= 1.0 for g in (0.5, 1.0, 2.0)):
        return False
    return all(spectral_growth(model.closed_loop(delay + e)) < 1.0 for e in range(1, extra + 1))


def ratios(params: ControllerParams, delay: int, case: str, duration: float | None = None
           ) -> list[float] | None:
    runs = {}
    for configuration in ("pneumatic", "integrated"):
        cfg = paper_suite_config(case, configuration)
        run = cfg.run.replace(actuation_delay_ticks=delay)
        if duration is not None:
            run = run.replace(duration=duration)
        try:
            runs[configuration] = run_closed_loop(
                cfg.replace(run=run, controller=params), record=False).metrics
        except PlantDivergedError:
            return None
    return [runs["integrated"][m] / runs["pneumatic"][m] for m in PAPER_METRICS]


def _rig_candidate(gains: tuple[float, float, float]) -> tuple[tuple, list | None]:
    height_gain, height_ti, sky = gains
    params = RIG_D1.replace(height_gain=height_gain, height_Ti=height_ti, sky_damping=sky)
    if not robust(params, 1, 2):
        return gains, None
    return gains, ratios(params, 1, "random", 60.0)


def rig(args: argparse.Namespace) -> None:
    grid = list(itertools.product((5.0, 15.0, 20.0), (1.5, 3.0), (500.0, 1500.0, 2500.0)))
    print("| k_h [V/m] | Ti_h [s] | c_sky [N*s/m] | random 60 s vs Pn |")
    print("|---|---|---|---|")
    with ProcessPoolExecutor(args.jobs) as pool, ProgressBar("rig grid", len(grid)) as bar:
        for gains, r in bar.wrap(pool.map(_rig_candidate, grid)):
            shown = "misses the margins" if r is None else " / ".join(f"{v:.3f}" for v in r)
            print(f"| {gains[0]:g} | {gains[1]:g} | {gains[2]:g} | {shown} |", flush=True)
    print(f"shipped: k_h {RIG_D1.height_gain:g}, Ti_h {RIG_D1.height_Ti:g}, "
          f"c_sky {RIG_D1.sky_damping:g}")


#: the d = 0 comfort search: x = (ln c_sky, ln T_v, ln k_f, alpha = -k_r kv, ln k_h, ln Ti_h,
#: c_rel / 1000, 0.01 / Ti_F (<= 0: no force integral), ln T_F)
COMFORT_DIMENSIONS = 9


def _comfort_params(x: np.ndarray) -> ControllerParams:
    c, tv, kf, alpha, kh, tih, crel, ki, tf = x
    return ControllerParams(law="skyhook", sky_damping=math.exp(c),
                            velocity_leak=min(math.exp(tv), 1e4), force_gain=min(math.exp(kf), 1.0),
                            travel_rate_gain=-alpha / KV, height_gain=math.exp(kh),
                            height_Ti=math.exp(tih), relative_damping=1000.0 * crel,
                            force_Ti=math.inf if ki <= 0 else 0.01 / ki,
                            force_leak=min(math.exp(tf), 1e4))


def _comfort_x(p: ControllerParams) -> np.ndarray:
    return np.array([math.log(p.sky_damping), math.log(p.velocity_leak), math.log(p.force_gain),
                     -p.travel_rate_gain * KV, math.log(p.height_gain), math.log(p.height_Ti),
                     p.relative_damping / 1000.0,
                     0.0 if math.isinf(p.force_Ti) else 0.01 / p.force_Ti,
                     math.log(min(p.force_leak, 1e4))])


@functools.lru_cache(maxsize=None)
def _pn(case: str, substeps: int = 0) -> dict[str, float]:
    cfg = paper_suite_config(case, "pneumatic")
    if substeps:
        cfg = cfg.replace(run=cfg.run.replace(substeps=substeps))
    return run_closed_loop(cfg, record=False).metrics


def paper_ratios(params: ControllerParams, limit: float, substeps: int = 0
                 ) -> dict[str, list[float]] | None:
    """I-Pn / Pn on the three paper roads at d = 0 and +-limit V (None: diverged)."""
    out = {}
    for case in CASES:
        cfg = paper_suite_config(case, "integrated")
        run = cfg.run.replace(substeps=substeps) if substeps else cfg.run
        law = params.replace(u_min=-limit, u_max=limit)
        try:
            metrics = run_closed_loop(cfg.replace(run=run, controller=law), record=False).metrics
        except PlantDivergedError:
            return None
        pn = _pn(case, substeps)
        out[case] = [metrics[m] / pn[m] for m in PAPER_METRICS]
    return out


def margins_met(params: ControllerParams, min_gm: float, extra: int) -> tuple[bool, float]:
    """(the d = 0 law meets gain margin min_gm, `extra` extra ticks and half gain; its GM)."""
    cfg = paper_suite_config("random", "integrated")
    m = loop_margins(cfg, params, delay=0, max_gain=10.0)
    half = spectral_growth(loop_model(cfg, params).closed_loop(0, 0.5)) < 1.0
    return m.stable and half and m.gain_margin >= min_gm and m.extra_ticks_stable >= extra, \
        m.gain_margin


def comfort_cost(params: ControllerParams, limit: float, min_gm: float, extra: int,
                 hinge: float = 20.0, substeps: int = COMFORT_SUBSTEPS, cap: float = math.inf
                 ) -> float:
    """Sum of ln(I-Pn / Pn) over the 12 cells, plus `hinge` x the part of each above ln 0.99
    (pulls every cell under Pn with 1 % to spare before any is made better); margins first.
    A finite `cap` clips each cell's hinge part there, so a cell out of reach (at +-10 V the
    random road's, 6-36 % above Pn) stops outweighing the ones within a few per cent: the
    hinge then counts the cells lost, smoothed over `cap` of ln(ratio)."""
    return _comfort_eval(params, limit, min_gm, extra, hinge, substeps, cap)[0]


def _comfort_eval(params: ControllerParams, limit: float, min_gm: float, extra: int,
                  hinge: float, substeps: int, cap: float) -> tuple[float, int]:
    """(comfort_cost, cells below Pn; -1 when the margins fail or the plant diverged)."""
    ok, gm = margins_met(params, min_gm, extra)
    if not ok:
        return 100.0 + 10.0 * max(0.0, min_gm - gm), -1
    r = paper_ratios(params, limit, substeps)
    if r is None:
        return 90.0, -1
    logs = np.log(np.array([r[case] for case in CASES]).ravel())
    over = np.minimum(np.maximum(0.0, logs + 0.01), cap)
    return float(logs.sum() + hinge * over.sum()), int((logs < 0.0).sum())


def comfort(args: argparse.Namespace) -> None:
    if args.x0:
        x0 = np.array(json.loads(args.x0), dtype=float)
        if x0.shape != (COMFORT_DIMENSIONS,):
            raise SystemExit(f"--x0 needs {COMFORT_DIMENSIONS} numbers, got {args.x0!r}")
    else:
        x0 = _comfort_x(COMFORT_DESIGNS[args.start][0])
    best: list = [math.inf, None]
    evals = [0]
    bar = ProgressBar("comfort search (evaluations)", args.evals)

    def cost(x: np.ndarray) -> float:
        j, won = _comfort_eval(_comfort_params(x), args.limit, args.min_gm, args.extra_ticks,
                               args.hinge, args.substeps, args.cap)
        evals[0] += 1
        bar.advance()
        if j < best[0]:
            best[:] = [j, x.copy()]
            print(f"eval {evals[0]} cost {j:.4f} wins {won}: {json.dumps(list(map(float, x)))}",
                  file=sys.stderr, flush=True)
        return j

    simplex = [x0] + [x0 + args.step * np.eye(COMFORT_DIMENSIONS)[i]
                      for i in range(COMFORT_DIMENSIONS)]
    with bar:
        minimize(cost, x0, method="Nelder-Mead", options={
            "maxfev": args.evals, "initial_simplex": np.array(simplex), "xatol": 1e-3,
            "fatol": 1e-4})
    shown = _comfort_params(best[1])
    print(json.dumps({k: shown.to_mapping()[k] for k in COMFORT_FIELDS}, indent=2))
    report(shown, args.min_gm, args.extra_ticks, args.substeps)


#: the gains the comfort search sets
COMFORT_FIELDS = ("sky_damping", "velocity_leak", "force_gain", "travel_rate_gain", "height_gain",
                  "height_Ti", "relative_damping", "force_Ti", "force_leak")


def report(params: ControllerParams, min_gm: float = 2.0, extra: int = 0,
           substeps: int = COMFORT_SUBSTEPS) -> None:
    """Margins, and the 12 ratios at +-10 V, +-30 V and unlimited with `substeps` and 5x as
    many RK4 sub-steps: a cell counts as won only if it is below Pn at both."""
    cfg = paper_suite_config("random", "integrated")
    m = loop_margins(cfg, params, delay=0)
    print(f"gain margin {m.gain_margin:.3f}, delay margin {m.delay_margin_ticks:.2f} ticks, "
          f"phase margin {m.phase_margin_deg:.1f} deg; meets GM >= {min_gm:g} with {extra} "
          f"extra tick(s): {margins_met(params, min_gm, extra)[0]}")
    for limit in (10.0, 30.0, math.inf):
        coarse = paper_ratios(params, limit, substeps)
        fine = paper_ratios(params, limit, 5 * substeps)
        if coarse is None or fine is None:
            print(f"+-{limit:g} V: diverged")
            continue
        held = sum(c < 1.0 and f < 1.0 for case in CASES
                   for c, f in zip(coarse[case], fine[case]))
        print(f"+-{limit:g} V: {held} of 12 below Pn at {substeps} and {5 * substeps} sub-steps; "
              + " | ".join(f"{case}: " + " / ".join(f"{v:.3f}" for v in coarse[case])
                           for case in CASES))
        for case in CASES:
            for name, c, f in zip(PAPER_METRICS, coarse[case], fine[case]):
                if abs(c / f - 1.0) > 1e-3:   # above 0.1 %: not converged in the sub-steps
                    print(f"  warning: {case} {name}: {c:.4f} with {substeps} sub-steps, "
                          f"{f:.4f} with {5 * substeps} ({100 * (c / f - 1.0):+.2f} %)")


def verify(args: argparse.Namespace) -> None:
    with ProgressBar("verify (designs)", len(COMFORT_DESIGNS)) as bar:
        for name, (params, gm, extra, limit) in bar.wrap(COMFORT_DESIGNS.items()):
            print(f"## {name} (searched at +-{limit:g} V)")
            report(params, gm, extra, args.substeps)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("which", choices=("rig", "comfort", "verify"))
    ap.add_argument("--evals", type=int, default=300, help="comfort: Nelder-Mead evaluations")
    ap.add_argument("--limit", type=float, default=math.inf, help="comfort: valve limit [V]")
    ap.add_argument("--min-gm", type=float, default=2.0, help="comfort: least gain margin")
    ap.add_argument("--extra-ticks", type=int, default=0,
                    help="comfort: extra ticks of delay the law must survive")
    ap.add_argument("--start", default="COMFORT_D0", choices=tuple(COMFORT_DESIGNS),
                    help="comfort: the shipped design the simplex starts from")
    ap.add_argument("--step", type=float, default=0.15, help="comfort: initial simplex size")
    ap.add_argument("--substeps", type=int, default=COMFORT_SUBSTEPS,
                    help="comfort, verify: RK4 sub-steps of the I-Pn runs (verify adds 5x)")
    ap.add_argument("--hinge", type=float, default=20.0,
                    help="comfort: weight of the cells above 0.99 x Pn")
    ap.add_argument("--cap", type=float, default=math.inf,
                    help="comfort: clip each cell's hinge part at this much of ln(ratio)")
    ap.add_argument("--x0", default="",
                    help="comfort: start from this JSON vector (a 'cost' line) instead of --start")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    {"rig": rig, "comfort": comfort, "verify": verify}[args.which](args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
