"""The fixed-step RK4 (plant.DEFAULT_SUBSTEPS) against scipy's Radau: within 0.5 %.

Same ZOH valve voltage and road, same controller: only the integration inside
each tick differs (model/reference.py).

Default run: every configuration on every road type, over a prefix that
holds the road's features (test_prefixes_cover_the_roads_features checks
them): the whole 1 s step case (the step at 0.5 s and its response), the
first 2 s of the random road (19 jumps up and down), one full period of the
sine (crest and trough: the air spring's compression and extension). The
reference runs at rtol=1e-6 there, not 1e-10: its metrics differ from
rtol=1e-10 by less than 5e-8 relative (measured: at most 1.8e-8; the
`slow` test below checks it), five orders below the 0.5 % tolerance, at a
quarter of Radau's CPU time (the nine prefixes, measured together under
load: 17.5 s at rtol=1e-6, 35.9 s at 1e-8 with at most 1.6e-9, 74.5 s at
1e-10). This fixture was the default run's slowest setup.

`make test-slow` (marker `slow`) adds the paper's nine full-length runs at
rtol=1e-10, the set the sub-step counts were chosen on (minutes).

Each reference result is cached in pytest's cache (.pytest_cache), keyed by
the configuration, the tolerances, the scipy/numpy versions and the source
of the model modules the reference runs on: a second run is instant, any
change to the model recomputes.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import scipy

from pneumatic_suspension_ros.model import run_closed_loop
from pneumatic_suspension_ros.model.config_io import suite_config_to_mapping
from pneumatic_suspension_ros.model.paper import (
    CASES,
    CONFIGS,
    PAPER_METRICS,
    paper_suite_config,
)
from pneumatic_suspension_ros.model.params import SuiteConfig
from pneumatic_suspension_ros.model.road import make_road
from pneumatic_suspension_ros.model.reference import run_reference

RUNS = [(case, c) for case in CASES for c in CONFIGS]
TOLERANCE = 5e-3  # RK4 vs Radau, relative, every paper metric

#: (rtol, atol) of the default run's reference, and of the full paper runs
FAST = (1e-6, 1e-8)
TIGHT = (1e-10, 1e-12)

MODEL_DIR = Path(__file__).resolve().parent.parent / "pneumatic_suspension_ros" / "model"
#: what run_reference computes with: a change to any of them invalidates the cache
MODEL_SOURCES = ("reference.py", "plant.py", "air_spring.py", "controller.py", "metrics.py",
                 "params.py", "road.py", "simulate.py")


def prefix_duration(case: str) -> float:
    """The stretch of each road compared in the default run (see the module docstring)."""
    road = paper_suite_config(case, "passive").road
    if case == "sine":
        return math.ceil(2e3 * math.pi / road.frequency) / 1e3  # one period, whole ms
    return {"random": 2.0, "step": 1.0}[case]


def prefix_config(case: str, configuration: str) -> SuiteConfig:
    cfg = paper_suite_config(case, configuration)
    return cfg.replace(run=cfg.run.replace(duration=min(cfg.run.duration, prefix_duration(case))))


def reference_key(cfg: SuiteConfig, tol: tuple[float, float]) -> str:
    h = hashlib.sha256()
    h.update(json.dumps([suite_config_to_mapping(cfg), tol, scipy.__version__, np.__version__],
                        sort_keys=True).encode())
    for name in MODEL_SOURCES:
        h.update((MODEL_DIR / name).read_bytes())
    return f"pneumatic_suspension_ros/radau/{h.hexdigest()}"


def cached_references(cache: pytest.Cache | None,
                      jobs: list[tuple[SuiteConfig, tuple[float, float]]]) -> list[dict]:
    """run_reference for each (cfg, tolerances), from the cache or both cores."""
    keys = [reference_key(cfg, tol) for cfg, tol in jobs]
    found = [cache.get(key, None) if cache is not None else None for key in keys]
    missing = [i for i, value in enumerate(found) if value is None]
    # the longest runs first, so the workers finish together
    missing.sort(key=lambda i: -jobs[i][0].n_steps * (3 if jobs[i][0].configuration.value
                                                      == "integrated" else 1))
    if missing:
        workers = min(len(missing), os.cpu_count() or 1)
        # spawned, not forked: earlier tests of the session may have left DDS threads
        # in this process, and a fork copies their locks in whatever state they are
        with ProcessPoolExecutor(max_workers=workers,
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            results = pool.map(run_reference, [jobs[i][0] for i in missing],
                               [jobs[i][1][0] for i in missing], [jobs[i][1][1] for i in missing])
            for i, value in zip(missing, results):
                found[i] = value
                if cache is not None:
                    cache.set(keys[i], value)
    return found


def _cache(request: pytest.FixtureRequest) -> pytest.Cache | None:
    return getattr(request.config, "cache", None)  # None under -p no:cacheprovider


def compare(make: Callable[[str, str], SuiteConfig], tol: tuple[float, float],
            cache: pytest.Cache | None) -> dict:
    configs = {run: make(*run) for run in RUNS}
    refs = cached_references(cache, [(configs[run], tol) for run in RUNS])
    return {run: (run_closed_loop(configs[run], record=False).metrics, ref)
            for run, ref in zip(RUNS, refs)}


def assert_agrees(ours: dict[str, float], reference: dict[str, float]) -> None:
    for metric in PAPER_METRICS:
        assert ours[metric] == pytest.approx(reference[metric], rel=TOLERANCE), \
            (metric, ours[metric], reference[metric])


@pytest.fixture(scope="module")
def prefix_results(request: pytest.FixtureRequest) -> dict:
    return compare(prefix_config, FAST, _cache(request))


def test_prefixes_cover_the_roads_features() -> None:
    for case in CASES:
        cfg = prefix_config(case, "passive")
        road = make_road(cfg.road, cfg.run.dt, cfg.run.duration)
        h = np.array([road.height_at(k) for k in range(cfg.n_steps + 1)])
        amplitude = cfg.road.amplitude
        if case == "sine":  # crest and trough, back to zero
            assert h.max() == pytest.approx(amplitude, rel=1e-5)
            assert h.min() == pytest.approx(-amplitude, rel=1e-5)
            assert abs(h[-1]) < 2e-3 * amplitude
        elif case == "random":
            jumps = np.diff(h)[np.diff(h) != 0.0]
            assert (jumps > 0).sum() >= 5 and (jumps < 0).sum() >= 5, jumps
            assert np.abs(h).max() > 0.9 * amplitude
        else:  # the step, then at least as long again of its response
            k_step = int(np.argmax(h > 0.0))
            assert h[-1] == amplitude and 0 < k_step <= cfg.n_steps // 2


@pytest.mark.timeout(600)
@pytest.mark.parametrize("run", RUNS, ids=lambda r: f"{r[0]}-{r[1]}")
def test_rk4_agrees_with_radau_on_every_configuration_and_road(prefix_results: dict,
                                                               run: tuple[str, str]) -> None:
    assert_agrees(*prefix_results[run])


@pytest.fixture(scope="module")
def full_results(request: pytest.FixtureRequest) -> dict:
    return compare(paper_suite_config, TIGHT, _cache(request))


@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("run", RUNS, ids=lambda r: f"{r[0]}-{r[1]}")
def test_rk4_agrees_with_radau_on_the_full_paper_runs(full_results: dict,
                                                      run: tuple[str, str]) -> None:
    assert_agrees(*full_results[run])


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_the_default_runs_reference_tolerance_is_tight_enough(request: pytest.FixtureRequest,
                                                               prefix_results: dict) -> None:
    tight = dict(zip(RUNS, cached_references(_cache(request),
                                             [(prefix_config(*run), TIGHT) for run in RUNS])))
    for run in RUNS:
        fast = prefix_results[run][1]
        for metric in PAPER_METRICS:
            assert fast[metric] == pytest.approx(tight[run][metric], rel=5e-8), (run, metric)
