"""Realtime: the plant's ticks against the steady clock, with the delay d.

Tick k waits for its deadline t0 + k*dt (no wait when behind: catch-up),
takes road sample k (or holds the last), publishes sample k, then waits at
most until the tick's answer deadline (deadline + answer_window) for the
answer to sample k - d and steps with whatever loop.answers decides. With
d = 1 the controller has the whole tick; with d = 0 only the window.

A late plant does not charge its own lateness to the controller: while the
controller keeps answering in time, the answer to sample j may come until
d ticks plus the window after j was *sent*, so the ticks a stalled plant
catches up are stepped with the answers to their own samples. Why: the
deadline of a caught-up tick is already past, so each of them used to hold
the last voltage (up to +-10 V, or the controller's 0 V fail-safe) open loop
for as long as the stall lasted; a host hiccup of 60-200 ms then put the
random road's max |z1| at 2-4x the model's (benchmarks/realtime_model.py,
test_loop_realtime.py). When the answers stop coming in time, the deadline
is the tick's own again, so a dead controller cannot slow the catch-up; a
missing answer whose wait was over before its tick began (its sample went
out before a stall that held the controller too) does not count as one.
"""

from __future__ import annotations

from .answers import AnswerStore
from .handshake import Handshake
from .ports import LoopEnd, LoopIO, SteppedPlant, WaitOutcome, wait_until
from .road import RoadInput
from .scheduler import TickScheduler, wait_for_tick
from .stats import PlantStats


class RealtimeLoop:
    """N+1 samples at dt against `io.now_ns`; sim time never stretches.

    Resumable: `io.stopped()` is looked at before each tick (after its
    deadline wait), so a pause ends run() with STOPPED before sample k is
    sent; a later run() resumes at k with the clock re-anchored so that tick
    k is due at once (the pause is not counted as lag: sim time stood still).
    `spin_ns`: the last part of each wait for a tick spent busy-waiting on the
    clock (scheduler.wait_for_tick; 0: none).
    """

    def __init__(self, plant: SteppedPlant, io: LoopIO, handshake: Handshake,
                 road: RoadInput, answers: AnswerStore, dt_ns: int, window_ns: int,
                 stats: PlantStats, spin_ns: int = 0) -> None:
        if not 0 <= spin_ns <= dt_ns:
            raise ValueError(f"spin_ns: {spin_ns!r} must be within 0..dt ({dt_ns} ns)")
        self.plant, self.io, self.handshake = plant, io, handshake
        self.road, self.answers = road, answers
        self.dt_ns, self.window_ns = dt_ns, window_ns
        self.stats = stats
        self.spin_ns = spin_ns
        self.k = 0  # the sample being handled (N+1 when finished)
        self._sent_ns = [0] * (handshake.delay + 1)  # when the last d + 1 samples went out

    def run(self) -> LoopEnd:
        plant, io, road, answers, hs = self.plant, self.io, self.road, self.answers, self.handshake
        n = hs.n_steps
        k0 = self.k
        sched = TickScheduler(self.dt_ns, io.now_ns() - k0 * self.dt_ns, self.window_ns,
                              self.stats)
        ring = hs.delay + 1
        sent_ns = self._sent_ns
        reach_ns = hs.delay * self.dt_ns + self.window_ns  # an answer's time from its send
        flowing = True             # the last answer was in time for its tick
        stopped = io.stopped
        for k in range(k0, n + 1):
            self.k = k
            outcome, now = wait_for_tick(sched.deadline(k), self.spin_ns, io.now_ns, io.spin,
                                         stopped)
            if outcome is WaitOutcome.STOPPED or stopped():
                return LoopEnd.STOPPED
            sched.begin(k, now)
            h = road.take(k)
            io.publish(k, plant.sample(h))
            sent_ns[k % ring] = io.now_ns()
            answers.sent(k)
            if k < n:
                j = hs.answer_for(k)
                u = 0.0
                if j is not None:
                    deadline = sched.answer_deadline(k)
                    if flowing:
                        deadline = max(deadline, sent_ns[j % ring] + reach_ns)
                    could_wait = deadline > io.now_ns()
                    # a newer answer in means this one is lost or late: stop waiting
                    wait_until(lambda: answers.answered_through(j), deadline,
                               io.now_ns, io.spin)
                    decision = answers.take(j)
                    u = decision.voltage
                    # a fail-safe says nothing of the answers, nor does a missing one whose
                    # wait was over before it began (its sample went out before a stall)
                    if not decision.ahead and (could_wait or decision.on_time):
                        flowing = decision.on_time
                plant.step(u, h)
            io.spin(0.0)
        self.k = n + 1
        self.stats.drift_ns = self.stats.last_lag_ns  # its final tick's lag
        answers.finish()
        return LoopEnd.FINISHED
