"""What the controller does with each sample and each wake-up, on an injected clock (ROS-free).

Why a core module: the sample gate, the staleness watchdog, the resume from a
reset law and the held output around the law are the fail-safe contract
(docs/HIL.md, docs/ECU.md), and two implementations obey it: pi_controller
(which calls this class) and the portable C library ecu/src/psr_ecu_guard.c,
which test_ecu_law holds to this class answer for answer. One class, so the
node and the reference the C is proven against cannot drift apart.

Per sample `offer(t, a, actuator, now, drives)`; per wake-up without one
`poll(now)`; at the end `shutdown(now)`. `now` is the staleness clock
(realtime: the steady clock at receipt; lockstep: the sample's stamp). Each
call rewrites and returns the same `Outcome` (psr_ecu_command's twin): what
the caller must publish, 0 V first, then the answer. No allocation a sample
beyond the law's own; publishing, logging and the lifecycle are the node's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..model.laws import ControlLaw, SensorReading
from ..model.safety import GateLimits, SampleGate, Verdict, failsafe_stamp_ns
from .watchdog import Action, Feed, StalenessWatchdog


@dataclass(slots=True)
class StepCounts:
    """Per-sample counters; the caller may keep one across configurations (pi_controller does)."""

    answered: int = 0            # samples answered (law, held output or, not driving, 0 V)
    held: int = 0                # bad values answered with the held output
    saturated: int = 0           # law outputs at a limit
    actuator_rejected: int = 0   # paired actuator_state readings that were not finite
    failsafe_zeros: int = 0      # fail-safe 0 V commands stamped: trips, repeats, shutdown


class Outcome:
    """What one offer or poll asks the caller to do, in this order, and why.

    zero: publish 0 V stamped `zero_stamp_ns` first (`action` TRIP: the fail-safe
    began, the law was reset; REPEAT: the reminder). answer: publish `u`
    stamped `stamp_ns` (the sample's own). No answer to a duplicate or older
    stamp, nor when the law failed (`fault`: the exception; the valve must not
    follow it). resumed: the first good sample after a gap (or ever), the law
    was reset; recovered: that also ended a fail-safe. Rewritten by the next
    call: read it before.
    """

    __slots__ = ("zero", "zero_stamp_ns", "action", "answer", "stamp_ns", "u", "verdict",
                 "resumed", "recovered", "saturated", "fault")

    def __init__(self) -> None:
        self.zero = False
        self.zero_stamp_ns = 0
        self.action = Action.NONE
        self.answer = False
        self.stamp_ns = 0
        self.u = 0.0
        self.verdict: Verdict | None = None
        self.resumed = False
        self.recovered = False
        self.saturated = False
        self.fault: Exception | None = None


class ControllerStep:
    """The gate, the watchdog and the law of one configured controller.

    judged=False (a lockstep plant that is not integrated does not wait for
    the controller): never stale, no 0 V.
    """

    def __init__(self, law: ControlLaw, dt_ns: int, *, max_abs_accel: float, stale_ns: int,
                 repeat_ns: int, judged: bool = True, counts: StepCounts | None = None) -> None:
        self.law = law
        self.dt_ns = dt_ns
        #: the law reads actuator_state: offer() is given the paired reading (None: none)
        self.pairing = law.needs_actuator_state
        # the gate judges values and stamp order (any stamp after a gap: a restarted
        # source); the 0 V decisions are the watchdog's, on the same timeout
        self.gate = SampleGate(GateLimits.symmetric(max_abs_accel),
                               stale_after_ns=stale_ns if judged else None)
        self.watchdog = StalenessWatchdog(stale_ns, repeat_ns, dt_ns) if judged else None
        self.failsafe = False  # output forced to 0 V: the input is stale (or shut down)
        self.counts = StepCounts() if counts is None else counts
        self.out = Outcome()

    def offer(self, t: int, a: float, actuator: tuple[float, float, float] | None, now: int,
              drives: bool = True) -> Outcome:
        """Sample stamped `t` (sprung_accel `a`; the paired actuator_state, None if the law
        reads none or none was paired) received at `now`.

        drives=False (the node is not active): judged and fed as always, answered, but
        the law is not run (activate starts it from a reset state); the answer is the
        law's held output, which the caller replaces by 0 V.
        """
        out, counts = self.out, self.counts
        out.zero = False
        if actuator is None:
            bad_actuator = self.pairing  # counted by the pairing as unpaired
        elif not all(math.isfinite(v) for v in actuator):
            bad_actuator = True  # the reading is bad as a whole: judged as non-finite
            counts.actuator_rejected += 1
        else:
            bad_actuator = False
        verdict = self.gate.offer(math.nan if bad_actuator else a, t, now)
        out.verdict = verdict
        if verdict is Verdict.DUPLICATE or verdict is Verdict.OUT_OF_ORDER:
            out.answer = out.resumed = out.recovered = out.saturated = False
            out.fault = None
            return out  # never answered twice, never out of order
        law = self.law
        saturated = resumed = recovered = False
        if verdict.accepted:
            wd = self.watchdog
            resumed = (wd.feed(t, now) is Feed.RESUMED) if wd is not None \
                else verdict is Verdict.RESUMED
            if resumed:  # first good sample after a gap (or ever): from a reset law
                law.reset()
                recovered, self.failsafe = self.failsafe, False
            if drives:
                reading = SensorReading(a) if actuator is None else SensorReading(a, *actuator)
                try:
                    u = law.update(reading)
                    if not math.isfinite(u):
                        raise ArithmeticError(f"the law's output is {u!r} V")
                except Exception as exc:  # noqa: BLE001  any: the valve must not follow it
                    out.answer = out.saturated = False
                    out.resumed, out.recovered, out.fault = resumed, recovered, exc
                    return out
                saturated = law.saturated
                if saturated:
                    counts.saturated += 1
            else:
                u = law.output
        else:  # a bad value: answered with the held output, never used; feeds nothing
            self._watch(now)
            counts.held += 1
            u = law.output
        counts.answered += 1
        out.answer = True
        out.stamp_ns = t  # the sample's own stamp
        out.u = u
        out.resumed = resumed
        out.recovered = recovered
        out.saturated = saturated
        out.fault = None
        return out

    def poll(self, now: int) -> Outcome:
        """A wake-up without a sample: the watchdog's trip or repeat, if due."""
        out = self.out
        out.zero = out.answer = out.resumed = out.recovered = out.saturated = False
        out.verdict = out.fault = None
        self._watch(now)
        return out

    def _watch(self, now: int) -> None:
        """A trip is 0 V, a reset law and the fail-safe; a repeat is 0 V again."""
        wd = self.watchdog
        if wd is None:
            return
        action = wd.poll(now)
        if action is Action.NONE:
            return
        if action is Action.TRIP:
            self.failsafe = True
            self.law.reset()
        out = self.out
        out.zero = True
        out.zero_stamp_ns = self._zero_stamp(now)
        out.action = action

    def _zero_stamp(self, now: int) -> int:
        """A 0 V command's stamp: a tick past the newest stamp, or where the source is by now."""
        wd = self.watchdog
        elapsed = max((wd.age_ns(now) or 0) if wd is not None else 0, 0)
        self.counts.failsafe_zeros += 1
        return failsafe_stamp_ns(self.gate.last_stamp_ns, elapsed, self.dt_ns)

    def shutdown(self, now: int) -> int:
        """The end: the fail-safe on; the stamp of the last 0 V command (the caller sends it)."""
        self.failsafe = True
        return self._zero_stamp(now)

    # -- reporting ----------------------------------------------------------------
    def next_deadline_ns(self) -> int | None:
        """When a poll can next do something (None: only a sample can, or not judged)."""
        return None if self.watchdog is None else self.watchdog.next_deadline_ns()

    def input_age_ns(self, now: int) -> int | None:
        """Time since the last good sample (None: none yet)."""
        return (self.watchdog if self.watchdog is not None else self.gate).age_ns(now)

    def last_stamp_ns(self) -> int | None:
        """The newest good sample's stamp, as the watchdog was fed (None: none, not judged)."""
        return None if self.watchdog is None else self.watchdog.last_stamp_ns


__all__ = ["ControllerStep", "Outcome", "StepCounts"]
