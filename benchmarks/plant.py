"""Benchmark of the core: one 1 ms plant step, and `reproduce`'s nine paper runs.

Targets: the integrated step (4 RK4 sub-steps) <= 15 us median, so
the plant node spends ~1.5 % of its 1 ms tick on physics; the nine runs behind
`reproduce`'s tables <= 1.5 s wall on 2 workers. Beside the fast step it times
a textbook RK4 on `derivatives()` (the readable equations) in the same run, so
the speed-up reads the same on a loaded machine. Each figure is taken
`--repeat` times; a figure with a spread is median [min-max]. Prints figures,
asserts nothing.

    python -m benchmarks.plant [--steps 20000] [--repeat 1] [--jobs 2] [--per-run]
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

from benchmarks.common import parser, positive, spread, table_head, table_row
from pneumatic_suspension_ros.model import QuarterCarPlant, run_closed_loop
from pneumatic_suspension_ros.model.batch import run_batch
from pneumatic_suspension_ros.model.paper import CONFIGS, paper_runs

STEP_TARGET_US = {"integrated": 15.0}
REPRODUCE_TARGET_S = 1.5


def rk4_on_derivatives(plant: QuarterCarPlant) -> Callable[[float, float], None]:
    """plant.step coded generically on derivatives(): the 'before' of the fast step."""
    hs = plant.dt / plant.substeps
    half, sixth = 0.5 * hs, hs / 6.0

    def step(u: float, h: float) -> None:
        x = plant.state
        for _ in range(plant.substeps):
            k1 = plant.derivatives(x, u, h)
            k2 = plant.derivatives([xi + half * di for xi, di in zip(x, k1)], u, h)
            k3 = plant.derivatives([xi + half * di for xi, di in zip(x, k2)], u, h)
            k4 = plant.derivatives([xi + hs * di for xi, di in zip(x, k3)], u, h)
            x = [xi + sixth * (a + 2.0 * b + 2.0 * c + d)
                 for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]
        plant.state = x
    return step


def step_times(configuration: str, n: int, generic: bool = False) -> list[float]:
    """Wall time of n steps, each timed alone, on a held road that switches every 100 ms."""
    plant = QuarterCarPlant(configuration)
    step = rk4_on_derivatives(plant) if generic else plant.step
    times = []
    clock = time.perf_counter
    for k in range(n):
        h = 0.05 if (k // 100) % 2 else -0.05
        t0 = clock()
        step(0.5, h)
        times.append(clock() - t0)
    return times


def median_p99_us(times: list[float]) -> tuple[float, float]:
    ts = sorted(times)
    return 1e6 * statistics.median(ts), 1e6 * ts[int(0.99 * len(ts))]


def verdict(value: float, target: float | None) -> str:
    if target is None:
        return "-"
    return f"<= {target:g}: {'met' if value <= target else 'MISSED'}"


def timed(work: Callable[[], object]) -> tuple[float, float]:
    """(wall, CPU) seconds of work(), CPU counting the child processes it waited for."""
    t0, c0 = time.perf_counter(), os.times()
    work()
    c1 = os.times()
    cpu = (c1.user + c1.system + c1.children_user + c1.children_system
           - c0.user - c0.system - c0.children_user - c0.children_system)
    return time.perf_counter() - t0, cpu


def reproduce_command(no_plots: bool) -> None:
    """The whole `reproduce` command: interpreter, imports, runs, files (and plots)."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "pneumatic_suspension_ros.cli", "reproduce", "--out", out]
        subprocess.run(cmd + (["--no-plots"] if no_plots else []), check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__, full=True)
    p.add_argument("--steps", type=positive(int), default=20000)
    p.add_argument("--repeat", type=positive(int), default=1, help="take every figure N times")
    p.add_argument("--jobs", type=positive(int), default=2, help="reproduce's worker processes")
    p.add_argument("--per-run", action="store_true",
                   help="also time each paper run alone (real-time factors)")
    args = p.parse_args(argv)
    reps = range(args.repeat)

    print(f"one 1 ms plant step ({args.steps} steps, x{args.repeat})")
    print(table_head("configuration", "sub-steps", "median [us]", "p99 [us]",
                     "target (median)", "RK4 on derivatives() median [us]", "speed-up"))
    for c in CONFIGS:
        fast = [median_p99_us(step_times(c, args.steps)) for _ in reps]
        slow = [median_p99_us(step_times(c, args.steps // 4, generic=True))[0] for _ in reps]
        med = [m for m, _ in fast]
        ratio = [s / m for s, m in zip(slow, med)]
        print(table_row([c, QuarterCarPlant(c).substeps, spread(med),
                         spread([p for _, p in fast]),
                         verdict(statistics.median(med), STEP_TARGET_US.get(c)),
                         spread(slow), f"{spread(ratio)}x"]))

    runs = paper_runs()
    print(f"\nreproduce: the {len(runs)} paper runs (x{args.repeat}); CPU is this process and "
          f"its workers, so wall >> CPU / workers means the machine was busy")
    print(table_head("what", "wall [s]", "CPU [s]", "target (wall)"))
    for workers in (args.jobs, 1):
        walls, cpus = [], []
        for _ in reps:
            wall, cpu = timed(lambda: run_batch(runs, workers=workers, keep=()))
            walls.append(wall)
            cpus.append(cpu)
        what = (f"the {len(runs)} runs, {workers} workers (run_batch, as reproduce runs them)"
                if workers > 1 else f"the {len(runs)} runs, 1 process")
        target = verdict(statistics.median(walls), REPRODUCE_TARGET_S) if workers > 1 else "-"
        print(table_row([what, spread(walls, ".2f"), spread(cpus, ".2f"), target]))
    for no_plots in (True, False):
        label = "--no-plots" if no_plots else "with the 9 plots"
        walls, cpus = [], []
        for _ in reps:
            wall, cpu = timed(lambda: reproduce_command(no_plots))
            walls.append(wall)
            cpus.append(cpu)
        print(table_row([f"`pneumatic-suspension reproduce {label}` (whole command)",
                         spread(walls, ".2f"), spread(cpus, ".2f"), "-"]))

    if args.per_run:
        print("\noffline paper runs (plant + controller + metrics, recording the series)")
        print(table_head("case", "configuration", "simulated [s]", "wall [s]",
                         "real-time factor"))
        for (case, c), cfg in runs.items():
            t0 = time.perf_counter()
            run_closed_loop(cfg)
            wall = time.perf_counter() - t0
            print(table_row([case, c, f"{cfg.run.duration:g}", f"{wall:.2f}",
                             f"{cfg.run.duration / wall:.1f}x"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
