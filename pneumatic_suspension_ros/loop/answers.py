"""The controller's answers, keyed by the index of the sample they answer.

Why keyed by sample and not "the latest message": with an actuation delay d
tick k must apply the answer to sample k - d, not whatever came last, and an
answer that comes late, twice, out of order or in a burst must still land on
the right tick. The rules (CONTRACT.md):

- tick k takes the answer to its sample j = k - d if it is in (on time);
- else it holds: the newest answer in to a sample older than j, if any, else
  the voltage applied last (a late answer, counted);
- an answer older than one already applied is never applied (stale);
- a second answer to the same sample is ignored, the first kept (duplicate).

A refused answer (non-finite, out of range) is offered as None: the sample is
answered, with the voltage applied before it.
"""

from __future__ import annotations

from array import array
from collections import deque
from dataclasses import dataclass
from enum import IntEnum

from ..model.health import LatencyHistogram
from .stats import PlantStats

#: samples remembered for duplicates, owed answers and publish times
RING = 1 << 14


class Arrival(IntEnum):
    ACCEPTED = 0   # kept for its tick (it may still be late or out of order: counted)
    DUPLICATE = 1  # this sample was answered already
    STALE = 2      # older than an answer already applied: never applied


@dataclass(frozen=True)
class Decision:
    """What a tick steps with."""

    voltage: float
    index: int | None  # the sample whose answer it is (None: nothing answered yet)
    on_time: bool      # the answer to the tick's own sample k - d
    ahead: bool = False  # ... a command stamped ahead of the samples sent (a fail-safe)


class AnswerStore:
    """Answers by sample index; `take(j)` decides what the tick needing j applies."""

    def __init__(self, stats: PlantStats, ring: int = RING) -> None:
        if ring < 1:
            raise ValueError(f"ring: {ring!r} must be at least 1")
        self.stats = stats
        self.ring = ring
        self._pending: dict[int, float | None] = {}
        self._seen = array("q", [-1]) * ring   # index answered, by slot
        self._owed: deque[int] = deque()        # ticks' samples still unanswered, in order
        self._owed_set: set[int] = set()
        self._newest = -1                        # newest sample index accepted
        self._sent: int | None = None            # newest sample sent (None: not told)
        self._newest_sent = -1                   # newest accepted answer to a sent sample
        self._ahead: set[int] = set()            # accepted ones stamped ahead of that
        self._burst = 0                          # accepted since the last take
        self.applied_voltage = 0.0
        self.applied_index = -1
        self.last_arrival_ns: int | None = None  # of the last answer with a voltage

    def offer(self, index: int, voltage: float | None, now_ns: int) -> Arrival:
        """An answer to sample `index` arrived at `now_ns` (None: refused, hold)."""
        st = self.stats
        if voltage is not None:  # a refused answer says nothing of the commander's health
            self.last_arrival_ns = now_ns
        slot = index % self.ring
        if self._seen[slot] == index:
            st.answers_duplicate += 1
            return Arrival.DUPLICATE
        self._seen[slot] = index
        if index in self._owed_set:
            self._owed_set.discard(index)
            st.answers_late += 1
        if index < self._newest:
            st.answers_out_of_order += 1
        if index <= self.applied_index:
            st.answers_stale += 1
            return Arrival.STALE
        self._newest = max(self._newest, index)
        if self._sent is None or index <= self._sent:
            self._newest_sent = max(self._newest_sent, index)
        else:
            self._ahead.add(index)
        self._pending[index] = voltage
        self._burst += 1
        return Arrival.ACCEPTED

    def has(self, index: int) -> bool:
        """The answer to sample `index` is in (and not yet taken)."""
        return index in self._pending

    def sent(self, index: int) -> None:
        """Sample `index` has gone out (answers to later ones are stamped ahead)."""
        self._sent = index

    def answered_through(self, index: int) -> bool:
        """The answer to `index`, or one to a newer sent sample, is in: stop waiting.

        A command stamped ahead of every sample sent (the controller's 0 V
        fail-safe, loop.watchdog) says nothing about whether the answer to
        `index` is still coming: after a plant stall it is, and is waited for.
        """
        return self._newest_sent >= index or index in self._pending

    def take(self, index: int) -> Decision:
        """The voltage for the tick that needs the answer to sample `index`."""
        st = self.stats
        if self._burst > st.max_answer_burst:
            st.max_answer_burst = self._burst
        self._burst = 0
        pending = self._pending
        older = [i for i in pending if i <= index]
        on_time = index in pending
        used = index if on_time else max(older, default=None)
        if on_time:
            st.answers_on_time += 1
        else:
            st.late_answers += 1
            self._owe(index)
        ahead = on_time and index in self._ahead
        for i in older:
            self._ahead.discard(i)
            voltage = pending.pop(i)
            if i != used:
                st.answers_superseded += 1
            elif voltage is not None:
                self.applied_voltage = voltage
        if used is not None:
            self.applied_index = used
        return Decision(self.applied_voltage, used, on_time, ahead)

    def _owe(self, index: int) -> None:
        if self._seen[index % self.ring] == index:
            return  # it came, and was stale or superseded: not missing
        self._owed.append(index)
        self._owed_set.add(index)
        while self._owed and self._owed[0] <= index - self.ring:  # forget: never coming
            old = self._owed.popleft()
            if old in self._owed_set:
                self._owed_set.discard(old)
                self.stats.answers_missing += 1

    def finish(self) -> None:
        """The run is over: every answer still owed is missing."""
        self.stats.answers_missing += len(self._owed_set)
        self._owed.clear()
        self._owed_set.clear()


class LatencyTracker:
    """Publish time of each sample -> the latency of its first answer."""

    def __init__(self, histogram: LatencyHistogram, ring: int = RING) -> None:
        self.histogram = histogram
        self.ring = ring
        self._index = array("q", [-1]) * ring
        self._t_ns = array("q", [0]) * ring

    def published(self, index: int, now_ns: int) -> None:
        slot = index % self.ring
        self._index[slot], self._t_ns[slot] = index, now_ns

    def answered(self, index: int, now_ns: int) -> float | None:
        """Seconds from publishing sample `index` to its first answer (None: not a first)."""
        slot = index % self.ring
        if self._index[slot] != index:
            return None  # never published (a fail-safe stamped ahead), or long gone
        self._index[slot] = -1
        seconds = (now_ns - self._t_ns[slot]) * 1e-9
        self.histogram.add(seconds)
        return seconds
