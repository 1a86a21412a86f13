"""The offline runner: reproduce the paper's tables, simulate, tune, refuse bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pneumatic_suspension_ros.cli import main
from pneumatic_suspension_ros.model import run_closed_loop
from pneumatic_suspension_ros.model.batch import run_batch
from pneumatic_suspension_ros.model.config_io import load_suite_config
from pneumatic_suspension_ros.model.paper import DEFAULT_KP, paper_runs, paper_suite_config


# `reproduced`: one reproduce per session, shared with test_readme (conftest.py)


def test_reproduce_puts_at_least_20_of_24_pa_pn_cells_within_10_percent(reproduced: Path) -> None:
    data = json.loads((reproduced / "reproduce.json").read_text())
    cells = [v for run, row in data["cells"].items() if not run.endswith("integrated")
             for v in row.values()]
    assert len(cells) == 24
    within = sum(abs(c["ratio"] - 1.0) <= 0.10 for c in cells)
    assert within == data["pa_pn_within_10pct"] and within >= 20
    # every I-Pn cell is reported too, beside the paper's value
    ipn = [v for run, row in data["cells"].items() if run.endswith("integrated") for v in row.values()]
    assert len(ipn) == 12 and all(c["paper"] > 0 and c["ours"] > 0 for c in ipn)
    text = (reproduced / "reproduce.md").read_text()
    assert "Table 3" in text and "Table 4" in text and "I-Pn paper" in text


def test_reproduce_draws_each_case_and_quantity(reproduced: Path) -> None:
    for case in ("sine", "random", "step"):
        for q in ("sprung_displacement", "sprung_accel", "air_spring_pressure"):
            png = reproduced / f"{case}_{q}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_reproduce_reports_the_paper_runs_time_apart(reproduced: Path) -> None:
    """The figure the speed target is set on (the 9 paper runs) is kept apart from the law rows."""
    timing = json.loads((reproduced / "reproduce.json").read_text())["timing"]
    assert timing["workers"] == 2
    assert 0 < timing["paper_runs_wall_s"] and 0 < timing["paper_runs_cpu_s"]
    assert 0 < timing["law_rows_wall_s"]


def test_the_paper_runs_on_two_workers_equal_them_one_by_one(reproduced: Path) -> None:
    """reproduce's pool of 2 gives exactly the serial floats, for all nine paper runs.

    The pooled floats are the session's reproduce run's (its JSON: a float's repr
    reads back exactly), not a second pooled batch.
    """
    runs = paper_runs()
    data = json.loads((reproduced / "reproduce.json").read_text())
    assert data["timing"]["workers"] == 2
    pooled = data["metrics"]
    serial = run_batch(runs, workers=1, keep=())
    assert list(serial) == list(runs)
    assert list(pooled) == [f"{case}/{c}" for case, c in runs]
    for key in runs:
        assert pooled[f"{key[0]}/{key[1]}"] == serial[key].metrics, key


def test_simulate_writes_series_and_metrics_equal_to_the_core(tmp_path: Path) -> None:
    assert main(["simulate", "--case", "3", "--config", "integrated", "--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "integrated_step_metrics.json").read_text())
    expected = run_closed_loop(paper_suite_config("step", "integrated"), record=False).metrics
    assert metrics == pytest.approx(expected, rel=1e-12)
    data = np.genfromtxt(tmp_path / "integrated_step.csv", delimiter=",", names=True)
    assert len(data) == 1001 and data["t"][-1] == pytest.approx(1.0)
    assert np.max(np.abs(data["sprung_accel"])) == pytest.approx(expected["sprung_accel_max"], rel=1e-8)


def test_simulate_from_a_config_file_with_npz(tmp_path: Path) -> None:
    config = Path(__file__).resolve().parent.parent / "config" / "case1_sine_passive.yaml"
    assert main(["simulate", "--params", str(config), "--duration", "2", "--format", "npz",
                 "--out", str(tmp_path)]) == 0
    series = np.load(tmp_path / "passive_sine.npz")
    assert len(series["t"]) == 2001


def test_bad_config_file_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant:\n  ros__parameters:\n    vehicle: {m1: -5.0}\n")
    assert main(["simulate", "--params", str(bad), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "vehicle.m1: -5.0 is outside (0, 100000] kg" in err
    assert not list(tmp_path.glob("*.csv"))


def test_bad_case_is_a_clear_error(capsys: pytest.CaptureFixture) -> None:
    assert main(["simulate", "--case", "7"]) == 2
    assert "case: '7' is not one of" in capsys.readouterr().err


def test_tune_writes_a_config_with_the_chosen_gains(tuned) -> None:
    """The paper PI misses the delay margin, so tune writes the robust PI it found.

    `tuned`: the session's one `tune --write --json` (conftest.py), shared with test_readme.
    """
    from pneumatic_suspension_ros.model.tuning import loop_margins

    printed = tuned.printed
    assert "critical gain" in printed and "| configured | pi: kp 0.7665" in printed
    assert "the configured law misses the margins, so the robust PI" in printed
    cfg = load_suite_config(tuned.config)
    report = json.loads(tuned.report.read_text())
    assert report["chosen"]["extra_ticks_stable"] == 0
    assert cfg.controller.kp == pytest.approx(report["robust_pi"]["kp"])
    assert cfg.controller.kp < DEFAULT_KP
    assert report["ziegler_nichols"]["k_th"] == pytest.approx(1.703, rel=2e-3)
    written = loop_margins(cfg)
    assert written.gain_margin >= 2.0 and written.extra_ticks_stable >= 1