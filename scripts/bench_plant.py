#!/usr/bin/env python3
"""Benchmark of the core: wall time of one 1 ms plant step, and offline real-time factors.

Target: the integrated step <= 50 us median, so the plant node spends under
5 % of its 1 ms budget on physics. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time

from pneumatic_suspension_ros.model import QuarterCarPlant, run_closed_loop
from pneumatic_suspension_ros.model.paper import CASES, CONFIGS, paper_suite_config


def step_times(configuration: str, n: int) -> list[float]:
    plant = QuarterCarPlant(configuration)
    times = []
    clock = time.perf_counter
    for k in range(n):
        h = 0.05 if (k // 100) % 2 else -0.05   # a held random-like road keeps it busy
        t0 = clock()
        plant.step(0.5, h)
        times.append(clock() - t0)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=20000)
    args = parser.parse_args()
    print(f"one 1 ms plant step ({args.steps} steps)")
    print("| configuration | sub-steps | median [us] | p99 [us] | share of 1 ms |")
    print("|---|---|---|---|---|")
    for c in CONFIGS:
        ts = sorted(step_times(c, args.steps))
        med, p99 = 1e6 * statistics.median(ts), 1e6 * ts[int(0.99 * len(ts))]
        print(f"| {c} | {QuarterCarPlant(c).substeps} | {med:.1f} | {p99:.1f} | "
              f"{med / 10:.1f} % |")
    print("\noffline paper runs (plant + controller + metrics, recording the series)")
    print("| case | configuration | simulated [s] | wall [s] | real-time factor |")
    print("|---|---|---|---|---|")
    for case in CASES:
        for c in CONFIGS:
            cfg = paper_suite_config(case, c)
            t0 = time.perf_counter()
            run_closed_loop(cfg)
            wall = time.perf_counter() - t0
            print(f"| {case} | {c} | {cfg.run.duration:g} | {wall:.2f} | "
                  f"{cfg.run.duration / wall:.1f}x |")


if __name__ == "__main__":
    main()
