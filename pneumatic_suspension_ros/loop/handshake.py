"""Lockstep: which sample waits for which answer, and the loop that waits for them.

With an actuation delay d (CONTRACT.md) tick k, the step from sample k to
k+1, applies the answer to sample k - d; for k < d nothing was answered yet
and the plant applies 0 V. The lockstep plant publishes sample k and then
waits for the answer to k - d (with d >= 1 it is usually in already, so plant
and controller overlap). The final sample N is not stepped but still waits
for the answer to N - d, so the answers to the last d samples, which no tick
applies, are never waited for. The loop order is model.simulate's, so a run
equals run_closed_loop to the bit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .answers import AnswerStore
from .ports import LoopEnd, LoopIO, SteppedPlant, WaitOutcome, wait_until
from .road import RoadInput

#: a lockstep wait looks at the stop flag this often
_STOP_SLICE_S = 0.1
#: a lockstep tick that did not wait polls its inputs every this many ticks
_POLL_EVERY = 20


@dataclass(frozen=True)
class Handshake:
    """The answer each sample's tick needs: N steps, delay d, a valve or not."""

    n_steps: int
    delay: int
    active: bool  # integrated: there is a valve (passive/pneumatic apply 0 V and never wait)

    def __post_init__(self) -> None:
        if self.n_steps < 0:
            raise ValueError(f"n_steps: {self.n_steps!r} must not be negative")
        if self.delay < 0:
            raise ValueError(f"delay: {self.delay!r} ticks must not be negative")

    def answer_for(self, k: int) -> int | None:
        """The sample whose answer tick k applies (k = N: waits for, applies nothing).

        None: no answer, 0 V (no valve, or k < d).
        """
        if not 0 <= k <= self.n_steps:
            raise ValueError(f"k: {k!r} is outside the run's samples 0..{self.n_steps}")
        if not self.active or k < self.delay:
            return None
        return k - self.delay

    def answers_used(self) -> int:
        """How many answers the run applies: those to samples 0 .. N-1-d."""
        return max(self.n_steps - self.delay, 0) if self.active else 0


class LockstepLoop:
    """Advance k -> k+1 only when road sample k and the answer tick k needs are in.

    Resumable: `io.stopped()` is looked at before each tick and after every
    wait, so a pause (the plant deactivated) ends run() with STOPPED within a
    tick, and no sample is sent after it; a later run() resumes where it
    stopped (a sample already sent waits for its answer again, `_pending`).
    Lockstep is driven by indices, so a paused run equals an unpaused one.
    """

    def __init__(self, plant: SteppedPlant, io: LoopIO, handshake: Handshake,
                 road: RoadInput, answers: AnswerStore, stall_timeout_ns: int,
                 dt: float) -> None:
        self.plant, self.io, self.handshake = plant, io, handshake
        self.road, self.answers = road, answers
        self.stall_timeout_ns = stall_timeout_ns
        self.dt = dt
        self.k = 0                       # the sample being handled (N+1 when finished)
        self.stall_message = ""
        self._pending: float | None = None  # road height of sample k, sent, answer awaited

    def run(self) -> LoopEnd:
        plant, io, road, answers = self.plant, self.io, self.road, self.answers
        hs = self.handshake
        n = hs.n_steps
        stopped = io.stopped
        for k in range(self.k, n + 1):
            self.k = k
            if self._pending is None:
                if stopped():
                    return LoopEnd.STOPPED
                end = self._wait(road.has, k, "road_height")
                if end is not None:
                    return end
                h = road.pop(k)
                s = plant.sample(h)                  # the reference loop, in order
                io.publish(k, s)
            else:
                h, self._pending = self._pending, None
            j = hs.answer_for(k)
            u = 0.0
            blocked = False
            if j is not None:
                blocked = not answers.has(j)
                end = self._wait(answers.has, j, "valve_voltage")
                if end is not None:
                    self._pending = h  # sample k is out: a resumed run waits for its answer
                    return end
                u = answers.take(j).voltage
            if not blocked and k % _POLL_EVERY == 0:
                io.spin(0.0)  # keep the inputs' queues drained
            if k < n:
                plant.step(u, h)
        self.k = n + 1
        answers.finish()
        return LoopEnd.FINISHED

    def _wait(self, has: Callable[[int], bool], index: int, what: str) -> LoopEnd | None:
        """None once sample `index` of an input is in; else why the loop ends.

        A stop asked for while waiting ends the loop even when the input came
        in the same spin (nothing more is sent after a pause was asked for).
        """
        if has(index):
            return None
        io = self.io
        outcome, _ = wait_until(lambda: has(index), io.now_ns() + self.stall_timeout_ns,
                                io.now_ns, io.spin, io.stopped, _STOP_SLICE_S)
        if outcome is WaitOutcome.READY:
            return LoopEnd.STOPPED if io.stopped() else None
        if outcome is WaitOutcome.STOPPED:
            return LoopEnd.STOPPED
        self.stall_message = (
            f"lockstep stalled: no {what} for sample {index} (t={index * self.dt:.3f} s) "
            f"within {self.stall_timeout_ns * 1e-9:g} s")
        return LoopEnd.STALLED
