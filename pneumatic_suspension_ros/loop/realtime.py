"""Realtime: the plant's ticks against the steady clock, with the delay d.

Tick k waits for its deadline t0 + k*dt (no wait when behind: catch-up),
takes road sample k (or holds the last), publishes sample k, then waits at
most until the tick's answer deadline (deadline + answer_window) for the
answer to sample k - d and steps with whatever loop.answers decides. With
d = 1 the controller has the whole tick; with d = 0 only the window.
"""

from __future__ import annotations

from .answers import AnswerStore
from .handshake import Handshake
from .ports import LoopEnd, LoopIO, SteppedPlant, WaitOutcome, wait_until
from .road import RoadInput
from .scheduler import TickScheduler
from .stats import PlantStats


def _never() -> bool:
    return False


class RealtimeLoop:
    """N+1 samples at dt against `io.now_ns`; sim time never stretches."""

    def __init__(self, plant: SteppedPlant, io: LoopIO, handshake: Handshake,
                 road: RoadInput, answers: AnswerStore, dt_ns: int, window_ns: int,
                 stats: PlantStats) -> None:
        self.plant, self.io, self.handshake = plant, io, handshake
        self.road, self.answers = road, answers
        self.dt_ns, self.window_ns = dt_ns, window_ns
        self.stats = stats
        self.k = 0  # the sample being handled (N+1 when finished)

    def run(self) -> LoopEnd:
        plant, io, road, answers, hs = self.plant, self.io, self.road, self.answers, self.handshake
        n = hs.n_steps
        sched = TickScheduler(self.dt_ns, io.now_ns(), self.window_ns, self.stats)
        for k in range(n + 1):
            self.k = k
            outcome, now = wait_until(_never, sched.deadline(k), io.now_ns, io.spin, io.stopped)
            if outcome is WaitOutcome.STOPPED:
                return LoopEnd.STOPPED
            sched.begin(k, now)
            h = road.take(k)
            io.publish(k, plant.sample(h))
            if k < n:
                j = hs.answer_for(k)
                u = 0.0
                if j is not None:
                    # a newer answer in means this one is lost or late: stop waiting
                    wait_until(lambda: answers.answered_through(j), sched.answer_deadline(k),
                               io.now_ns, io.spin)
                    u = answers.take(j).voltage
                plant.step(u, h)
            io.spin(0.0)
        self.k = n + 1
        self.stats.drift_ns = self.stats.last_lag_ns  # its final tick's lag
        answers.finish()
        return LoopEnd.FINISHED
