"""Helpers of the node-suite tests (test_nodes_*.py); not a test module.

`run_suite(...)` starts road_profile, plant, pi_controller and rms_metrics as
separate installed executables (each its own process group, via conftest's
`spawn`), waits for the plant and the metrics node to finish, stops the rest
with SIGINT and returns the metrics JSON, the plant's timing statistics and
every exit code.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pneumatic_suspension_ros.model.config_io import load_suite_config, save_suite_config
from pneumatic_suspension_ros.model.params import SuiteConfig

REPO_ROOT = Path(__file__).resolve().parent.parent
CONFIG_DIR = REPO_ROOT / "config"
NODES = ("road_profile", "plant", "pi_controller", "rms_metrics")


def paper_config(name: str, **run_changes: Any) -> SuiteConfig:
    """config/<name>.yaml with run settings (duration, mode, ...) replaced."""
    cfg = load_suite_config(CONFIG_DIR / f"{name}.yaml")
    return cfg.replace(run=cfg.run.replace(**run_changes)) if run_changes else cfg


def write_params(cfg: SuiteConfig, path: Path) -> Path:
    save_suite_config(cfg, path, "test parameters")
    return path


@dataclass
class SuiteRun:
    metrics: dict[str, Any]
    stats: dict[str, Any]
    codes: dict[str, int]
    logs: dict[str, str]


def run_suite(spawn, install_exe, tmp_path: Path, cfg: SuiteConfig, label: str,
              timeout: float = 90.0, extra: dict[str, list[str]] | None = None) -> SuiteRun:
    params = write_params(cfg, tmp_path / f"{label}.yaml")
    summary = tmp_path / f"{label}_metrics.json"
    stats = tmp_path / f"{label}_stats.json"
    args = {
        "rms_metrics": ["-p", f"summary_path:={summary}", "-p", f"label:={label}"],
        "plant": ["-p", f"stats_path:={stats}"],
    }
    for node, more in (extra or {}).items():
        args[node] = args.get(node, []) + more
    procs = {}
    for node in ("rms_metrics", "pi_controller", "road_profile", "plant"):
        procs[node] = spawn([install_exe(node), "--ros-args", "--params-file", str(params),
                             *args.get(node, [])], name=f"{label}-{node}")
    codes = {"plant": procs["plant"].wait(timeout)}
    try:  # it exits by itself after the final sample
        codes["rms_metrics"] = procs["rms_metrics"].wait(20.0 if codes["plant"] == 0 else 1.0)
    except subprocess.TimeoutExpired:
        codes["rms_metrics"] = spawn.stop(procs["rms_metrics"])
    for node in ("pi_controller", "road_profile"):
        codes[node] = spawn.stop(procs[node])
    logs = {node: spawn.output(p) for node, p in procs.items()}
    doc = json.loads(summary.read_text()) if summary.exists() else {}
    st = json.loads(stats.read_text()) if stats.exists() else {}
    return SuiteRun(doc, st, codes, logs)


def describe(run: SuiteRun) -> str:
    """The logs' tails, for an assertion message."""
    return "\n".join(f"--- {n} (exit {run.codes.get(n)})\n{log[-1500:]}"
                     for n, log in run.logs.items())
