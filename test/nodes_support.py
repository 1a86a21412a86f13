"""Helpers of the node-suite tests (test_nodes_*.py); not a test module.

`run_suite(...)` runs the graph run_suite.sh runs without a recorder
(pneumatic_suspension_ros.launch.graph.suite_graph: rms_metrics,
pi_controller, road_profile, plant, each its own process group, via
conftest's `spawn`), waits for the plant and the metrics node to finish,
stops the rest with SIGINT and returns the metrics JSON, the plant's timing
statistics and every exit code.
"""

from __future__ import annotations

import dataclasses
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from pneumatic_suspension_ros.launch.graph import EndRule, suite_graph
from pneumatic_suspension_ros.launch.run import run_graph
from pneumatic_suspension_ros.model.config_io import load_suite_config, save_suite_config
from pneumatic_suspension_ros.model.laws import LAWS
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


def _param_args(params: dict[str, object], extra: list[str]) -> list[str]:
    """-p key:=value for the graph's parameters the test's own -p words do not set."""
    given = {extra[i + 1].split(":=", 1)[0] for i, w in enumerate(extra[:-1]) if w == "-p"}
    words = []
    for key, value in params.items():
        if key not in given:
            words += ["-p", f"{key}:={str(value).lower() if isinstance(value, bool) else value}"]
    return words + extra


def run_suite(spawn, install_exe, tmp_path: Path, cfg: SuiteConfig, label: str,
              timeout: float = 90.0, extra: dict[str, list[str]] | None = None,
              controller: str = "python") -> SuiteRun:
    """run_suite.sh's graph for ``cfg`` (no recorder); ``extra``: more args per node;
    ``controller``: the implementation that runs as pi_controller (python or ecu).

    The plant gets ``timeout`` s to finish (then the test fails), rms_metrics 20 s more.
    """
    params = write_params(cfg, tmp_path / f"{label}.yaml")
    needs = cfg.run.configuration == "integrated" and LAWS[cfg.controller.law].needs_actuator_state
    graph = suite_graph(configuration=cfg.run.configuration, mode=cfg.run.mode, record=False,
                        needs_actuator=needs, params=params, run_dir=tmp_path, label=label,
                        prio=0, controller=controller)
    plant_end = dataclasses.replace(graph.ends[0], timeout=timeout, overdue_fails=True)
    graph = dataclasses.replace(graph, ends=(plant_end, EndRule("rms_metrics", 20.0),
                                             *graph.ends[2:]))
    summary = tmp_path / f"{label}_metrics.json"
    stats = tmp_path / f"{label}_stats.json"
    node_params = {name: dict(p) for name, p in graph.node_params.items()}
    node_params["rms_metrics"]["summary_path"] = str(summary)
    node_params["plant"]["stats_path"] = str(stats)
    args = {name: _param_args(node_params.get(name, {}), list((extra or {}).get(name, [])))
            for name in graph.names()}
    err = io.StringIO()
    result = run_graph(graph, spawn, lambda exe: [str(install_exe(exe))], extra_args=args,
                       err=err, prefix="", log_prefix=f"{label}-")
    logs = {node: (tmp_path / f"{label}-{node}.log").read_text(errors="replace")
            for node in graph.names()}
    doc = json.loads(summary.read_text()) if summary.exists() else {}
    st = json.loads(stats.read_text()) if stats.exists() else {}
    run = SuiteRun(doc, st, result.codes, logs)
    if result.overdue:
        pytest.fail(f"{result.overdue} did not finish within {timeout} s:\n{describe(run)}",
                    pytrace=False)
    return run


def assert_answered_or_held(st: dict) -> None:
    """A finished realtime plant's stats: every tick that needed an answer applied it or
    held the last one and counted that (loop.answers), what a run delivers on any machine,
    however loaded; how many in time is the machine's speed."""
    assert st["samples"] == st["samples_expected"], st
    ticks = st["samples"] - 1  # the final sample is not stepped
    needed = ticks - st["delay_ticks"] if st["configuration"] == "integrated" else 0
    assert st["answers_on_time"] + st["late_answers"] == needed, st
    # a held tick's answer came late, never, or was overtaken by a newer one
    assert st["answers_late"] + st["answers_missing"] <= st["late_answers"], st
    assert st["latency_samples"] >= st["answers_on_time"], st  # each one on time was timed


def describe(run: SuiteRun) -> str:
    """The logs' tails, for an assertion message."""
    return "\n".join(f"--- {n} (exit {run.codes.get(n)})\n{log[-1500:]}"
                     for n, log in run.logs.items())
