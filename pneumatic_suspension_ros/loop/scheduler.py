"""Realtime ticks against an injected steady clock: deadlines, catch-up, lag, overruns.

Why deadlines from a start time (t0 + k*dt) rather than "dt after the last
tick": a tick that starts late must not push every later tick back, or sim
time would stretch against the wall clock. A late loop steps the missed ticks
back to back until it is on time again (catch-up), and counts it.
"""

from __future__ import annotations

from collections.abc import Callable

from .ports import NowNs, Spin, WaitOutcome, wait_until
from .stats import PlantStats


def _never() -> bool:
    return False


def wait_for_tick(deadline_ns: int, spin_ns: int, now_ns: NowNs, spin: Spin,
                  stopped: Callable[[], bool] = lambda: False) -> tuple[WaitOutcome, int]:
    """Wait for a tick's deadline; (TIMEOUT, now) at it, or (STOPPED, now).

    Up to `spin_ns` before the deadline the node waits as usual (asleep,
    dispatching what arrives), then it reads the clock alone until the
    deadline: a busy-wait. Why: a thread asleep at the deadline is woken by a
    timer (up to its timer slack late) and then, at normal priority, may
    queue for a CPU another process holds; one that spins is already on it.
    What arrives during the spin is dispatched by the tick's own spins.
    spin_ns 0: asleep all the way (the default).
    """
    outcome, now = wait_until(_never, deadline_ns - spin_ns, now_ns, spin, stopped)
    if outcome is WaitOutcome.STOPPED:
        return outcome, now
    while now < deadline_ns:
        now = now_ns()
    return WaitOutcome.TIMEOUT, now


class TickScheduler:
    """Deadlines t0 + k*dt; lag, late ticks and overruns recorded into `stats`.

    A late tick is one that starts at least a whole dt after its deadline
    (the next tick was already due); an overrun is one fall behind, however
    many ticks it takes to catch up.
    """

    def __init__(self, dt_ns: int, start_ns: int, window_ns: int, stats: PlantStats) -> None:
        if dt_ns <= 0:
            raise ValueError(f"dt_ns: {dt_ns!r} must be positive")
        if window_ns < 0:
            raise ValueError(f"window_ns: {window_ns!r} must not be negative")
        self.dt_ns = dt_ns
        self.start_ns = start_ns
        self.window_ns = window_ns
        self.stats = stats
        self._prev_lag = 0

    def deadline(self, k: int) -> int:
        """When tick k is due."""
        return self.start_ns + k * self.dt_ns

    def answer_deadline(self, k: int) -> int:
        """How long tick k waits for the answer it needs before holding the last one."""
        return self.deadline(k) + self.window_ns

    def begin(self, k: int, now_ns: int) -> int:
        """Tick k starts at `now_ns` (not before its deadline); its lag in ns."""
        lag = now_ns - self.deadline(k)
        st = self.stats
        if lag > st.max_lag_ns:
            st.max_lag_ns = lag
            st.max_lag_sample = k
        if lag >= self.dt_ns:
            st.late_ticks += 1
            if self._prev_lag < self.dt_ns:
                st.overruns += 1
        self._prev_lag = lag
        st.sum_lag_ns += lag
        st.lag_ticks += 1
        st.last_lag_ns = lag
        return lag
