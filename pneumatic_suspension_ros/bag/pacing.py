"""When bag_recorder drains its subscriptions: after the loop's tick, at most every period.

Why: the recorder's drain is a burst of CPU (take, order, write: ~15 us a
message, ~0.1 ms for 5 ms of a 1 kHz loop's topics), and on this 2-core
machine any work on the other core lengthens the loop's sample -> answer
time, whatever its priority (a SCHED_IDLE busy loop beside a realtime run:
p99 0.96 -> 2.0-2.3 ms). Drained on a timer, the bursts land at a random
point of the 1 ms tick, a quarter of them inside the loop's ~0.25 ms
sample -> answer window. Drained right after the tick's last message
(valve_voltage, the controller's answer) they land in the idle rest of the
tick (docs/BAGS.md has the figures).

The pacer only decides times; the node does the waiting and the draining.
`clock` (monotonic ns) is injected for the tests.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class DrainPacer:
    """The drain schedule of one recorder: `period` s apart at least, and `period` s at most
    without a trigger message; the executor serviced every `service_period` s."""

    def __init__(self, period: float, service_period: float = 0.02,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        if not period > 0 or not service_period > 0:
            raise ValueError(f"DrainPacer: period {period!r} and service_period "
                             f"{service_period!r} must be > 0 s")
        self.period_ns = int(period * 1e9)
        self.service_period_ns = int(service_period * 1e9)
        self._clock = clock
        now = clock()
        self._last_drain = now
        self._next_service = now

    @property
    def period(self) -> float:
        """The longest wait for a trigger message (s)."""
        return self.period_ns * 1e-9

    def rest(self) -> float:
        """How long to sleep before looking for the next trigger message (s; 0: now)."""
        return max(0, self._last_drain + self.period_ns - self._clock()) * 1e-9

    def drained(self) -> None:
        """A drain just ended."""
        self._last_drain = self._clock()

    def service_due(self) -> bool:
        """The executor's turn (timers, parameter services): True once per service_period."""
        now = self._clock()
        if now < self._next_service:
            return False
        self._next_service = now + self.service_period_ns
        return True


__all__ = ["DrainPacer"]
