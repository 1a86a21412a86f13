"""run_suite.sh's launch part: ``python -m pneumatic_suspension_ros.launch CMD ...``.

  sets  --configuration C --mode M --record 0|1 [--record-all] --needs-actuator 0|1
        --prio N [--wake auto|on|off] [--engage autostart|auto|manual] --run-dir D --label L
        [--controller python|ecu]
      print the node parameters the graph decides (``node.key=value``, one a line),
      for ``run_params --set``
  suite (the same options) --case-name NAME [--exe-dir DIR]
      run the simulated loop on <run-dir>/params.yaml; exit 0 / 1 / 130
  rig   --run-dir D --needs-actuator 0|1 --record 0|1 --run-seconds S [--duration S]
        [--rig-ns NS] [--no-adapter] [--adapter-params F] [--rebase]
        [--start-timeout S] [--idle-timeout S] [--prio N] [--wake W] [--engage E]
        [--exe-dir DIR] [--controller python|ecu]
      run the loop on a rig (docs/HIL.md); exit 0 / 1 / 130

--engage: autostart = every managed node configures and activates itself; auto = this
launcher configures each (controller, road, plant, rig adapter) through its lifecycle
services as it starts, checks it inactive, then activates plant (or rig adapter),
controller, road, and deactivates the controller first at the end; manual = the same, but
the controller is left inactive (valve 0 V) for an operator:
`pneumatic-suspension lifecycle pi_controller activate`.

Without --exe-dir nodes start with ``ros2 run``. Node logs: <run-dir>/<node>.log.
--controller: which implementation runs as pi_controller (python, the default, or
ecu: the native rcl node ecu_controller, docs/ECU.md); suite and rig write it to
<run-dir>/controller.json. A missing ecu_controller (no C compiler at setup) exits 2
with setup's one-line reason.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from ..model.config_io import load_suite_config
from .graph import (
    CONFIGURATIONS,
    CONTROLLER_EXES,
    CONTROLLERS,
    ENGAGE_SETTINGS,
    MODES,
    Graph,
    RigOptions,
    rig_graph,
    suite_graph,
)
from .run import LifecycleDriver, launch


def _flag(text: str) -> bool:
    if text not in ("0", "1"):
        raise argparse.ArgumentTypeError(f"expected 0 or 1, not {text!r}")
    return text == "1"


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not value >= 0.0:
        raise argparse.ArgumentTypeError(f"seconds must be >= 0, not {text!r}")
    return value


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m pneumatic_suspension_ros.launch",
                                description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    for name in ("sets", "suite"):
        s = sub.add_parser(name)
        s.add_argument("--configuration", required=True, choices=CONFIGURATIONS)
        s.add_argument("--mode", required=True, choices=MODES)
        s.add_argument("--record", required=True, type=_flag)
        s.add_argument("--record-all", action="store_true",
                       help="record every per-tick topic, not only the loop's and the state")
        s.add_argument("--needs-actuator", required=True, type=_flag)
        s.add_argument("--prio", type=int, default=0)
        s.add_argument("--wake", default="auto",
                       help="plant's and pi_controller's cpu_wake_latency (auto, on, off)")
        s.add_argument("--engage", default="autostart", choices=ENGAGE_SETTINGS,
                       help="how the managed nodes are engaged (default autostart)")
        s.add_argument("--run-dir", required=True, type=Path)
        s.add_argument("--label", required=True)
        s.add_argument("--case-name", default="")
        s.add_argument("--exe-dir", type=Path)
        s.add_argument("--controller", choices=CONTROLLERS, default="python")
    r = sub.add_parser("rig")
    r.add_argument("--run-dir", required=True, type=Path)
    r.add_argument("--needs-actuator", required=True, type=_flag)
    r.add_argument("--record", required=True, type=_flag)
    r.add_argument("--run-seconds", required=True, type=_seconds)
    r.add_argument("--duration")
    r.add_argument("--rig-ns", default="/rig")
    r.add_argument("--no-adapter", action="store_true")
    r.add_argument("--adapter-params", type=Path)
    r.add_argument("--rebase", action="store_true")
    r.add_argument("--start-timeout", type=_seconds, default=60.0)
    r.add_argument("--idle-timeout", type=_seconds, default=5.0)
    r.add_argument("--prio", type=int, default=0)
    r.add_argument("--wake", default="auto",
                   help="pi_controller's cpu_wake_latency (auto, on, off)")
    r.add_argument("--engage", default="autostart", choices=ENGAGE_SETTINGS,
                   help="how the managed nodes are engaged (default autostart)")
    r.add_argument("--exe-dir", type=Path)
    r.add_argument("--controller", choices=CONTROLLERS, default="python")
    return p


def missing_controller(controller: str, exe_dir: Path | None) -> str | None:
    """Why ``controller``'s executable cannot run from ``exe_dir`` (None: it can, or
    ``ros2 run`` will say). Without a C compiler at setup, the build left its reason
    beside the executables (ecu_controller.missing): the same line as make setup's."""
    exe = CONTROLLER_EXES[controller]
    if exe_dir is None or (exe_dir / exe).is_file():
        return None
    note = exe_dir / f"{exe}.missing"
    if note.is_file():
        return note.read_text().strip()
    return f"{exe} is not installed in {exe_dir} (make setup builds it)"


