#!/usr/bin/env python3
"""How the skyhook gains of model/designs.py were found, rerunnable.

    python scripts/design_laws.py rig       # grid on 60 s of the random road, d = 1, +-10 V
    python scripts/design_laws.py comfort   # Nelder-Mead on the three paper roads, d = 0
        [--evals N] [--jobs 2]

Every candidate must first pass the margins tuning.py demands (gain margin >= 2
on the whole law, stable with 2 extra ticks for the rig law and 1 for the
comfort law, and with half the gain); only then is it simulated. Figures are
ratios to Pn on the same road: max |z1|, max |z1''|, RMS z1, RMS z1''.
"""

from __future__ import annotations

import argparse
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
from pneumatic_suspension_ros.model.designs import COMFORT_D0, RIG_D1  # noqa: E402
from pneumatic_suspension_ros.model.paper import PAPER_METRICS, paper_suite_config  # noqa: E402
from pneumatic_suspension_ros.model.plant import PlantDivergedError  # noqa: E402
from pneumatic_suspension_ros.model.tuning import loop_model, spectral_growth  # noqa: E402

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
    with ProcessPoolExecutor(args.jobs) as pool:
        for gains, r in pool.map(_rig_candidate, grid):
            shown = "misses the margins" if r is None else " / ".join(f"{v:.3f}" for v in r)
            print(f"| {gains[0]:g} | {gains[1]:g} | {gains[2]:g} | {shown} |", flush=True)
    print(f"shipped: k_h {RIG_D1.height_gain:g}, Ti_h {RIG_D1.height_Ti:g}, "
          f"c_sky {RIG_D1.sky_damping:g}")


def _comfort_params(x: np.ndarray) -> ControllerParams:
    c, tv, kf, alpha, kh, tih = x
    return ControllerParams(law="skyhook", sky_damping=math.exp(c),
                            velocity_leak=min(math.exp(tv), 1e4), force_gain=min(math.exp(kf), 1.0),
                            travel_rate_gain=-alpha / KV, height_gain=math.exp(kh),
                            height_Ti=math.exp(tih))


def comfort(args: argparse.Namespace) -> None:
    def cost(x: np.ndarray) -> float:
        params = _comfort_params(x)
        if not robust(params, 0, 1):
            return 50.0
        total = 0.0
        for case in ("sine", "random", "step"):
            r = ratios(params, 0, case)
            if r is None:
                return 40.0
            total += math.log(r[0]) + math.log(r[3]) + 0.5 * (math.log(r[1]) + math.log(r[2]))
        return total

    p = COMFORT_D0
    x0 = np.array([math.log(p.sky_damping), math.log(p.velocity_leak), math.log(p.force_gain),
                   -p.travel_rate_gain * KV, math.log(p.height_gain), math.log(p.height_Ti)])
    res = minimize(cost, x0, method="Nelder-Mead", options={"maxfev": args.evals})
    best = _comfort_params(res.x)
    print(json.dumps({k: best.to_mapping()[k] for k in (
        "sky_damping", "velocity_leak", "force_gain", "travel_rate_gain", "height_gain",
        "height_Ti")}, indent=2))
    for case in ("sine", "random", "step"):
        r = ratios(best, 0, case)
        print(case, "vs Pn:", "diverged" if r is None else " / ".join(f"{v:.3f}" for v in r))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("which", choices=("rig", "comfort"))
    ap.add_argument("--evals", type=int, default=60, help="comfort: Nelder-Mead evaluations")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    {"rig": rig, "comfort": comfort}[args.which](args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
