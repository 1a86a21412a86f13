"""What the loops need from the outside world: a clock, a way to wait, a plant, outputs.

Why protocols: the node passes rclpy-backed callables, the unit tests a fake
clock whose `spin` advances time and delivers scripted arrivals.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from enum import IntEnum
from typing import Any, Protocol

#: the injected steady clock, in nanoseconds
NowNs = Callable[[], int]
#: wait up to this many seconds for input, dispatching what arrives (0: poll)
Spin = Callable[[float], None]


class LoopIO(Protocol):
    """The node side of a loop."""

    def now_ns(self) -> int:
        """The steady clock."""

    def spin(self, timeout: float) -> None:
        """Wait up to `timeout` s for input, delivering it to the stores (0: poll)."""

    def stopped(self) -> bool:
        """SIGINT/SIGTERM: leave the loop."""

    def publish(self, index: int, sample: Any) -> None:
        """Send sample `index` (the controller's critical path first)."""


class SteppedPlant(Protocol):
    """model.plant.QuarterCarPlant's loop interface."""

    def sample(self, road_height: float) -> Any:
        """The outputs at the current state."""

    def step(self, valve_voltage: float, road_height: float) -> None:
        """Advance one tick with both inputs held."""


class LoopEnd(IntEnum):
    FINISHED = 0  # every sample taken
    STOPPED = 1   # asked to stop
    STALLED = 2   # lockstep: an input did not come within stall_timeout


class WaitOutcome(IntEnum):
    READY = 0     # the condition holds
    TIMEOUT = 1   # the deadline passed first
    STOPPED = 2   # asked to stop


def wait_until(ready: Callable[[], bool], until_ns: int, now_ns: NowNs, spin: Spin,
               stopped: Callable[[], bool] = lambda: False,
               slice_s: float = math.inf) -> tuple[WaitOutcome, int]:
    """Spin until `ready()`, the clock reaches `until_ns`, or `stopped()`; (outcome, now).

    `ready` is checked first, so a condition that already holds costs no
    spin; each spin waits at most `slice_s` (how often `stopped` is looked at).
    """
    while True:
        now = now_ns()
        if ready():
            return WaitOutcome.READY, now
        if now >= until_ns:
            return WaitOutcome.TIMEOUT, now
        if stopped():
            return WaitOutcome.STOPPED, now
        spin(min((until_ns - now) * 1e-9, slice_s))
