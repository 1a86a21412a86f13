"""loop.answers: answers keyed by sample; late, missing, duplicated, out of order, burst.

Each test scripts the arrivals between ticks and asserts what every tick
applies and the exact counters (CONTRACT.md's rules: tick k applies the
answer to sample k - d if in, else holds; an older answer is never applied
after a newer one).
"""

from __future__ import annotations

import math

import pytest

from pneumatic_suspension_ros.loop.answers import AnswerStore, Arrival, LatencyTracker
from pneumatic_suspension_ros.loop.stats import PlantStats
from pneumatic_suspension_ros.model.health import LatencyHistogram


def store() -> AnswerStore:
    return AnswerStore(PlantStats(), ring=64)


def volts(i: int) -> float:
    return 0.5 + i  # answer i's voltage: tells which answer a tick applied


def test_on_time_answers_are_applied_to_their_own_tick() -> None:
    s = store()
    for j in range(5):
        assert s.offer(j, volts(j), now_ns=j) is Arrival.ACCEPTED
        d = s.take(j)
        assert (d.voltage, d.index, d.on_time) == (volts(j), j, True)
    s.finish()
    st = s.stats
    assert (st.answers_on_time, st.late_answers, st.answers_missing, st.answers_late) == (5, 0, 0, 0)
    assert st.max_answer_burst == 1


def test_nothing_answered_yet_applies_zero_volts_and_owes_the_answer() -> None:
    s = store()
    d = s.take(0)
    assert (d.voltage, d.index, d.on_time) == (0.0, None, False)
    assert s.stats.late_answers == 1
    s.finish()
    assert s.stats.answers_missing == 1


def test_late_answer_holds_then_is_applied_by_the_next_tick_when_nothing_newer() -> None:
    s = store()
    s.offer(0, volts(0), 0)
    assert s.take(0).voltage == volts(0)
    d = s.take(1)                       # answer 1 not in: hold answer 0's voltage
    assert (d.voltage, d.index, d.on_time) == (volts(0), None, False)
    s.offer(1, volts(1), 0)             # arrives after its tick: late
    d = s.take(2)                       # 2 not in: the newest older answer, 1, is applied
    assert (d.voltage, d.index, d.on_time) == (volts(1), 1, False)
    s.offer(2, volts(2), 0)
    s.offer(3, volts(3), 0)
    d = s.take(3)                       # 3 on time; the late 2 is superseded, never applied
    assert (d.voltage, d.index, d.on_time) == (volts(3), 3, True)
    s.finish()
    st = s.stats
    assert st.late_answers == 2 and st.answers_late == 2
    assert st.answers_superseded == 1 and st.answers_on_time == 2
    assert st.answers_missing == 0 and st.answers_stale == 0


def test_missing_answers_are_counted_once_at_the_end_or_when_forgotten() -> None:
    s = AnswerStore(PlantStats(), ring=4)
    s.offer(0, volts(0), 0)
    s.take(0)
    for j in range(1, 11):              # the controller died: ten ticks hold answer 0
        assert s.take(j).voltage == volts(0)
    assert s.stats.answers_missing == 6  # owed for more than `ring` samples: forgotten
    s.finish()
    assert s.stats.answers_missing == 10 and s.stats.late_answers == 10


def test_duplicate_keeps_the_first_answer() -> None:
    s = store()
    assert s.offer(0, volts(0), 0) is Arrival.ACCEPTED
    assert s.offer(0, 99.0, 0) is Arrival.DUPLICATE
    assert s.take(0).voltage == volts(0)
    assert s.offer(0, 99.0, 0) is Arrival.DUPLICATE   # and after it was applied
    assert s.stats.answers_duplicate == 2 and s.stats.answers_stale == 0


def test_out_of_order_answers_still_land_on_their_ticks() -> None:
    s = store()
    s.offer(1, volts(1), 0)
    assert s.offer(0, volts(0), 0) is Arrival.ACCEPTED
    assert s.stats.answers_out_of_order == 1
    assert s.take(0).voltage == volts(0)
    assert s.take(1).voltage == volts(1)
    assert s.stats.answers_on_time == 2 and s.stats.late_answers == 0


