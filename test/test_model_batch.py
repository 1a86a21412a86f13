"""run_batch: runs on worker processes give exactly the runs one after another."""

from __future__ import annotations

import numpy as np
import pytest

from pneumatic_suspension_ros.model import (
    ParameterError,
    PlantDivergedError,
    SuiteConfig,
    run_closed_loop,
)
from pneumatic_suspension_ros.model.batch import run_batch, run_cost
from pneumatic_suspension_ros.model.paper import CONFIGS, paper_runs, paper_suite_config


def short_runs() -> dict[tuple[str, str], SuiteConfig]:
    runs = {("step", c): paper_suite_config("step", c) for c in CONFIGS}
    cfg = paper_suite_config("random", "integrated")
    runs[("random", "integrated")] = cfg.replace(run=cfg.run.replace(duration=1.5))
    return runs


@pytest.mark.parametrize("workers", [1, 2])
def test_batch_equals_the_runs_one_by_one_in_the_callers_order(workers: int) -> None:
    runs = short_runs()
    finished: list[tuple[str, str]] = []
    got = run_batch(runs, workers=workers, keep=("t", "sprung_accel"), done=finished.append)
    assert list(got) == list(runs) and sorted(finished) == sorted(runs)
    for key, cfg in runs.items():
        alone = run_closed_loop(cfg)
        assert got[key].metrics == alone.metrics
        assert set(got[key].series) == {"t", "sprung_accel"}
        assert np.array_equal(got[key].series["sprung_accel"], alone.series["sprung_accel"])


def test_keep_nothing_records_nothing_and_keeps_the_metrics() -> None:
    cfg = paper_suite_config("step", "pneumatic")
    got = run_batch({"a": cfg}, keep=())
    assert got["a"].series == {} and got["a"].metrics == run_closed_loop(cfg).metrics


def test_the_longest_paper_run_is_costed_highest() -> None:
    costs = {key: run_cost(cfg) for key, cfg in paper_runs().items()}
    assert max(costs, key=costs.get) == ("sine", "integrated")
    assert min(costs, key=costs.get)[0] == "step"


def test_a_diverged_run_raises_from_the_batch() -> None:
    bad = paper_suite_config("step", "integrated", kp=400.0, Ti=1e-3)
    with pytest.raises(PlantDivergedError):
        run_batch({"good": paper_suite_config("step", "passive"), "bad": bad}, workers=2)


@pytest.mark.parametrize("workers", [0, -1, 1.5])
def test_bad_worker_count_is_refused(workers: object) -> None:
    with pytest.raises(ParameterError, match=f"workers: {workers!r} must be"):
        run_batch(short_runs(), workers=workers)  # type: ignore[arg-type]
