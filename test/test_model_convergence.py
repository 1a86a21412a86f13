"""The fixed-step integrator against scipy's Radau (rtol=1e-10, atol=1e-12), all nine paper runs.

Same ZOH valve voltage and road, same controller: only the integration inside
each tick differs. Slow (minutes): the two cores share the nine runs.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import pytest

from pneumatic_suspension_ros.model import run_closed_loop
from pneumatic_suspension_ros.model.paper import CASES, CONFIGS, PAPER_METRICS, paper_suite_config
from pneumatic_suspension_ros.model.reference import run_reference

RUNS = [(case, c) for case in CASES for c in CONFIGS]


def _both(run: tuple[str, str]) -> tuple[dict, dict]:
    cfg = paper_suite_config(*run)
    return run_closed_loop(cfg, record=False).metrics, run_reference(cfg)


@pytest.fixture(scope="module")
def results() -> dict:
    # the longest runs first, so the two workers finish together
    order = sorted(RUNS, key=lambda r: (r[1] != "integrated", -paper_suite_config(*r).run.duration))
    with ProcessPoolExecutor(max_workers=2) as pool:
        return dict(zip(order, pool.map(_both, order)))


@pytest.mark.slow
@pytest.mark.timeout(1200)
@pytest.mark.parametrize("run", RUNS, ids=lambda r: f"{r[0]}-{r[1]}")
def test_rk4_agrees_with_radau_within_half_a_percent(results: dict, run: tuple[str, str]) -> None:
    ours, reference = results[run]
    for metric in PAPER_METRICS:
        assert ours[metric] == pytest.approx(reference[metric], rel=5e-3), metric
