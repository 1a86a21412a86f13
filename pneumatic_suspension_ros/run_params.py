"""The exact parameters file of one run (what scripts/run_suite.sh records and runs).

run_suite.sh used to hand every node the config file plus `-p` overrides
(mode, duration, subscriber counts, ...), so no file held what actually ran.
This helper merges the two once: it reads the params file, applies the run
settings and node parameters run_suite chooses, validates the result through
the same loader the core uses and writes `<run folder>/params.yaml`. The nodes
get that file and nothing else, and

    pneumatic-suspension simulate --params <run>/params.yaml

is the offline prediction of that run. ROS-free (the core's loader only).

    python -m pneumatic_suspension_ros.run_params --params FILE --out RUN/params.yaml \\
        [--mode M] [--configuration C] [--duration S] [--set node.key=value ...]

stdout: `needs_actuator_state=0|1` (whether the controller's law reads
actuator_state, so the caller can make the plant wait for that reader).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from .model.config_io import (
    ALL_NODES,
    NODE_PARAMETERS,
    load_yaml,
    split_sections,
    suite_config_from_mapping,
    suite_config_to_mapping,
)
from .model.laws import LAWS
from .model.params import ParameterError, SuiteConfig

#: the run settings (`/**`) run_suite may override
RUN_OVERRIDES = ("mode", "configuration", "duration")


def parse_setting(text: str) -> tuple[str, str, Any]:
    """'node.key=value' -> (node, key, YAML-parsed value); why YAML: the
    value must keep its type (int, float, bool, string) as a params file would."""
    target, sep, raw = text.partition("=")
    node, dot, key = target.partition(".")
    if not sep or not dot or not node or not key:
        raise ParameterError(f"--set {text!r}: expected node.key=value")
    try:
        value = yaml.safe_load(raw) if raw else ""
    except yaml.YAMLError as exc:
        raise ParameterError(f"--set {text!r}: value is not valid YAML: {exc}") from None
    return node, key, value


def effective_parameters(data: Mapping[str, Any], *, run: Mapping[str, Any] | None = None,
                         node_settings: Sequence[tuple[str, str, Any]] = (),
                         source: str = "params") -> tuple[SuiteConfig, dict[str, Any]]:
    """(validated config, ros__parameters mapping) of a params mapping with overrides.

    The run settings replace the `/**` ones; the actuation delay is resolved
    (-1 -> the mode's d) so the file says which d ran. Node-level parameters
    of the source file are kept, then `node_settings` replace them.
    """
    cfg = suite_config_from_mapping(data, source)
    run_values = {k: v for k, v in (run or {}).items() if v is not None}
    unknown = set(run_values) - set(RUN_OVERRIDES)
    if unknown:
        raise ParameterError(f"{source}: run overrides {sorted(unknown)} are not "
                             f"one of {', '.join(RUN_OVERRIDES)}")
    try:
        new_run = cfg.run.replace(**run_values)
        new_run = new_run.replace(actuation_delay_ticks=float(new_run.delay_ticks))
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None
    cfg = cfg.replace(run=new_run)
    out = suite_config_to_mapping(cfg)
    for node, params in split_sections(data, source).items():
        kept = {k: v for k, v in params.items()
                if k in NODE_PARAMETERS.get(node, set()) | NODE_PARAMETERS[ALL_NODES]
                and k not in out.get(node, {}).get("ros__parameters", {})}
        if kept:
            out.setdefault(node, {"ros__parameters": {}})["ros__parameters"].update(kept)
    for node, key, value in node_settings:
        out.setdefault(node, {"ros__parameters": {}})["ros__parameters"][key] = value
    # validate what will be written: unknown node or key, a run or model value
    # in the wrong section, a bad value -> a clear error naming it
    return suite_config_from_mapping(out, f"{source} (with overrides)"), out


class _Dumper(yaml.SafeDumper):
    """Floats as the core writes them: always a double for the ROS parser."""


def _represent_float(dumper: yaml.SafeDumper, value: float) -> yaml.ScalarNode:
    if math.isinf(value) or math.isnan(value):
        text = ".nan" if math.isnan(value) else (".inf" if value > 0 else "-.inf")
    else:
        text = repr(value)
        if "." not in text and "e" not in text:
            text += ".0"
    return dumper.represent_scalar("tag:yaml.org,2002:float", text)


_Dumper.add_representer(float, _represent_float)


def dump_parameters(mapping: Mapping[str, Any], header: str = "") -> str:
    """The ros__parameters text of `mapping`, a `# ` comment header first."""
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return comment + yaml.dump(dict(mapping), Dumper=_Dumper, sort_keys=False)


def write_run_params(params: str | Path, out: str | Path, *, run: Mapping[str, Any] | None = None,
                     node_settings: Sequence[tuple[str, str, Any]] = ()) -> SuiteConfig:
    """Write the effective parameters of a run to `out`; checked by loading it back."""
    cfg, mapping = effective_parameters(load_yaml(params), run=run, node_settings=node_settings,
                                        source=str(params))
    header = (f"Effective parameters of this run: {params} with run_suite's overrides.\n"
              "Offline prediction: pneumatic-suspension simulate --params this_file")
    Path(out).write_text(dump_parameters(mapping, header))
    again = suite_config_from_mapping(load_yaml(out), str(out))
    if again != cfg:
        raise ParameterError(f"{out}: does not load back to the configuration written")
    return cfg


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pneumatic_suspension_ros.run_params",
                                description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--params", required=True, help="the params file the run starts from")
    p.add_argument("--out", required=True, help="where to write the effective params.yaml")
    p.add_argument("--mode", choices=("lockstep", "realtime"))
    p.add_argument("--configuration")
    p.add_argument("--duration", type=float)
    p.add_argument("--set", action="append", default=[], metavar="NODE.KEY=VALUE",
                   help="a node parameter (repeatable)")
    args = p.parse_args(argv)
    try:
        settings = [parse_setting(s) for s in args.set]
        cfg = write_run_params(args.params, args.out, node_settings=settings, run={
            "mode": args.mode, "configuration": args.configuration, "duration": args.duration})
    except ParameterError as exc:
        print(f"run_params: error: {' '.join(str(exc).split())}", file=sys.stderr)  # one line
        return 2
    law = LAWS[cfg.controller.law]
    needs = int(cfg.run.configuration == "integrated" and law.needs_actuator_state)
    print(f"needs_actuator_state={needs}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
