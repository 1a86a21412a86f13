"""loop.pairing: which actuator_state reading answers sprung_accel sample k (no DDS).

exact (lockstep) waits for the reading of the same stamp, in whichever order
the two arrive; newest (realtime) answers every sample on arrival with the
newest reading not newer than it and within the age bound, else None.
"""

from __future__ import annotations

import pytest

from pneumatic_suspension_ros.loop.pairing import BUFFER, ActuatorPairing

MS = 1_000_000


def test_exact_pairs_by_stamp_whichever_comes_first():
    p = ActuatorPairing(True, MS)
    assert p.sample(0, "a0") == []               # waits for reading 0
    assert p.reading(0, "r0") == [(0, "a0", "r0")]
    assert p.reading(MS, "r1") == []             # reading first this time
    assert p.reading(2 * MS, "r2") == []
    assert p.sample(MS, "a1") == [(MS, "a1", "r1")]
    assert p.sample(2 * MS, "a2") == [(2 * MS, "a2", "r2")]
    assert p.unpaired == {"sprung_accel": 0, "actuator_state": 0}
    assert p.age_counts == [3, 0, 0, 0] and p.waiting == 0


def test_exact_drops_what_can_no_longer_find_a_partner():
    p = ActuatorPairing(True, MS)
    assert p.sample(0, "a0") == []
    assert p.reading(MS, "r1") == []             # reading 0 was lost: sample 0 never pairs
    assert p.unpaired == {"sprung_accel": 1, "actuator_state": 0}
    assert p.reading(2 * MS, "r2") == []
    assert p.sample(2 * MS, "a2") == [(2 * MS, "a2", "r2")]  # sample 1 was lost
    assert p.waiting == 1                        # reading 1, dropped at the next sample:
    assert p.sample(3 * MS, "a3") == []
    assert p.unpaired == {"sprung_accel": 1, "actuator_state": 1}
    assert p.reading(3 * MS, "r3") == [(3 * MS, "a3", "r3")]
    assert p.waiting == 0 and p.age_counts == [2, 0, 0, 0]


def test_exact_buffer_is_bounded_when_one_topic_stops():
    p = ActuatorPairing(True, MS)
    for k in range(BUFFER + 5):
        assert p.sample(k * MS, k) == []
    assert p.unpaired["sprung_accel"] == 5 and p.waiting == BUFFER


def test_newest_answers_on_arrival_with_the_newest_reading_not_newer():
    p = ActuatorPairing(False, MS, max_age_ticks=3)
    assert p.sample(0, "a0") == [(0, "a0", None)]        # no reading yet
    assert p.reading(0, "r0") == []
    assert p.reading(MS, "r1") == []
    assert p.sample(MS, "a1") == [(MS, "a1", "r1")]      # same stamp
    assert p.sample(2 * MS, "a2") == [(2 * MS, "a2", "r1")]  # reading 2 not there yet
    assert p.reading(3 * MS, "r3") == []                 # ahead of sprung_accel: kept
    assert p.reading(2 * MS, "r2") == []                 # late, older than r3: never used
    assert p.sample(3 * MS, "a3") == [(3 * MS, "a3", "r3")]
    assert p.sample(6 * MS, "a6") == [(6 * MS, "a6", "r3")]  # 3 ticks old: the bound
    assert p.sample(7 * MS, "a7") == [(7 * MS, "a7", None)]  # 4 ticks: too old
    assert p.unpaired == {"sprung_accel": 2, "actuator_state": 0}
    assert p.age_counts == [2, 1, 0, 1]                  # last bin: 3 ticks or more


def test_newest_keeps_readings_ahead_of_a_lagging_sprung_accel():
    p = ActuatorPairing(False, MS, max_age_ticks=0)
    for k in range(5):
        p.reading(k * MS, f"r{k}")
    assert [p.sample(k * MS, k)[0][2] for k in range(5)] == [f"r{k}" for k in range(5)]
    assert p.age_counts == [5, 0, 0, 0] and p.waiting == 1


def test_newest_repeated_stamp_takes_the_last_value():
    p = ActuatorPairing(False, MS)
    p.reading(MS, "first")
    p.reading(MS, "again")
    assert p.sample(MS, "a") == [(MS, "a", "again")]


def test_newest_buffer_is_bounded_when_sprung_accel_stops():
    p = ActuatorPairing(False, MS)
    for k in range(BUFFER + 3):
        p.reading(k * MS, k)
    assert p.unpaired["actuator_state"] == 3 and p.waiting == BUFFER


@pytest.mark.parametrize("dt_ns, age", [(0, 1), (-5, 1), (MS, -1), (MS, 1.5), (MS, True)])
def test_bad_arguments_are_refused(dt_ns, age):
    with pytest.raises(ValueError, match="ActuatorPairing"):
        ActuatorPairing(False, dt_ns, age)
