"""run_batch: runs on worker processes give exactly the runs one after another;
run_limit_ladders: a rung the valve limit never acted on stands for the wider ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumatic_suspension_ros.model import (
    ControllerParams,
    ParameterError,
    PlantDivergedError,
    SuiteConfig,
    run_closed_loop,
)
from pneumatic_suspension_ros.model.batch import run_batch, run_cost, run_limit_ladders
from pneumatic_suspension_ros.model.designs import (
    PAPER_PI,
    RIDE_HEIGHT_PI_D1,
    RIG_D1,
    ROBUST_PI_D1,
)
from pneumatic_suspension_ros.model.laws import make_law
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


# -- valve-limit ladders -----------------------------------------------------------------
def _limited(cfg: SuiteConfig, limit: float) -> SuiteConfig:
    return cfg.replace(controller=cfg.controller.replace(u_min=-limit, u_max=limit))


def _ladder(law: ControllerParams, name: str) -> list[tuple[str, SuiteConfig]]:
    cfg = paper_suite_config("step", "integrated")
    cfg = cfg.replace(run=cfg.run.replace(actuation_delay_ticks=1), controller=law)
    return [(f"{name} {limit:g}", _limited(cfg, limit)) for limit in (10.0, 30.0, math.inf)]


@pytest.mark.parametrize(("law", "name"), [(ROBUST_PI_D1, "pi"), (RIG_D1, "skyhook"),
                                           (RIDE_HEIGHT_PI_D1, "ride height")])
def test_a_rung_the_limit_never_acted_on_is_every_wider_rung(law, name) -> None:
    """What reproduce's law rows rest on, per law: the wider runs are the same floats."""
    ladder = _ladder(law, name)
    seen: list[tuple[str, str]] = []
    got = run_limit_ladders([ladder], workers=1, reused=lambda k, s: seen.append((k, s)))
    assert list(got) == [key for key, _ in ladder]
    assert got[ladder[0][0]].limited_ticks == 0
    assert seen == [(ladder[1][0], ladder[0][0]), (ladder[2][0], ladder[0][0])]
    for key, cfg in ladder:
        alone = run_closed_loop(cfg, record=False)
        assert alone.limited_ticks == 0
        assert got[key].metrics == alone.metrics and got[key].config == cfg


def test_a_rung_the_limit_acted_on_is_run_again_wider() -> None:
    law = PAPER_PI.replace(kp=PAPER_PI.kp * 3.0)   # the step saturates +-10 V, not +-30 V
    ladder = _ladder(law, "hot pi")
    alone = {key: run_closed_loop(cfg, record=False) for key, cfg in ladder}
    assert alone[ladder[0][0]].limited_ticks > 0 and alone[ladder[1][0]].limited_ticks == 0
    assert alone[ladder[0][0]].metrics != alone[ladder[1][0]].metrics
    seen: list[tuple[str, str]] = []
    ran: list[str] = []
    got = run_limit_ladders([ladder], workers=2, done=ran.append,
                            reused=lambda k, s: seen.append((k, s)))
    assert ran == [ladder[0][0], ladder[1][0]] and seen == [(ladder[2][0], ladder[1][0])]
    assert {key: r.metrics for key, r in got.items()} == {k: r.metrics for k, r in alone.items()}


def test_an_integrator_held_inside_the_limit_counts_as_the_limit_acting() -> None:
    """The skyhook's anti-windup may undo a step and land inside the limit: still limited."""
    law = make_law(RIG_D1, 1e-3)
    assert not law._may_integrate(11.0, 1.0)   # pushing out past +10 V: held
    assert law._clamp(9.0) == 9.0 and not law.saturated and law.limited
    assert law._clamp(9.0) == 9.0 and not law.limited   # the next update starts clean
    assert law._may_integrate(11.0, -1.0)      # pulling back in: integrates
    assert law._clamp(11.0) == 10.0 and law.saturated and law.limited
