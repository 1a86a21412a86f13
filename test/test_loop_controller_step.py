"""loop.controller_step: what the controller does with a sample and a wake-up (fake clock).

The full back-to-back scripts against the C library are test_ecu_law's; these
are the rules one by one, without a compiler.
"""

from __future__ import annotations

import math

from pneumatic_suspension_ros.loop.controller_step import ControllerStep, StepCounts
from pneumatic_suspension_ros.loop.watchdog import Action
from pneumatic_suspension_ros.model.laws import SensorReading, make_law
from pneumatic_suspension_ros.model.params import ControllerParams
from pneumatic_suspension_ros.model.safety import Verdict

MS = 1_000_000
PI = ControllerParams(law="pi", kp=0.5, Ti=0.2)


def step(params: ControllerParams = PI, judged: bool = True,
         counts: StepCounts | None = None) -> ControllerStep:
    return ControllerStep(make_law(params, 1e-3), MS, max_abs_accel=500.0, stale_ns=10 * MS,
                          repeat_ns=100 * MS, judged=judged, counts=counts)


def test_a_good_sample_is_answered_by_the_law_with_its_own_stamp() -> None:
    core, ref = step(), make_law(PI, 1e-3)
    out = core.offer(7 * MS, 1.0, None, 7 * MS)
    assert (out.answer, out.stamp_ns, out.verdict, out.resumed, out.zero) == \
        (True, 7 * MS, Verdict.RESUMED, True, False)  # the first ever: from a reset law
    assert out.u == ref.update(SensorReading(1.0))
    assert core.counts == StepCounts(answered=1)


def test_duplicate_and_older_stamps_get_no_answer() -> None:
    core = step()
    core.offer(5 * MS, 1.0, None, 5 * MS)
    assert not core.offer(5 * MS, 1.0, None, 6 * MS).answer
    out = core.offer(4 * MS, 1.0, None, 6 * MS)
    assert (out.answer, out.verdict) == (False, Verdict.OUT_OF_ORDER)
    assert core.counts.answered == 1


def test_a_bad_value_gets_the_held_output_and_a_due_trip_first() -> None:
    core = step()
    u = core.offer(MS, 2.0, None, MS).u
    out = core.offer(2 * MS, math.nan, None, 2 * MS)
    assert (out.answer, out.u, out.verdict, out.zero) == (True, u, Verdict.NON_FINITE, False)
    out = core.offer(3 * MS, math.inf, None, 12 * MS)  # 11 ms after the last good one
    assert (out.zero, out.action, out.u) == (True, Action.TRIP, 0.0)  # tripped: law reset
    assert out.zero_stamp_ns == 3 * MS + 11 * MS  # the newest stamp + the ticks since
    assert core.failsafe and core.counts.held == 2 and core.counts.failsafe_zeros == 1
    out = core.offer(4 * MS, 1.0, None, 13 * MS)
    assert out.resumed and out.recovered and not core.failsafe


def test_poll_repeats_the_zero_while_stale() -> None:
    core = step()
    core.offer(0, 1.0, None, 0)
    assert not core.poll(10 * MS).zero
    assert core.poll(10 * MS + 1).action is Action.TRIP
    assert not core.poll(50 * MS).zero
    out = core.poll(110 * MS + 1)
    assert (out.zero, out.action, out.answer) == (True, Action.REPEAT, False)
    assert core.next_deadline_ns() == 210 * MS + 1


def test_not_driving_judges_and_feeds_but_leaves_the_law_alone() -> None:
    core = step(ControllerParams(law="skyhook"))
    actuator = (0.01, 0.1, 50.0)
    for k in range(1, 20):
        out = core.offer(k * MS, 0.3 * k, actuator, k * MS, drives=False)
        assert out.answer and out.u == 0.0
    fresh = make_law(ControllerParams(law="skyhook"), 1e-3)
    assert vars(core.law) == vars(fresh)  # no bias estimate, no integral: never ran
    assert core.input_age_ns(19 * MS) == 0 and core.counts.answered == 19
    assert core.offer(30 * MS + 1, 1.0, None, 30 * MS + 1, drives=False).zero  # still judged


def test_a_law_that_fails_is_reported_not_answered() -> None:
    core = step()
    core.offer(MS, 1.0, None, MS)
    core.law.update = lambda reading: math.nan  # type: ignore[method-assign]
    out = core.offer(2 * MS, 1.0, None, 2 * MS)
    assert not out.answer and isinstance(out.fault, ArithmeticError)
    assert core.counts.answered == 1


def test_counts_can_outlive_a_configuration() -> None:
    counts = StepCounts()
    step(counts=counts).offer(MS, 1.0, None, MS)
    step(counts=counts).offer(MS, 1.0, None, MS)
    assert counts.answered == 2


def test_not_judged_never_goes_stale() -> None:
    core = step(judged=False)
    core.offer(MS, 1.0, None, MS)
    assert not core.poll(10**12).zero and core.next_deadline_ns() is None
    assert core.offer(2 * MS, 1.0, None, 10**12).answer
