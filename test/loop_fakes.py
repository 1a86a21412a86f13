"""A fake clock and scripted arrivals for the loop core's tests (test_loop_*.py); not a test.

FakeIO plays the node: its clock only moves when the loop spins (or when a
scripted cost is charged), and `spin` delivers the arrivals due by then, in
time order, to whatever callback the test gave them. No DDS, no sleeping.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

MS = 1_000_000
US = 1_000


@dataclass
class FakeIO:
    """The LoopIO of the tests: a fake steady clock with a queue of scripted arrivals."""

    t_ns: int = 0
    #: publish(k, sample) hook: the test's controller (may schedule arrivals)
    on_publish: Callable[[int, Any], None] | None = None
    #: extra time a publish of sample k costs (a busy machine), ns
    publish_cost: Callable[[int], int] = lambda k: 0
    stop_at_ns: int | None = None
    #: what one reading of the clock costs, ns (a busy-wait on it must see time pass)
    read_cost_ns: int = 0
    reads: int = 0
    published: list[tuple[int, int]] = field(default_factory=list)  # (k, t_ns)
    spins: int = 0
    _queue: list[tuple[int, int, Callable[[], None]]] = field(default_factory=list)
    _seq: Any = field(default_factory=itertools.count)

    def at(self, t_ns: int, deliver: Callable[[], None]) -> None:
        """Script an arrival: `deliver()` runs once the loop spins at or after t_ns."""
        heapq.heappush(self._queue, (t_ns, next(self._seq), deliver))

    def now_ns(self) -> int:
        self.reads += 1
        self.t_ns += self.read_cost_ns
        return self.t_ns

    def spin(self, timeout: float) -> None:
        self.spins += 1
        until = self.t_ns + max(int(round(timeout * 1e9)), 0)
        if self._queue and self._queue[0][0] <= until:
            self.t_ns = max(self.t_ns, self._queue[0][0])
        else:
            self.t_ns = until
        while self._queue and self._queue[0][0] <= self.t_ns:
            heapq.heappop(self._queue)[2]()

    def stopped(self) -> bool:
        return self.stop_at_ns is not None and self.t_ns >= self.stop_at_ns

    def publish(self, index: int, sample: Any) -> None:
        self.t_ns += self.publish_cost(index)
        self.published.append((index, self.t_ns))
        if self.on_publish is not None:
            self.on_publish(index, sample)


class RecordingPlant:
    """A plant that records what it was stepped with; its sample is its tick count."""

    def __init__(self) -> None:
        self.k = 0
        self.steps: list[tuple[float, float]] = []  # (u, h) of each tick

    def sample(self, road_height: float) -> int:
        return self.k

    def step(self, valve_voltage: float, road_height: float) -> None:
        self.steps.append((valve_voltage, road_height))
        self.k += 1

    @property
    def volts(self) -> list[float]:
        return [u for u, _ in self.steps]
