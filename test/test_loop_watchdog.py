"""loop.watchdog: the controller's staleness decisions, on a fake clock (no ROS, no sleeps)."""

from __future__ import annotations

import pytest

from pneumatic_suspension_ros.loop.watchdog import Action, Feed, StalenessWatchdog, WatchState

MS = 1_000_000
STALE = 5 * MS
REPEAT = 100 * MS


def watchdog() -> StalenessWatchdog:
    return StalenessWatchdog(STALE, REPEAT, MS)


def test_waiting_until_the_first_reading_then_fresh() -> None:
    wd = watchdog()
    assert wd.state is WatchState.WAITING
    assert wd.poll(10**12) is Action.NONE  # nothing to protect before the first sample
    assert wd.next_deadline_ns() is None
    assert wd.feed(0, 1000 * MS) is Feed.RESUMED  # the first reading resets the law
    assert wd.state is WatchState.FRESH
    for k in range(1, 50):  # a 1 kHz stream never trips
        assert wd.feed(k * MS, (1000 + k) * MS) is Feed.FED
        assert wd.poll((1000 + k) * MS + MS // 2) is Action.NONE
    assert wd.trips == 0


def test_trips_exactly_once_just_after_the_timeout() -> None:
    wd = watchdog()
    wd.feed(7 * MS, 100 * MS)
    assert wd.next_deadline_ns() == 100 * MS + STALE + 1
    assert wd.poll(100 * MS + STALE) is Action.NONE    # exactly the timeout: not yet
    assert wd.poll(100 * MS + STALE + 1) is Action.TRIP
    assert wd.tripped and wd.trips == 1 and wd.tripped_at_ns == 100 * MS + STALE + 1
    assert wd.poll(100 * MS + STALE + 2) is Action.NONE  # never a second trip per gap
    assert wd.age_ns(100 * MS + STALE + 1) == STALE + 1


def test_zero_volt_repeats_every_period_while_tripped() -> None:
    wd = watchdog()
    wd.feed(0, 0)
    t_trip = STALE + 1
    assert wd.poll(t_trip) is Action.TRIP
    assert wd.next_deadline_ns() == t_trip + REPEAT
    assert wd.poll(t_trip + REPEAT - 1) is Action.NONE
    assert wd.poll(t_trip + REPEAT) is Action.REPEAT
    # a late poll: the next reminder is a period after this one, not a burst to catch up
    late = t_trip + 3 * REPEAT + 7
    assert wd.poll(late) is Action.REPEAT
    assert wd.poll(late + 1) is Action.NONE
    assert wd.next_deadline_ns() == late + REPEAT
    assert wd.repeats == 2 and wd.trips == 1


def test_resumes_on_fresh_data_whatever_its_stamp() -> None:
    wd = watchdog()
    wd.feed(500 * MS, 0)
    assert wd.poll(STALE + 1) is Action.TRIP
    # the source restarted: its stamps begin again at 0
    assert wd.feed(0, 20 * MS) is Feed.RESUMED
    assert wd.state is WatchState.FRESH and wd.last_stamp_ns == 0
    assert wd.feed(MS, 21 * MS) is Feed.FED
    assert wd.poll(21 * MS + STALE + 1) is Action.TRIP
    assert wd.trips == 2


def test_duplicates_and_out_of_order_stamps_do_not_feed_it() -> None:
    wd = watchdog()
    wd.feed(10 * MS, 0)
    assert wd.feed(10 * MS, 3 * MS) is Feed.IGNORED   # duplicate
    assert wd.feed(9 * MS, 4 * MS) is Feed.IGNORED    # out of order
    assert wd.ignored == 2
    assert wd.last_feed_ns == 0 and wd.last_stamp_ns == 10 * MS
    # so they do not keep a dead source alive: the trip comes on time
    assert wd.poll(STALE + 1) is Action.TRIP


def test_a_gap_nobody_polled_for_still_counts() -> None:
    wd = watchdog()
    wd.feed(0, 0)
    assert wd.feed(MS, 50 * MS) is Feed.RESUMED  # the caller was held up for 50 ms
    assert wd.trips == 1 and wd.state is WatchState.FRESH


def test_failsafe_stamp_is_where_the_source_should_be() -> None:
    wd = watchdog()
    assert wd.failsafe_stamp_ns(0) == 0  # nothing yet: one tick past "before the start"
    wd.feed(40 * MS, 1000 * MS)
    assert wd.failsafe_stamp_ns(1000 * MS + 6 * MS + 300) == 46 * MS
    assert wd.failsafe_stamp_ns(1000 * MS) == 41 * MS  # at least one tick on


@pytest.mark.parametrize("kwargs", [
    {"stale_after_ns": 0}, {"repeat_period_ns": -1}, {"dt_ns": 1.5}, {"stale_after_ns": None}])
def test_bad_settings_are_refused_by_name(kwargs) -> None:
    args = {"stale_after_ns": STALE, "repeat_period_ns": REPEAT, "dt_ns": MS, **kwargs}
    name = next(iter(kwargs))
    with pytest.raises(ValueError, match=name):
        StalenessWatchdog(**args)
