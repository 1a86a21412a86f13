"""loop.stats: the typed record keeps every key plant_stats.json and /diagnostics had."""

from __future__ import annotations

import json
import math

import pytest

from pneumatic_suspension_ros.loop.stats import PlantStats, RunSummary

#: the keys consumers read (run_suite.sh, benchmarks/, node tests) before the record
JSON_KEYS = {
    "configuration", "mode", "samples", "samples_expected", "sim_time_s", "wall_time_s",
    "real_time_factor", "tick_rate_hz", "overruns", "late_ticks", "max_lag_ms",
    "max_lag_sample", "mean_lag_ms", "drift_ms", "road_held", "rejected_voltages",
    "ignored_voltages", "late_answers", "latency_samples", "latency_max_ms", "valve_refused",
    "road_refused", "latency_p50_ms", "latency_p99_ms", "latency_p999_ms",
}
#: the old `counts` dict, reported on /diagnostics
DIAGNOSTIC_KEYS = {"overruns", "late_ticks", "rejected_voltages", "ignored_voltages",
                   "road_held", "max_lag_sample", "late_answers", "max_lag_ms", "mean_lag_ms"}


def summary(stats: PlantStats, wall: float = 2.0, samples: int = 1001,
            latency_samples: int = 1000) -> RunSummary:
    return RunSummary("integrated", "realtime", 1, samples, 1001, 0.001, wall, stats,
                      latency_samples, 0.004, 0.0004, 0.002, 0.003, 2, 1)


def test_counters_keep_the_old_diagnostic_keys_in_ms() -> None:
    st = PlantStats(max_lag_ns=2_500_000, sum_lag_ns=3_000_000, lag_ticks=4)
    c = st.counters()
    assert DIAGNOSTIC_KEYS <= set(c)
    assert c["max_lag_ms"] == 2.5 and c["mean_lag_ms"] == 0.75
    assert not {"max_lag_ns", "sum_lag_ns", "drift_ns"} & set(c)  # raw ns stay inside


def test_the_json_document_keeps_every_key_and_its_meaning() -> None:
    st = PlantStats(overruns=3, late_answers=7, drift_ns=80_000)
    doc = summary(st).as_dict()
    assert JSON_KEYS <= set(doc)
    assert doc["sim_time_s"] == pytest.approx(1.0)
    assert doc["real_time_factor"] == pytest.approx(0.5)
    assert doc["tick_rate_hz"] == pytest.approx(500.0)
    assert doc["drift_ms"] == pytest.approx(0.08)
    assert doc["latency_p50_ms"] == pytest.approx(0.4)
    assert doc["latency_max_ms"] == pytest.approx(4.0)
    assert (doc["overruns"], doc["late_answers"], doc["delay_ticks"]) == (3, 7, 1)
    assert (doc["valve_refused"], doc["road_refused"]) == (2, 1)
    json.dumps(doc, allow_nan=True)  # plain JSON values only


def test_no_wall_time_and_no_latency_read_as_nan_not_a_crash() -> None:
    doc = summary(PlantStats(), wall=math.nan, samples=0, latency_samples=0).as_dict()
    assert math.isnan(doc["real_time_factor"]) and math.isnan(doc["tick_rate_hz"])
    assert math.isnan(doc["latency_max_ms"]) and math.isnan(doc["drift_ms"])
    assert doc["sim_time_s"] == 0.0 and doc["mean_lag_ms"] == 0.0
    assert math.isnan(summary(PlantStats(), wall=0.0).as_dict()["real_time_factor"])


def test_summary_line_names_the_counters() -> None:
    line = summary(PlantStats(overruns=3, answers_missing=2)).summary_line()
    assert line.startswith("summary: 1001/1001 samples")
    assert "delay d=1" in line and "overruns 3" in line and "(missing 2)" in line


def test_the_loop_span_is_on_the_steady_clock_and_nan_when_the_loop_never_ran() -> None:
    ran = RunSummary("integrated", "lockstep", 0, 1001, 1001, 0.001, 2.0, PlantStats(), 1000,
                     0.004, 0.0004, 0.002, 0.003, 0, 0,
                     (1_500_000_000, 3_500_000_000)).as_dict()
    assert (ran["loop_start_monotonic_s"], ran["loop_end_monotonic_s"]) == (1.5, 3.5)
    never = summary(PlantStats()).as_dict()
    assert math.isnan(never["loop_start_monotonic_s"])
    assert math.isnan(never["loop_end_monotonic_s"])
