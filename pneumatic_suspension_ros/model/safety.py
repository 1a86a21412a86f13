"""Input guards for hardware in the loop: what a node may believe of a sample.

Why a core module: the same checks protect the controller (sprung
acceleration), the plant (valve voltage, road height) and the rig adapter,
and they must be testable without ROS. A node converts its message to
(value, stamp) and a clock reading, asks a SampleGate, and acts on the
verdict; the gate never looks at a clock itself, so the node decides which
clock is right (steady wall time in realtime, sim time in lockstep).

A sample is refused when its value is not finite or outside the physically
possible range, or when its stamp is not newer than the last accepted one
(a duplicate or an out-of-order delivery). A stream is stale when no sample
was accepted for longer than `stale_after_ns` on the node's clock; the first
good sample after that resumes it, whatever its stamp (the source restarted),
so a consumer can reset its state exactly once per gap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum


class Verdict(Enum):
    """What a SampleGate made of one sample."""

    ACCEPTED = "accepted"
    RESUMED = "resumed"          # accepted, and the first after a gap (or ever)
    NON_FINITE = "non_finite"
    OUT_OF_RANGE = "out_of_range"
    JUMP = "jump"                # further from the last good value than max_jump
    DUPLICATE = "duplicate"
    OUT_OF_ORDER = "out_of_order"

    @property
    def accepted(self) -> bool:
        return self in (Verdict.ACCEPTED, Verdict.RESUMED)

    @property
    def bad_value(self) -> bool:
        """Refused for its value (its stamp was fine): the consumer holds the last good."""
        return self in (Verdict.NON_FINITE, Verdict.OUT_OF_RANGE, Verdict.JUMP)


class StreamState(Enum):
    WAITING = "waiting"   # nothing accepted yet
    FRESH = "fresh"
    STALE = "stale"


REJECTIONS = (Verdict.NON_FINITE, Verdict.OUT_OF_RANGE, Verdict.JUMP, Verdict.DUPLICATE,
              Verdict.OUT_OF_ORDER)


@dataclass(frozen=True)
class GateLimits:
    """The physically possible range of a signal, inclusive, in SI units."""

    lo: float = -math.inf
    hi: float = math.inf

    def __post_init__(self) -> None:
        if math.isnan(self.lo) or math.isnan(self.hi) or not self.lo < self.hi:
            raise ValueError(f"limits: [{self.lo!r}, {self.hi!r}] is not a range")

    @classmethod
    def symmetric(cls, bound: float) -> GateLimits:
        if not bound > 0:
            raise ValueError(f"bound: {bound!r} must be positive")
        return cls(-bound, bound)

    def contains(self, value: float) -> bool:
        return self.lo <= value <= self.hi


class SampleGate:
    """Finiteness, range, stamp order and staleness of one input stream.

    `ordered=False` skips the stamp checks (for inputs keyed by their own
    index, like the lockstep plant's road samples); `stale_after_ns=None`
    never goes stale; `max_jump` refuses a value further than that from the
    last good one (a foreign /clock, say). Counters only grow, so a 1 Hz
    diagnostic can report totals and differences.
    """

    def __init__(self, limits: GateLimits | None = None, *,
                 stale_after_ns: int | None = None, ordered: bool = True,
                 max_jump: float | None = None) -> None:
        if stale_after_ns is not None and stale_after_ns <= 0:
            raise ValueError(f"stale_after_ns: {stale_after_ns!r} must be positive")
        if max_jump is not None and not max_jump > 0:
            raise ValueError(f"max_jump: {max_jump!r} must be positive")
        self.max_jump = max_jump
        self.limits = limits or GateLimits()
        self.stale_after_ns = stale_after_ns
        self.ordered = ordered
        self.state = StreamState.WAITING
        self.last_value: float | None = None
        self.last_stamp_ns: int | None = None     # newest stamp taken in order
        self.last_accept_ns: int | None = None    # on the caller's staleness clock
        self.counts: dict[Verdict, int] = {v: 0 for v in Verdict}
        self.stale_events = 0

    # -- samples ---------------------------------------------------------------
    def offer(self, value: float, stamp_ns: int | None, at_ns: int) -> Verdict:
        """Judge one sample received at `at_ns` (the caller's staleness clock).

        A sample refused for its value still uses up its stamp (another
        message with that stamp is a duplicate: each stamp is answered at
        most once) but does not refresh the stream nor replace the last good
        value. A gap the caller did not poll for is recorded here, so every
        gap counts as one stale event.
        """
        self.check(at_ns)
        verdict = self._judge(value, stamp_ns)
        self.counts[verdict] += 1
        if stamp_ns is not None and verdict not in (Verdict.DUPLICATE, Verdict.OUT_OF_ORDER):
            self.last_stamp_ns = stamp_ns
        if verdict.accepted:
            self.state = StreamState.FRESH
            self.last_value = value
            self.last_accept_ns = at_ns
        return verdict

    def _judge(self, value: float, stamp_ns: int | None) -> Verdict:
        fresh = self.state is StreamState.FRESH
        if self.ordered and fresh and stamp_ns is not None and self.last_stamp_ns is not None:
            if stamp_ns == self.last_stamp_ns:
                return Verdict.DUPLICATE
            if stamp_ns < self.last_stamp_ns:
                return Verdict.OUT_OF_ORDER
        if not math.isfinite(value):
            return Verdict.NON_FINITE
        if not self.limits.contains(value):
            return Verdict.OUT_OF_RANGE
        if self.max_jump is not None and self.last_value is not None \
                and abs(value - self.last_value) > self.max_jump:
            return Verdict.JUMP
        return Verdict.ACCEPTED if fresh else Verdict.RESUMED

    def _timeout(self) -> float:
        return math.inf if self.stale_after_ns is None else self.stale_after_ns

    # -- staleness ---------------------------------------------------------------
    def age_ns(self, now_ns: int) -> int | None:
        """Time since the last accepted sample on the staleness clock (None: none yet)."""
        return None if self.last_accept_ns is None else now_ns - self.last_accept_ns

    def check(self, now_ns: int) -> bool:
        """Update the state at `now_ns`; True exactly once per FRESH -> STALE transition."""
        if self.state is StreamState.FRESH and self.age_ns(now_ns) > self._timeout():
            self.state = StreamState.STALE
            self.stale_events += 1
            return True
        return False

    @property
    def stale(self) -> bool:
        return self.state is StreamState.STALE

    # -- reporting ----------------------------------------------------------------
    @property
    def rejected(self) -> int:
        return sum(self.counts[v] for v in REJECTIONS)

    @property
    def accepted(self) -> int:
        return self.counts[Verdict.ACCEPTED] + self.counts[Verdict.RESUMED]

    def summary(self, prefix: str = "") -> dict[str, int]:
        """Counters for a diagnostic: accepted, rejected and each rejection kind."""
        out = {f"{prefix}accepted": self.accepted, f"{prefix}rejected": self.rejected}
        out.update({f"{prefix}rejected_{v.value}": self.counts[v] for v in REJECTIONS})
        out[f"{prefix}stale_events"] = self.stale_events
        return out


def failsafe_stamp_ns(last_stamp_ns: int | None, elapsed_ns: int, dt_ns: int) -> int:
    """Stamp for a command that answers no sample (stale input, shutdown).

    Why not the last sample's stamp: a holding consumer (the realtime plant, a
    rig's valve driver) keeps the newest command by stamp and would discard
    it. The stamp is where the source should be by now, at least one tick on,
    on the source's own time base.
    """
    if dt_ns <= 0:
        raise ValueError(f"dt_ns: {dt_ns!r} must be positive")
    base = -dt_ns if last_stamp_ns is None else last_stamp_ns
    ticks = max(1, max(elapsed_ns, 0) // dt_ns)
    return base + ticks * dt_ns


__all__ = [
    "GateLimits", "REJECTIONS", "SampleGate", "StreamState", "Verdict", "failsafe_stamp_ns",
]
