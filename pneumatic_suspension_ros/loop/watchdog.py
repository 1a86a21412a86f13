"""The controller's staleness watchdog: when its input stops, say 0 V, once, then repeat.

Why a core module: when the valve command goes to 0 V, how often it is
repeated and when control may resume is a safety decision, tested here with a
fake clock and scripted readings, without DDS. The node feeds it every good
reading (the SampleGate has judged the value; in lockstep with a law that
needs actuator_state, the reading is the pair of both samples), asks it what
to do whenever it wakes, and sleeps at most until `next_deadline_ns()` so
that a trip is noticed on time rather than at the next poll.

Rules: a reading feeds the watchdog only when its stamp is newer than the
last fed one while the stream is fresh (a duplicate or an out-of-order
delivery says nothing about the source being alive now); after a trip any
stamp resumes (the source restarted). A trip happens exactly once per gap,
the first time it is polled more than `stale_after_ns` after the last
reading; while tripped, a 0 V repeat is due every `repeat_period_ns`.
"""

from __future__ import annotations

from enum import Enum

from ..model.safety import failsafe_stamp_ns


class WatchState(Enum):
    WAITING = "waiting"   # no reading yet: nothing to protect
    FRESH = "fresh"
    TRIPPED = "tripped"   # stale: the output is 0 V until a reading resumes it


class Action(Enum):
    """What the node must do after a poll."""

    NONE = "none"
    TRIP = "trip"       # send 0 V now, reset the law, raise ERROR
    REPEAT = "repeat"   # send 0 V again (the periodic reminder while tripped)


class Feed(Enum):
    """What a reading did to the watchdog."""

    FED = "fed"
    RESUMED = "resumed"   # fed, and the first after a trip or ever: reset the law
    IGNORED = "ignored"   # a duplicate or out-of-order stamp: not fed


class StalenessWatchdog:
    """Staleness of one input stream on a clock the caller supplies (ns)."""

    def __init__(self, stale_after_ns: int, repeat_period_ns: int, dt_ns: int) -> None:
        for name, value in (("stale_after_ns", stale_after_ns),
                            ("repeat_period_ns", repeat_period_ns), ("dt_ns", dt_ns)):
            if not isinstance(value, int) or value <= 0:
                raise ValueError(f"{name}: {value!r} must be a positive integer")
        self.stale_after_ns = stale_after_ns
        self.repeat_period_ns = repeat_period_ns
        self.dt_ns = dt_ns
        self.state = WatchState.WAITING
        self.last_feed_ns: int | None = None    # on the caller's clock
        self.last_stamp_ns: int | None = None   # the newest reading's own stamp
        self.trips = 0
        self.repeats = 0
        self.ignored = 0
        self.tripped_at_ns: int | None = None
        self._next_repeat_ns: int | None = None

    # -- readings ------------------------------------------------------------------
    def feed(self, stamp_ns: int, now_ns: int) -> Feed:
        """A good reading with its stamp, received at `now_ns`."""
        if self.state is WatchState.FRESH and self.last_stamp_ns is not None \
                and stamp_ns <= self.last_stamp_ns:
            self.ignored += 1
            return Feed.IGNORED
        if self.state is WatchState.FRESH and self._overdue(now_ns):
            # a gap nobody polled for (the caller was held up): it still counts
            self._trip(now_ns)
        resumed = self.state is not WatchState.FRESH
        self.state = WatchState.FRESH
        self.last_feed_ns = now_ns
        self.last_stamp_ns = stamp_ns
        self._next_repeat_ns = None
        return Feed.RESUMED if resumed else Feed.FED

    # -- time ------------------------------------------------------------------------
    def _overdue(self, now_ns: int) -> bool:
        return self.last_feed_ns is not None and now_ns - self.last_feed_ns > self.stale_after_ns

    def _trip(self, now_ns: int) -> None:
        self.state = WatchState.TRIPPED
        self.trips += 1
        self.tripped_at_ns = now_ns
        self._next_repeat_ns = now_ns + self.repeat_period_ns

    def poll(self, now_ns: int) -> Action:
        """What to do at `now_ns`: TRIP exactly once per gap, then REPEAT every period."""
        if self.state is WatchState.FRESH:
            if self._overdue(now_ns):
                self._trip(now_ns)
                return Action.TRIP
            return Action.NONE
        if self.state is WatchState.TRIPPED:
            assert self._next_repeat_ns is not None
            if now_ns >= self._next_repeat_ns:
                self.repeats += 1
                # the next reminder a period after this one, however late this one was
                self._next_repeat_ns = now_ns + self.repeat_period_ns
                return Action.REPEAT
        return Action.NONE

    def next_deadline_ns(self) -> int | None:
        """The earliest time a poll can return something (None: only a reading can)."""
        if self.state is WatchState.FRESH:
            assert self.last_feed_ns is not None
            return self.last_feed_ns + self.stale_after_ns + 1
        if self.state is WatchState.TRIPPED:
            return self._next_repeat_ns
        return None

    # -- reporting ---------------------------------------------------------------------
    @property
    def tripped(self) -> bool:
        return self.state is WatchState.TRIPPED

    def age_ns(self, now_ns: int) -> int | None:
        """Time since the last reading (None: none yet)."""
        return None if self.last_feed_ns is None else now_ns - self.last_feed_ns

    def failsafe_stamp_ns(self, now_ns: int) -> int:
        """Stamp of a 0 V command at `now_ns`: where the source should be by now."""
        return failsafe_stamp_ns(self.last_stamp_ns, max(self.age_ns(now_ns) or 0, 0),
                                 self.dt_ns)


__all__ = ["Action", "Feed", "StalenessWatchdog", "WatchState"]
