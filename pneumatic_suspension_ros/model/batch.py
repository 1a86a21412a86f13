"""Several offline runs at once: worker processes, the longest run started first.

A batch such as `reproduce`'s nine paper runs is dominated by its longest runs
(20 s of I-Pn on the sine road costs ~50 times the 1 s step road), so the jobs
are handed out longest first; the short ones then fill the other worker while
the long one finishes. Each run is the plain `run_closed_loop`, so a batch
gives exactly the floats of the same runs one after another.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from typing import TypeVar

from .params import ParameterError, SuiteConfig
from .plant import DEFAULT_SUBSTEPS
from .simulate import SimulationResult, run_closed_loop

K = TypeVar("K", bound=Hashable)


def run_cost(cfg: SuiteConfig) -> float:
    """Relative wall time of `run_closed_loop(cfg)`: ticks x (RK4 sub-steps + the
    rest of the tick, which costs about one sub-step); good enough to order jobs."""
    substeps = int(cfg.run.substeps) or DEFAULT_SUBSTEPS[cfg.configuration]
    return float(cfg.n_steps * (substeps + 1))


def _run_one(job: tuple[Hashable, SuiteConfig, tuple[str, ...] | None]
             ) -> tuple[Hashable, SimulationResult]:
    key, cfg, keep = job
    result = run_closed_loop(cfg, record=keep is None or bool(keep))
    if keep is not None:   # send back only what the caller uses
        result.series = {name: result.series[name] for name in keep if name in result.series}
    return key, result


def run_batch(runs: Mapping[K, SuiteConfig], *, workers: int = 2,
              keep: Sequence[str] | None = None,
              done: Callable[[K], None] | None = None) -> dict[K, SimulationResult]:
    """`run_closed_loop` of every config in `runs`, on `workers` processes.

    The result is keyed and ordered like `runs` whatever order the runs finish
    in; `done(key)` is called as each finishes. `keep` names the series to
    return (None: all, empty: record none). workers=1 runs in this process.
    """
    if not (isinstance(workers, int) and workers >= 1):
        raise ParameterError(f"workers: {workers!r} must be an integer of at least 1")
    names = None if keep is None else tuple(keep)
    jobs = sorted(((key, cfg, names) for key, cfg in runs.items()),
                  key=lambda job: run_cost(job[1]), reverse=True)
    finished: dict[K, SimulationResult] = {}
    if workers == 1 or len(jobs) <= 1:
        for job in jobs:
            key, result = _run_one(job)
            finished[key] = result
            if done is not None:
                done(key)
    else:
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
            futures = [pool.submit(_run_one, job) for job in jobs]   # queued in this order
            try:
                for future in as_completed(futures):
                    key, result = future.result()
                    finished[key] = result
                    if done is not None:
                        done(key)
            except BaseException:   # a diverged run, Ctrl-C: do not start the rest
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    return {key: finished[key] for key in runs}


def run_limit_ladders(ladders: Sequence[Sequence[tuple[K, SuiteConfig]]], *, workers: int = 2,
                      keep: Sequence[str] | None = None,
                      done: Callable[[K], None] | None = None,
                      reused: Callable[[K, K], None] | None = None
                      ) -> dict[K, SimulationResult]:
    """`run_batch` of ladders: each the same run under wider and wider valve limits.

    Why: a run on which the limit never acted (no output clipped, no integrator
    held: SimulationResult.limited_ticks == 0) is, float for float, the run under
    any wider limit, so that rung is not run again; `reused(key, source)` says
    so. Rungs must be ordered by widening limit; each round runs the lowest rung
    not yet settled of every ladder, in parallel.
    """
    finished: dict[K, SimulationResult] = {}
    pending = [list(rungs) for rungs in ladders if rungs]
    while pending:
        got = run_batch({rungs[0][0]: rungs[0][1] for rungs in pending}, workers=workers,
                        keep=keep, done=done)
        finished.update(got)
        climbing = []
        for rungs in pending:
            source, rest = rungs[0][0], rungs[1:]
            if got[source].limited_ticks:
                if rest:
                    climbing.append(rest)
                continue
            for key, cfg in rest:
                finished[key] = replace(got[source], config=cfg)
                if reused is not None:
                    reused(key, source)
        pending = climbing
    return {key: finished[key] for rungs in ladders for key, _ in rungs}
