"""The plant's run statistics as one typed record.

Why a record: the scheduler, the answer store and the road input each bump
their own fields of the same object, and plant_stats.json, the summary log
line and /diagnostics all read it, so a counter has one name and one type.
The JSON keys are the ones consumers read (scripts/run_suite.sh,
benchmarks/, the node tests); new counters only add keys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


@dataclass
class PlantStats:
    """Live counters of one plant run (totals: they only grow)."""

    # realtime ticks (loop.scheduler)
    overruns: int = 0            # times the loop fell a whole tick behind
    late_ticks: int = 0          # ticks started a whole dt or more after their deadline
    max_lag_sample: int = 0      # the tick of the worst lag
    max_lag_ns: int = 0
    sum_lag_ns: int = 0
    lag_ticks: int = 0
    last_lag_ns: int = 0
    drift_ns: int | None = None  # wall - sim time at the final sample (a finished realtime run)
    # inputs
    road_held: int = 0           # realtime ticks without their road sample (last one held)
    rejected_voltages: int = 0   # refused by the input gate, or (lockstep) for a stepped sample
    ignored_voltages: int = 0    # passive/pneumatic: no valve to drive
    intruder_voltages: int = 0   # from a publisher other than the commander (loop.commander)
    # answers (loop.answers)
    late_answers: int = 0        # ticks whose answer had not come by their deadline
    answers_on_time: int = 0     # ticks that applied the answer to their own sample k - d
    answers_late: int = 0        # answers that came after their tick had held
    answers_missing: int = 0     # answers a tick needed that never came
    answers_duplicate: int = 0   # a second answer to the same sample (the first is kept)
    answers_out_of_order: int = 0  # an answer to an older sample than one already in
    answers_stale: int = 0       # came after a newer answer was applied: never applied
    answers_superseded: int = 0  # in time for no tick: a newer one was applied first
    max_answer_burst: int = 0    # most answers taken in between two ticks

    @property
    def max_lag_ms(self) -> float:
        return self.max_lag_ns * 1e-6

    @property
    def mean_lag_ms(self) -> float:
        return self.sum_lag_ns / self.lag_ticks * 1e-6 if self.lag_ticks else 0.0

    @property
    def drift_ms(self) -> float:
        return math.nan if self.drift_ns is None else self.drift_ns * 1e-6

    def counters(self) -> dict[str, int | float]:
        """The /diagnostics values: every counter, lags in ms (the old `counts` keys + new)."""
        out: dict[str, int | float] = {
            f.name: getattr(self, f.name) for f in fields(self)
            if f.name not in _RAW_NS}
        out["max_lag_ms"] = self.max_lag_ms
        out["mean_lag_ms"] = self.mean_lag_ms
        return out


_RAW_NS = {"max_lag_ns", "sum_lag_ns", "lag_ticks", "last_lag_ns", "drift_ns"}


@dataclass(frozen=True)
class RunSummary:
    """What plant_stats.json holds: the counters plus the run's shape and latency."""

    configuration: str
    mode: str
    delay_ticks: int
    samples: int
    samples_expected: int
    dt: float
    wall_time_s: float
    stats: PlantStats
    latency_samples: int
    latency_max_s: float
    latency_p50_s: float
    latency_p99_s: float
    latency_p999_s: float
    valve_refused: int
    road_refused: int
    #: the loop's first and last reading of the node's steady clock (CLOCK_MONOTONIC,
    #: shared by every process of the host), so a benchmark can line other
    #: processes' figures (CPU time) up with the loop; None: the loop never ran
    loop_span_ns: tuple[int, int] | None = None

    def as_dict(self) -> dict[str, float | int | str]:
        sim = max(self.samples - 1, 0) * self.dt
        wall = self.wall_time_s
        timed = bool(wall) and wall > 0  # NaN and 0 alike: no rate
        st = self.stats
        out: dict[str, float | int | str] = {
            "configuration": self.configuration,
            "mode": self.mode,
            "delay_ticks": self.delay_ticks,
            "samples": self.samples,
            "samples_expected": self.samples_expected,
            "sim_time_s": sim,
            "wall_time_s": wall,
            "real_time_factor": sim / wall if timed else math.nan,
            "tick_rate_hz": max(self.samples - 1, 0) / wall if timed else math.nan,
            "drift_ms": st.drift_ms,
        }
        out.update(st.counters())
        out.update({
            "latency_samples": self.latency_samples,
            "latency_max_ms": self.latency_max_s * 1e3 if self.latency_samples else math.nan,
            "valve_refused": self.valve_refused,
            "road_refused": self.road_refused,
            "latency_p50_ms": self.latency_p50_s * 1e3,
            "latency_p99_ms": self.latency_p99_s * 1e3,
            "latency_p999_ms": self.latency_p999_s * 1e3,
        })
        start, end = self.loop_span_ns if self.loop_span_ns else (math.nan, math.nan)
        out["loop_start_monotonic_s"] = start * 1e-9
        out["loop_end_monotonic_s"] = end * 1e-9
        return out

    def summary_line(self) -> str:
        """The plant's last log line."""
        return (
            "summary: {samples}/{samples_expected} samples, sim {sim_time_s:.3f} s in "
            "wall {wall_time_s:.3f} s (RTF {real_time_factor:.3f}, {tick_rate_hz:.1f} ticks/s), "
            "delay d={delay_ticks}, overruns {overruns}, late ticks {late_ticks}, "
            "late answers {late_answers} (missing {answers_missing}), "
            "lag mean/max {mean_lag_ms:.3f}/{max_lag_ms:.3f} ms, "
            "drift {drift_ms:.3f} ms, road held {road_held}, rejected voltages "
            "{rejected_voltages}, sample->valve latency p50/p99/p99.9 "
            "{latency_p50_ms:.3f}/{latency_p99_ms:.3f}/{latency_p999_ms:.3f} ms"
        ).format(**self.as_dict())