def test_an_older_answer_is_never_applied_after_a_newer_one() -> None:
    s = store()
    s.offer(0, volts(0), 0)
    s.take(0)
    s.take(1)                                   # 1 late: hold
    s.offer(2, volts(2), 0)
    d = s.take(2)
    assert (d.voltage, d.index) == (volts(2), 2)
    assert s.offer(1, volts(1), 0) is Arrival.STALE  # after 2 was applied: never applied
    s.offer(3, volts(3), 0)
    assert s.take(3).voltage == volts(3)
    applied = [s.take(j).voltage for j in (4,)]  # nothing in: holds 3, never 1
    assert applied == [volts(3)]
    st = s.stats
    assert st.answers_stale == 1 and st.answers_late == 1 and st.answers_out_of_order == 1
    s.finish()
    assert st.answers_missing == 1  # answer 4


def test_burst_after_a_stall_applies_each_tick_its_own_answer() -> None:
    """The controller froze, then sent five answers at once before tick 5."""
    s = store()
    s.offer(0, volts(0), 0)
    s.take(0)
    for j in (1, 2, 3, 4):
        assert s.take(j).voltage == volts(0)   # held
    for j in range(1, 7):                      # the burst: 1..6 (6 ahead of its tick)
        s.offer(j, volts(j), 0)
    d = s.take(5)
    assert (d.voltage, d.index, d.on_time) == (volts(5), 5, True)
    assert s.take(6).voltage == volts(6)
    st = s.stats
    assert st.max_answer_burst == 6
    assert st.answers_late == 4            # 1..4 came after their ticks held
    assert st.answers_superseded == 4      # ... and were never applied: 5 was
    assert st.late_answers == 4 and st.answers_on_time == 3
    s.finish()
    assert st.answers_missing == 0


def test_a_refused_answer_holds_the_voltage_applied_before_it() -> None:
    s = store()
    s.offer(0, volts(0), 0)
    s.take(0)
    s.offer(1, None, 0)          # refused by the input gate: answered, hold
    d = s.take(1)
    assert (d.voltage, d.index, d.on_time) == (volts(0), 1, True)
    s.offer(2, volts(2), 0)
    assert s.take(2).voltage == volts(2)


def test_answered_through_says_when_waiting_cannot_help() -> None:
    s = store()
    assert not s.answered_through(0)
    s.offer(2, volts(2), 0)      # a newer answer (no sent() yet: every answer counts)
    assert s.answered_through(1) and s.answered_through(2) and not s.answered_through(3)
    assert not s.has(1) and s.has(2)


def test_a_command_stamped_ahead_of_the_samples_sent_does_not_end_the_wait() -> None:
    """The controller's 0 V fail-safe during a plant stall: the answers to the samples
    the plant sends when it resumes are still coming, and are waited for."""
    s = store()
    s.sent(5)
    s.offer(5, volts(5), 0)
    s.offer(15, 0.0, 0)          # ahead: no sample past 5 was sent
    s.sent(6)
    assert not s.answered_through(6) and s.answered_through(5)
    d = s.take(5)
    assert (d.voltage, d.on_time, d.ahead) == (volts(5), True, False)
    s.offer(6, volts(6), 0)
    assert s.answered_through(6) and not s.answered_through(7)
    s.sent(15)
    assert s.answered_through(15)  # the fail-safe itself is the answer to 15 now
    assert s.take(6).voltage == volts(6)
    d = s.take(15)
    assert (d.voltage, d.index, d.on_time, d.ahead) == (0.0, 15, True, True)
    s.offer(15, volts(15), 0)    # the controller's own answer to 15: the first one kept
    assert s.stats.answers_duplicate == 1


def test_last_arrival_time_is_kept() -> None:
    s = store()
    assert s.last_arrival_ns is None
    s.offer(0, 1.0, 123)
    s.offer(0, 1.0, 456)  # a duplicate still shows the commander is alive
    s.offer(1, None, 789)  # a refused one does not
    assert s.last_arrival_ns == 456


def test_bad_ring_is_refused_with_its_value() -> None:
    with pytest.raises(ValueError, match="ring: 0"):
        AnswerStore(PlantStats(), ring=0)


def test_latency_of_first_answers_to_published_samples_only() -> None:
    hist = LatencyHistogram()
    lat = LatencyTracker(hist, ring=8)
    lat.published(3, 1_000_000)
    assert lat.answered(3, 1_400_000) == pytest.approx(4e-4)
    assert lat.answered(3, 1_500_000) is None   # a duplicate: not measured twice
    assert lat.answered(9, 2_000_000) is None   # never published (a fail-safe stamped ahead)
    lat.published(4, 0)
    lat.published(12, 5)                        # same slot, later sample: 4 is gone
    assert lat.answered(4, 10) is None
    assert len(hist) == 1 and math.isclose(hist.max, 4e-4)
