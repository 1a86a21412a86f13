"""loop.scheduler and loop.ports.wait_until against a fake clock: deadlines, lag, overruns."""

from __future__ import annotations

import pytest

from loop_fakes import MS, US, FakeIO
from pneumatic_suspension_ros.loop.ports import WaitOutcome, wait_until
from pneumatic_suspension_ros.loop.scheduler import TickScheduler, wait_for_tick
from pneumatic_suspension_ros.loop.stats import PlantStats


def test_deadlines_come_from_the_start_time_and_dt_not_from_the_last_tick() -> None:
    sched = TickScheduler(MS, start_ns=5 * MS, window_ns=800 * US, stats=PlantStats())
    assert [sched.deadline(k) for k in (0, 1, 1000)] == [5 * MS, 6 * MS, 1005 * MS]
    assert sched.answer_deadline(3) == 8 * MS + 800 * US
    sched.begin(0, 9 * MS)     # 4 ms late: the next deadlines do not move
    assert sched.deadline(1) == 6 * MS


def test_lag_late_ticks_and_overruns_are_counted_exactly() -> None:
    st = PlantStats()
    sched = TickScheduler(MS, 0, 0, st)
    # lags in us of ticks 0..7: on time, a fall behind of 2.5 ms caught up over 3 ticks,
    # on time, then a second fall behind of exactly one tick
    lags = [0, 100, 2500, 1500, 500, 0, 1000, 0]
    for k, lag in enumerate(lags):
        assert sched.begin(k, k * MS + lag * US) == lag * US
    assert st.late_ticks == 3          # lag >= dt: 2500, 1500, 1000
    assert st.overruns == 2            # two falls behind
    assert st.max_lag_ns == 2500 * US and st.max_lag_sample == 2
    assert st.lag_ticks == 8 and st.sum_lag_ns == sum(lags) * US
    assert st.mean_lag_ms == pytest.approx(sum(lags) / 8 * 1e-3)
    assert st.last_lag_ns == 0


def test_bad_dt_and_window_are_refused_naming_the_value() -> None:
    with pytest.raises(ValueError, match="dt_ns: 0"):
        TickScheduler(0, 0, 0, PlantStats())
    with pytest.raises(ValueError, match="window_ns: -1"):
        TickScheduler(MS, 0, -1, PlantStats())


def test_wait_until_ready_first_costs_no_spin() -> None:
    io = FakeIO(t_ns=7)
    assert wait_until(lambda: True, 0, io.now_ns, io.spin) == (WaitOutcome.READY, 7)
    assert io.spins == 0


def test_wait_until_times_out_exactly_at_the_deadline() -> None:
    io = FakeIO()
    outcome, now = wait_until(lambda: False, 3 * MS, io.now_ns, io.spin)
    assert (outcome, now) == (WaitOutcome.TIMEOUT, 3 * MS)
    assert io.spins == 1  # one spin for the whole remaining time


def test_wait_until_wakes_on_an_arrival() -> None:
    io = FakeIO()
    got: list[int] = []
    io.at(1200 * US, lambda: got.append(1))
    outcome, now = wait_until(lambda: bool(got), 5 * MS, io.now_ns, io.spin)
    assert (outcome, now) == (WaitOutcome.READY, 1200 * US)


def test_wait_until_looks_at_the_stop_flag_every_slice() -> None:
    io = FakeIO(stop_at_ns=250 * MS)
    outcome, now = wait_until(lambda: False, 10_000 * MS, io.now_ns, io.spin, io.stopped,
                              slice_s=0.1)
    assert (outcome, now) == (WaitOutcome.STOPPED, 300 * MS)
    assert io.spins == 3


def test_wait_for_tick_without_a_spin_is_one_wait_to_the_deadline() -> None:
    io = FakeIO()
    assert wait_for_tick(3 * MS, 0, io.now_ns, io.spin) == (WaitOutcome.TIMEOUT, 3 * MS)
    assert io.spins == 1


def test_wait_for_tick_sleeps_to_the_spin_then_reads_the_clock_to_the_deadline() -> None:
    io = FakeIO(read_cost_ns=1 * US)
    got: list[int] = []
    io.at(1 * MS, lambda: got.append(io.t_ns))     # arrives while asleep: dispatched
    io.at(2900 * US, lambda: got.append(io.t_ns))  # arrives during the spin: left for later
    outcome, now = wait_for_tick(3 * MS, 200 * US, io.now_ns, io.spin)
    assert outcome is WaitOutcome.TIMEOUT and now == 3 * MS
    assert got == [1 * MS]
    assert io.spins == 2          # to the arrival, then to the spin's start (2.8 ms)
    assert io.reads >= 200        # then the clock alone, 1 us a reading, for 200 us


def test_wait_for_tick_past_its_deadline_returns_at_once() -> None:
    io = FakeIO(t_ns=5 * MS, read_cost_ns=1 * US)
    outcome, now = wait_for_tick(3 * MS, 200 * US, io.now_ns, io.spin)
    assert (outcome, io.spins, io.reads) == (WaitOutcome.TIMEOUT, 0, 1)
    assert now == 5 * MS + 1 * US


def test_wait_for_tick_stopped_while_asleep_does_not_spin() -> None:
    io = FakeIO(stop_at_ns=0)
    assert wait_for_tick(3 * MS, 200 * US, io.now_ns, io.spin, io.stopped) == (
        WaitOutcome.STOPPED, 0)
    assert io.spins == 0 and io.reads == 1
