"""Which actuator_state reading the controller pairs with sprung_accel sample k.

Why a core module: a law that reads the suspension travel (pi_ride_height,
skyhook) needs two topics per answer, and the rule that joins them decides
both how exact the loop is and when it answers. Tested here with scripted
arrivals (test/test_loop_pairing.py), without DDS.

Two rules, chosen by the run's mode (docs/CONTROL.md, "Pairing
sprung_accel with actuator_state"):

- exact (lockstep): sample k is answered with actuator_state k, the pair of
  the same stamp, once both are there, whichever came first. This is what
  the offline core does, so lockstep stays bit-exact. The plant waits for
  the answer, so waiting for the partner costs no deadline. Each topic
  arrives in order, so a sample older than the newest one the other topic
  has delivered will never find its partner: it is dropped and counted.
- newest (realtime): sample k is answered when it arrives, never waiting,
  with the newest actuator_state whose stamp is not newer than k and not
  older than k - max_age ticks. Waiting is what made the rig path late: there
  actuator_state comes through more processes than sprung_accel (a rig's
  ride-height and dP readings, then rig_adapter), and answering on the later
  of the two put that path's whole lag, queueing included, into every answer.
  A sample with no such reading gets None: the caller judges it as a bad
  reading (held output, the staleness watchdog is not fed), so a lost
  actuator_state trips the fail-safe after stale_ticks as a lost
  sprung_accel does. Readings newer than k are kept for the samples after it.

`age_counts` says how old the readings used were, in ticks (0: the same
stamp); `unpaired` counts what found no partner, per topic.
"""

from __future__ import annotations

from collections import deque
from typing import Generic, TypeVar

__all__ = ["ActuatorPairing"]

A = TypeVar("A")  # what one sprung_accel sample carries
R = TypeVar("R")  # what one actuator_state reading carries

#: samples of one topic kept while waiting for the other topic's (exact), or
#: readings kept ahead of sprung_accel (newest): beyond this the oldest go
BUFFER = 1000
#: how many ages (0 .. AGE_BINS - 1 ticks, the last bin "or older") are counted
AGE_BINS = 4


class ActuatorPairing(Generic[A, R]):
    """Joins sprung_accel samples with actuator_state readings by stamp (ns)."""

    def __init__(self, exact: bool, dt_ns: int, max_age_ticks: int = 10) -> None:
        if dt_ns <= 0:
            raise ValueError(f"ActuatorPairing: dt_ns {dt_ns!r} must be positive")
        if isinstance(max_age_ticks, bool) or not isinstance(max_age_ticks, int) \
                or max_age_ticks < 0:
            raise ValueError(f"ActuatorPairing: max_age_ticks {max_age_ticks!r} is not an "
                             "integer >= 0")
        self.exact = exact
        self.dt_ns = dt_ns
        self.max_age_ns = max_age_ticks * dt_ns
        self._accel: dict[int, A] = {}            # exact: samples waiting for a reading
        self._readings: dict[int, R] = {}         # exact: readings waiting for a sample
        self._recent: deque[tuple[int, R]] = deque()  # newest: readings, oldest first
        self.unpaired = {"sprung_accel": 0, "actuator_state": 0}
        self.age_counts = [0] * AGE_BINS

    # -- arrivals -------------------------------------------------------------------
    def reading(self, t: int, value: R) -> list[tuple[int, A, R]]:
        """actuator_state stamped t arrived; the (t, sample, reading) pairs now complete."""
        if not self.exact:
            recent = self._recent
            if recent and t <= recent[-1][0]:  # out of order or repeated: the newer wins
                if t == recent[-1][0]:
                    recent[-1] = (t, value)
                return []
            recent.append((t, value))
            if len(recent) > BUFFER:
                recent.popleft()
                self.unpaired["actuator_state"] += 1
            return []
        self._keep(self._readings, "actuator_state", t, value)
        return self._match()

    def sample(self, t: int, value: A) -> list[tuple[int, A, R | None]]:
        """sprung_accel stamped t arrived; the pairs to answer now.

        newest: always exactly [(t, value, reading or None)].
        """
        if self.exact:
            self._keep(self._accel, "sprung_accel", t, value)
            return self._match()  # type: ignore[return-value]
        recent = self._recent
        # readings older than the newest one not newer than t are never used again
        while len(recent) > 1 and recent[1][0] <= t:
            recent.popleft()
        if not recent or recent[0][0] > t:
            self.unpaired["sprung_accel"] += 1
            return [(t, value, None)]
        rt, reading = recent[0]
        if t - rt > self.max_age_ns:
            self.unpaired["sprung_accel"] += 1
            return [(t, value, None)]
        self._count_age(t - rt)
        return [(t, value, reading)]

    # -- exact ------------------------------------------------------------------------
    def _keep(self, pending: dict, topic: str, t: int, item: object) -> None:
        pending[t] = item
        if len(pending) > BUFFER:  # the other topic stopped: forget the oldest
            del pending[min(pending)]
            self.unpaired[topic] += 1

    def _match(self) -> list[tuple[int, A, R]]:
        """Every stamp both topics have; what can no longer find a partner is dropped."""
        acc, act = self._accel, self._readings
        out: list[tuple[int, A, R]] = []
        while acc and act:
            t = min(acc)
            if t in act:
                out.append((t, acc.pop(t), act.pop(t)))
                self._count_age(0)
                continue
            ta = min(act)
            if ta < t:
                del act[ta]
                self.unpaired["actuator_state"] += 1
            else:
                del acc[t]
                self.unpaired["sprung_accel"] += 1
        return out

    def _count_age(self, age_ns: int) -> None:
        ticks = (age_ns + self.dt_ns // 2) // self.dt_ns
        self.age_counts[min(ticks, AGE_BINS - 1)] += 1

    @property
    def waiting(self) -> int:
        """Samples of either topic held for a partner (exact) or readings kept (newest)."""
        return len(self._accel) + len(self._readings) + len(self._recent)
