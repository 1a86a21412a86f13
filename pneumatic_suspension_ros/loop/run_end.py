"""When a realtime node that follows someone else's samples may stop waiting for them.

Why: in rig mode (scripts/run_suite.sh --rig) the controller, the metrics
and the rig adapter only react to the rig's samples; the metrics node used to
end at the final sample k = N only, so a rig that stopped early, never
started, or lost the final sample left the run waiting for ever. Here the end
is decided on the node's own steady clock, whatever the rig does:

  never started  no sample within `start_timeout_ns` of the node's start
  stopped        no sample for `idle_timeout_ns` after the last one
  overran        `duration_ns + idle_timeout_ns` after the first sample (the
                 rig's run should be over by then)

A timeout of 0 switches that condition off (the default of the nodes: a
simulation run ends with its plant). The caller feeds every sample's arrival
and asks `check(now)`.
"""

from __future__ import annotations

from enum import Enum


class EndReason(Enum):
    NEVER_STARTED = "no sample arrived"
    STOPPED = "samples stopped arriving"
    OVERRAN = "the run's duration is over"


class RunEnd:
    """The end conditions of one run on the caller's steady clock (ns)."""

    def __init__(self, start_ns: int, duration_ns: int, start_timeout_ns: int = 0,
                 idle_timeout_ns: int = 0) -> None:
        for name, value in (("duration_ns", duration_ns), ("start_timeout_ns", start_timeout_ns),
                            ("idle_timeout_ns", idle_timeout_ns)):
            if not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: {value!r} must be a non-negative integer")
        self.start_ns = start_ns
        self.duration_ns = duration_ns
        self.start_timeout_ns = start_timeout_ns
        self.idle_timeout_ns = idle_timeout_ns
        self.first_ns: int | None = None
        self.last_ns: int | None = None

    @property
    def enabled(self) -> bool:
        return bool(self.start_timeout_ns or self.idle_timeout_ns)

    def sample(self, now_ns: int) -> None:
        """A sample arrived at `now_ns`."""
        if self.first_ns is None:
            self.first_ns = now_ns
        self.last_ns = now_ns

    def check(self, now_ns: int) -> EndReason | None:
        """Why the node should end now (None: keep going)."""
        if self.first_ns is None or self.last_ns is None:
            if self.start_timeout_ns and now_ns - self.start_ns > self.start_timeout_ns:
                return EndReason.NEVER_STARTED
            return None
        if self.idle_timeout_ns:
            if now_ns - self.last_ns > self.idle_timeout_ns:
                return EndReason.STOPPED
            if now_ns - self.first_ns > self.duration_ns + self.idle_timeout_ns:
                return EndReason.OVERRAN
        return None

    def describe(self, reason: EndReason, now_ns: int) -> str:
        """A log line: what ended the run, in the node's own time."""
        if reason is EndReason.NEVER_STARTED:
            return f"{reason.value} within {self.start_timeout_ns * 1e-9:g} s"
        assert self.last_ns is not None and self.first_ns is not None
        if reason is EndReason.STOPPED:
            return (f"{reason.value}: none for {(now_ns - self.last_ns) * 1e-9:.3f} s "
                    f"(limit {self.idle_timeout_ns * 1e-9:g} s)")
        return (f"{reason.value}: {(now_ns - self.first_ns) * 1e-9:.3f} s since the first "
                f"sample (duration {self.duration_ns * 1e-9:g} s + "
                f"{self.idle_timeout_ns * 1e-9:g} s)")


__all__ = ["EndReason", "RunEnd"]
