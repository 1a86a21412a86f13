"""bag_recorder's drain schedule (bag/pacing.py), on a fake clock."""

from __future__ import annotations

import pytest

from pneumatic_suspension_ros.bag.pacing import DrainPacer

MS = 1_000_000


class FakeClock:
    def __init__(self) -> None:
        self.now = 0

    def __call__(self) -> int:
        return self.now


def test_rests_a_period_after_each_drain_then_looks_for_the_trigger():
    clock = FakeClock()
    pacer = DrainPacer(0.005, clock=clock)
    assert pacer.rest() == pytest.approx(0.005)  # a period after the start
    clock.now = 2 * MS
    assert pacer.rest() == pytest.approx(0.003)
    clock.now = 7 * MS  # late: look at once
    assert pacer.rest() == 0.0
    clock.now = 8 * MS  # the trigger came, the drain ended
    pacer.drained()
    assert pacer.rest() == pytest.approx(0.005)
    clock.now = 12 * MS
    assert pacer.rest() == pytest.approx(0.001)
    assert pacer.period == pytest.approx(0.005)  # the longest wait for a trigger


def test_the_executor_is_serviced_once_per_service_period():
    clock = FakeClock()
    pacer = DrainPacer(0.005, service_period=0.02, clock=clock)
    assert pacer.service_due()  # at the start
    assert not pacer.service_due()
    clock.now = 19 * MS
    assert not pacer.service_due()
    clock.now = 20 * MS
    assert pacer.service_due()
    clock.now = 45 * MS  # overdue: once, then a full period from now
    assert pacer.service_due()
    assert not pacer.service_due()
    clock.now = 64 * MS
    assert not pacer.service_due()
    clock.now = 65 * MS
    assert pacer.service_due()


@pytest.mark.parametrize("period, service", [(0.0, 0.02), (-1.0, 0.02), (0.005, 0.0),
                                             (float("nan"), 0.02)])
def test_a_period_that_is_not_positive_is_refused(period, service):
    with pytest.raises(ValueError, match="must be > 0 s"):
        DrainPacer(period, service_period=service)
