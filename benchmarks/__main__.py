"""Run every benchmark (or the ones named) with its defaults, one after another: `make bench`.

Why a runner: the benchmarks are modules of one package, so the list of them
is this package's, not a glob over file names; the soak's length is the one
default a caller usually shortens (--soak-minutes, SOAK_MINUTES in make).
"""

from __future__ import annotations

import argparse
import subprocess
import sys

from benchmarks.common import ROOT, module_cmd

#: every benchmark, in the order `make bench` runs them (quick ones first)
BENCHMARKS = ("wire", "valve_input", "plant", "hotloop", "floor", "recorder", "failsafe",
              "realtime_model", "suite", "knobs", "soak")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    p.add_argument("names", nargs="*", metavar="NAME",
                   help=f"benchmarks to run (default: all of {', '.join(BENCHMARKS)})")
    p.add_argument("--soak-minutes", type=float, default=1.0,
                   help="the soak's length (1; its own default is 10)")
    args = p.parse_args(argv)
    unknown = [n for n in args.names if n not in BENCHMARKS]
    if unknown:
        p.error(f"no benchmark {', '.join(map(repr, unknown))}: one of {', '.join(BENCHMARKS)}")
    failed = []
    for name in args.names or BENCHMARKS:
        print(f"== benchmarks.{name}", flush=True)
        bench_args = ["--minutes", str(args.soak_minutes)] if name == "soak" else []
        # a process each: a benchmark may leave its interpreter changed (gc off, rclpy)
        rc = subprocess.run(module_cmd(name, *bench_args), cwd=ROOT).returncode
        if rc:
            failed.append(f"{name} ({rc})")
    if failed:
        print(f"benchmarks that reported a miss or failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
