"""loop.inputs: the plant's input guards, held values and counters, without DDS."""

from __future__ import annotations

import math

import pytest

from pneumatic_suspension_ros.loop.handshake import Handshake
from pneumatic_suspension_ros.loop.inputs import PlantInputs
from pneumatic_suspension_ros.model.safety import Verdict


def inputs(active: bool = True, lockstep: bool = True, delay: int = 0) -> PlantInputs:
    return PlantInputs(Handshake(100, delay, active), lockstep, max_abs_valve_voltage=10.0,
                       max_abs_road_height=0.5)


def test_a_refused_road_height_is_replaced_by_the_last_good_one() -> None:
    p = inputs()
    assert p.offer_road(0, 0.1, 0).accepted
    assert p.offer_road(1, math.nan, 0) is Verdict.NON_FINITE
    assert p.offer_road(2, 3.0, 0) is Verdict.OUT_OF_RANGE
    assert [p.road.pop(k) for k in range(3)] == [0.1, 0.1, 0.1]
    assert p.road_gate.rejected == 2 and p.new_refusals() == 2 and p.new_refusals() == 0


def test_a_refused_voltage_answers_its_sample_with_the_voltage_applied_before() -> None:
    p = inputs()
    p.offer_valve(0, 2.0, 0)
    assert p.answers.take(0).voltage == 2.0
    assert p.offer_valve(1, math.inf, 0) is Verdict.NON_FINITE
    assert p.answers.has(1)                       # lockstep does not stall on it
    assert p.answers.take(1).voltage == 2.0
    assert p.stats.rejected_voltages == 1 and p.valve_gate.rejected == 1


def test_passive_ignores_voltages_and_counts_them() -> None:
    p = inputs(active=False)
    assert p.offer_valve(0, 1.0, 0) is None
    assert p.stats.ignored_voltages == 1 and not p.answers.has(0)


def test_lockstep_counts_an_answer_to_a_stepped_sample_as_rejected_realtime_does_not() -> None:
    for lockstep, rejected in ((True, 1), (False, 0)):
        p = inputs(lockstep=lockstep)
        p.offer_valve(1, 1.0, 0)
        p.answers.take(1)
        p.offer_valve(0, 1.0, 0)                  # older than the one applied
        assert p.stats.answers_stale == 1
        assert p.stats.rejected_voltages == rejected


def test_latency_is_measured_for_accepted_first_answers_only() -> None:
    p = inputs()
    p.published(0, 1_000_000)
    p.published(1, 2_000_000)
    p.offer_valve(0, 1.0, 1_300_000)
    p.offer_valve(1, math.nan, 2_100_000)         # refused: not a latency
    assert len(p.latency) == 1 and math.isclose(p.latency.last, 3e-4)


def test_diagnostic_values_and_summary() -> None:
    p = inputs(lockstep=False, delay=1)
    v = p.values(now_ns=5_000_000)
    assert v["valve_age_ms"] == -1.0 and v["delay_ticks"] == 1
    p.offer_valve(0, 1.0, 1_000_000)
    v = p.values(now_ns=5_000_000)
    assert v["valve_age_ms"] == 4.0 and v["late_answers"] == 0 and v["valve_accepted"] == 1
    assert "valve_age_ms" not in inputs(lockstep=True).values(0)
    doc = p.summary("integrated", "realtime", 101, 0.001, 0.2).as_dict()
    assert doc["samples_expected"] == 101 and doc["delay_ticks"] == 1
    assert doc["valve_refused"] == 0 and doc["latency_samples"] == 0


def test_realtime_road_drops_samples_whose_ticks_are_gone() -> None:
    p = inputs(lockstep=False)
    road = p.road
    for k in (0, 1, 2, 4):
        road.offer(k, 0.1 * k)
    assert road.take(0) == 0.0
    assert road.take(3) == pytest.approx(0.0) and p.stats.road_held == 1  # 3 missing: held
    assert road.take(4) == pytest.approx(0.4)   # 1 and 2, never taken, are dropped
    road.offer(3, 9.9)                          # too late for its tick: not kept
    road.offer(5, 0.5)
    assert not road.has(1) and not road.has(2) and not road.has(3) and road.has(5)
    assert road.take(5) == pytest.approx(0.5)


def test_refusals_are_logged_at_most_once_a_second_per_input() -> None:
    p = inputs()
    p.offer_valve(0, 2.0, 0)
    p.answers.take(0)
    v = p.offer_valve(1, math.nan, 0)
    assert p.refusal_message("valve", 1, math.nan, v, 0) == (
        "refused valve sample 1: nan (non finite); holding 2 (1 refused so far)")
    v = p.offer_valve(2, 50.0, 500_000_000)
    assert p.refusal_message("valve", 2, 50.0, v, 500_000_000) is None  # within the second
    r = p.offer_road(3, 7.0, 600_000_000)
    assert p.refusal_message("road", 3, 7.0, r, 600_000_000) == (  # another input: its own
        "refused road sample 3: 7.0 (out of range); holding 0 (1 refused so far)")
    assert p.refusal_message("valve", 2, 50.0, v, 1_000_000_000).startswith(
        "refused valve sample 2: 50.0 (out of range)")
    ok = p.offer_valve(4, 1.0, 0)
    assert p.refusal_message("valve", 4, 1.0, ok, 5_000_000_000) is None  # accepted


def test_health_warns_on_late_ticks_and_on_new_refusals_only() -> None:
    p = inputs()
    assert p.health("running") == (False, "running")
    p.offer_road(0, math.inf, 0)
    assert p.health("running") == (True, "running; 1 input sample(s) refused, last good held")
    assert p.health("running") == (False, "running")  # reported: back to OK
    p.stats.late_ticks = 1
    assert p.health("running") == (True, "running")   # a realtime run that fell behind stays WARN
