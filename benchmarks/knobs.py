"""A/B the realtime loop's knobs: the same realtime run under each variant of node parameters.

Each variant is the realtime params file (config/case2_random_integrated_realtime.yaml,
or --params) with some node parameters set; the variants run one after another,
--pairs rounds in alternating order (the machine's load drifts: neighbours in a
round are measured under about the same), each as this process is or as an
ordinary user gets it (--privileges, as benchmarks.suite), optionally beside one
busy process, and one table sets every run side by side: inside-window share,
late ticks and answers, longest plant stall, fail-safe trips, p50/p99/p99.9, the
scheduling and timer slack each got, and the load.

    python -m benchmarks.knobs [--duration 20] [--pairs 2] [--busy]
                               [--privileges as-is|non-root|both] [--controller python|ecu]
                               [--variant NAME=NODE.PARAM:VALUE,...]... [--params FILE]
                               [--record] [--out DIR] [--json FILE]

Without --variant: base (the defaults), slack1 (plant and pi_controller
timer_slack_ns 1), spin100 and spin300 (plant tick_spin_us 100 and 300), the
knobs of docs/INSTALL.md "Realtime priority". A variant's value is an int, a
float, true/false or a string (1, 0.001, off); its name must be unique, e.g.
    --variant base= --variant pinned_off=plant.cpu_affinity:off
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from benchmarks.common import (
    AS_IS,
    PRIVILEGES,
    ROOT,
    busy_process,
    load_text,
    parser,
    positive,
    write_json,
)
from benchmarks.suite import inside_window, privilege_cases, privilege_table, run
from pneumatic_suspension_ros.model.config_io import load_suite_config
from pneumatic_suspension_ros.model.params import ParameterError

DEFAULT_PARAMS = ROOT / "config" / "case2_random_integrated_realtime.yaml"
#: the knobs of issue 21 item 2, each against today's defaults
DEFAULT_VARIANTS = ("base=", "slack1=plant.timer_slack_ns:1,pi_controller.timer_slack_ns:1",
                    "spin100=plant.tick_spin_us:100", "spin300=plant.tick_spin_us:300")

Variant = tuple[str, dict[str, dict[str, Any]]]


def parse_variant(text: str) -> Variant:
    """NAME=NODE.PARAM:VALUE,... -> (NAME, {node: {param: value}}); ValueError naming the part."""
    name, sep, body = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"variant {text!r}: expected NAME=NODE.PARAM:VALUE,...")
    sets: dict[str, dict[str, Any]] = {}
    for item in filter(None, (part.strip() for part in body.split(","))):
        key, colon, value = item.partition(":")
        node, dot, param = key.partition(".")
        if not (colon and dot and node and param):
            raise ValueError(f"variant {name!r}: {item!r} is not NODE.PARAM:VALUE")
        sets.setdefault(node, {})[param] = scalar(value.strip())
    return name.strip(), sets


def scalar(text: str) -> Any:
    """A parameter value: int, float, true/false, else the string (off stays "off", not
    YAML 1.1's False)."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def variant_params(base: Path, sets: dict[str, dict[str, Any]], dest: Path) -> Path:
    """`base` with the variant's node parameters set, written to `dest` and checked there
    (an unknown node parameter is refused as run_suite would refuse it)."""
    doc = yaml.safe_load(base.read_text()) or {}
    for node, values in sets.items():
        doc.setdefault(node, {}).setdefault("ros__parameters", {}).update(values)
    dest.write_text(yaml.safe_dump(doc, sort_keys=False))
    load_suite_config(dest)
    return dest


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--duration", type=positive(), default=20.0, help="simulated seconds (20)")
    p.add_argument("--pairs", type=positive(int), default=2,
                   help="rounds over the variants, in alternating order (2)")
    p.add_argument("--busy", action="store_true", help="one busy process beside every run")
    p.add_argument("--privileges", choices=(*PRIVILEGES, "both"), default=AS_IS,
                   help="as this process is (default), as an ordinary user (non-root), or both")
    p.add_argument("--controller", choices=("python", "ecu"), default="python")
    p.add_argument("--variant", action="append", default=None,
                   help="NAME=NODE.PARAM:VALUE,... (repeat; default: "
                        f"{' '.join(v.split('=')[0] for v in DEFAULT_VARIANTS)})")
    p.add_argument("--params", type=Path, default=DEFAULT_PARAMS,
                   help="the params file every variant starts from")
    p.add_argument("--record", action="store_true", help="with bag_recorder (default: none)")
    p.add_argument("--out", type=Path, default=None, help="run folders (default: a temp dir)")
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args(argv)
    if not args.params.is_file():
        p.error(f"--params {str(args.params)!r}: no such file")
    try:
        variants = [parse_variant(v) for v in (args.variant or DEFAULT_VARIANTS)]
    except ValueError as exc:
        p.error(str(exc))
    names = [name for name, _ in variants]
    if len(set(names)) != len(names):
        p.error(f"--variant names must be unique: {', '.join(names)}")
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_knobs_"))
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    for name, sets in variants:
        try:
            files[name] = variant_params(args.params, sets, out / f"{name}.yaml")
        except ParameterError as exc:
            p.error(f"variant {name!r}: {exc}")
    cases = privilege_cases(args.privileges)
    # what suite.run reads: run_suite's realtime defaults, the variant's params file
    run_args = argparse.Namespace(sched_priority="auto", cpu_wake_latency="auto",
                                  duration=args.duration, no_record=not args.record,
                                  params=None)
    runs: dict[str, list[dict]] = {f"{n} {c}" if len(cases) > 1 else n: []
                                   for n in names for c in cases}
    print(f"bench_knobs: case 2 random, integrated, realtime {args.duration:g} s, "
          f"{args.controller} controller, {args.pairs} round(s) over {', '.join(names)}, "
          f"{'/'.join(cases)}{', one busy process' if args.busy else ''}; {load_text()}",
          flush=True)
    with busy_process(out, wanted=args.busy):
        if args.busy:
            time.sleep(1.0)  # on the CPU before the first run
        for i in range(args.pairs):
            for name in (names if i % 2 == 0 else names[::-1]):
                for case in (cases if i % 2 == 0 else cases[::-1]):
                    run_args.params = files[name]
                    rt = run("realtime", run_args, out / f"{name}{i}", args.controller, case)
                    rt["variant"] = name
                    runs[f"{name} {case}" if len(cases) > 1 else name].append(rt)
                    print(f"  {name} ({case}) #{i + 1}: {100 * inside_window(rt):.2f} % inside, "
                          f"stall {rt['max_lag_ms']:.1f} ms, p99 {rt['latency_p99_ms']:.2f} ms; "
                          f"{load_text()}", flush=True)
    print(f"bench_knobs: variants ({'; '.join(f'{n}: {describe(s)}' for n, s in variants)}); "
          f"run folders in {out}; {load_text()} now")
    print("\n".join("  " + line for line in privilege_table(runs)))
    write_json(args.json, {"variants": dict(variants), "runs": runs,
                           "privileges": cases, "busy": args.busy, "euid": os.geteuid()})
    return 0


def describe(sets: dict[str, dict[str, Any]]) -> str:
    """A variant's settings in one phrase ("defaults" when none)."""
    return ", ".join(f"{node}.{k} {v}" for node, values in sets.items()
                     for k, v in values.items()) or "defaults"


__all__ = ["DEFAULT_VARIANTS", "describe", "main", "parse_variant", "variant_params"]


if __name__ == "__main__":
    raise SystemExit(main())