def record_controller(run_dir: Path, controller: str, exe_dir: Path | None) -> None:
    """<run-dir>/controller.json: which controller ran (the run folder says so)."""
    exe = CONTROLLER_EXES[controller]
    doc = {"controller": controller, "executable": exe,
           "path": str(exe_dir / exe) if exe_dir is not None else f"ros2 run ... {exe}"}
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "controller.json").write_text(json.dumps(doc, indent=2) + "\n")


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    params = args.run_dir / "params.yaml"
    try:
        if args.cmd == "rig":
            graph = rig_graph(
                params=params, run_dir=args.run_dir, needs_actuator=args.needs_actuator,
                record=args.record, duration=args.duration, run_seconds=args.run_seconds,
                prio=args.prio, wake=args.wake, engage=args.engage, rig=RigOptions(
                    ns=args.rig_ns, adapter=not args.no_adapter,
                    adapter_params=args.adapter_params, rebase=args.rebase,
                    start_timeout=args.start_timeout, idle_timeout=args.idle_timeout),
                controller=args.controller)
        else:
            graph = suite_graph(configuration=args.configuration, mode=args.mode,
                                record=args.record, needs_actuator=args.needs_actuator,
                                params=params, run_dir=args.run_dir, label=args.label,
                                case_name=args.case_name, prio=args.prio,
                                record_all=args.record_all, wake=args.wake,
                                controller=args.controller, engage=args.engage)
    except ValueError as exc:
        print(f"launch: error: {exc}", file=sys.stderr)
        return 2
    if args.cmd == "sets":
        print("\n".join(graph.sets()))
        return 0
    why = missing_controller(args.controller, args.exe_dir)
    if why is not None:
        print(f"launch: error: --controller {args.controller}: {why}", file=sys.stderr)
        return 2
    record_controller(args.run_dir, args.controller, args.exe_dir)
    duration = args.run_seconds if args.cmd == "rig" else \
        load_suite_config(params).run.duration
    driver = _lifecycle(graph)
    try:
        return launch(graph, args.run_dir, args.exe_dir, lifecycle=driver,
                      status_duration=duration)
    finally:
        if driver is not None:
            driver.close()


def _lifecycle(graph: Graph) -> LifecycleDriver | None:
    """The lifecycle client, for a graph with managed nodes only (it brings rclpy in)."""
    if not graph.managed:
        return None
    from ..nodes.lifecycle_client import LaunchLifecycle

    return LaunchLifecycle()


if __name__ == "__main__":
    sys.exit(main())
