"""The plant's inputs: guards, stores and the counters a node reports.

Why here and not in the node: what happens to a refused, ignored or stale
valve answer or road sample decides what the plant steps with, so it is
tested without DDS like the rest of the loop. The node hands every message
over with its index, arrival time and (valve) publisher GID, and only logs
what comes back. Valve commands pass loop.commander's rule first: only the
one commander's reach the gate and the answers.
"""

from __future__ import annotations

import math

from ..model.health import LatencyHistogram
from ..model.safety import GateLimits, SampleGate, Verdict
from .answers import AnswerStore, Arrival, LatencyTracker
from .commander import CommanderRule, NameOf
from .handshake import Handshake
from .road import RoadInput
from .stats import PlantStats, RunSummary


#: refused inputs: at most one log line a second per input
WARN_EVERY_NS = 1_000_000_000


class PlantInputs:
    """Valve answers and road samples of one plant run, judged, stored and counted."""

    def __init__(self, handshake: Handshake, lockstep: bool, max_abs_valve_voltage: float,
                 max_abs_road_height: float, commander_node: str = "",
                 name_of: NameOf | None = None) -> None:
        self.handshake = handshake
        self.lockstep = lockstep
        self.stats = PlantStats()
        self.answers = AnswerStore(self.stats)
        self.road = RoadInput(self.stats)
        # bounded: a list of every latency grew the soak's RSS by ~2 MB a minute
        self.latency = LatencyHistogram(resolution=1e-5, limit=1.0)
        self.answer_latency = LatencyTracker(self.latency)
        self.valve_gate = SampleGate(GateLimits.symmetric(max_abs_valve_voltage), ordered=False)
        self.road_gate = SampleGate(GateLimits.symmetric(max_abs_road_height), ordered=False)
        self.road_good = 0.0  # the last good road height, held for a refused one
        self.commander = CommanderRule(commander_node, name_of)
        self._reported_rejections = 0
        self._warned_ns = {"valve": -WARN_EVERY_NS, "road": -WARN_EVERY_NS}

    def offer_road(self, k: int, height: float, now_ns: int) -> Verdict:
        """Road sample k; a refused height is replaced by the last good one."""
        verdict = self.road_gate.offer(height, None, now_ns)
        if verdict.accepted:
            self.road_good = height
        self.road.offer(k, self.road_good)
        return verdict

    def offer_valve(self, k: int, voltage: float, now_ns: int,
                    sender: bytes | None = None) -> Verdict | None:
        """The answer to sample k from publisher `sender` (a GID; None: unknown).

        None: not taken (there is no valve, or the sender is not the
        commander: counted, and the report names it). A refused voltage still
        answers sample k: its tick holds the voltage applied before it
        (lockstep does not stall on it).
        """
        st = self.stats
        if not self.handshake.active:
            st.ignored_voltages += 1
            return None
        if not self.commander.offer(sender, now_ns):
            st.intruder_voltages += 1
            return None
        verdict = self.valve_gate.offer(voltage, None, now_ns)
        if verdict.accepted:
            self.answer_latency.answered(k, now_ns)
            arrival = self.answers.offer(k, voltage, now_ns)
        else:
            st.rejected_voltages += 1
            arrival = self.answers.offer(k, None, now_ns)
        if arrival is Arrival.STALE and self.lockstep:
            st.rejected_voltages += 1  # an answer to a sample already stepped
        return verdict

    def refusal_message(self, what: str, k: int, value: float, verdict: Verdict | None,
                        now_ns: int) -> str | None:
        """The log line for a refused `what` ("valve", "road") sample; None: accepted,
        or a line for that input went out less than a second ago (counts are the gates')."""
        if verdict is None or verdict.accepted or now_ns - self._warned_ns[what] < WARN_EVERY_NS:
            return None
        self._warned_ns[what] = now_ns
        gate, held = ((self.valve_gate, self.answers.applied_voltage) if what == "valve"
                      else (self.road_gate, self.road_good))
        return (f"refused {what} sample {k}: {value!r} ({verdict.value.replace('_', ' ')}); "
                f"holding {held:g} ({gate.rejected} refused so far)")

    def health(self, text: str) -> tuple[bool, str]:
        """(warn, text) for a report: WARN once ticks ran late, or while inputs are refused."""
        new = self.new_refusals()
        if new:
            text = f"{text}; {new} input sample(s) refused, last good held"
        return bool(self.stats.late_ticks or new), text

    def intruder_lines(self, now_ns: int) -> list[str]:
        """One log line per publisher refused for the first time (ERROR: a second
        commander on the valve), once the graph has named it (or a second later)."""
        mine = self.commander.commander
        return [f"refused valve commands from {s.label()}: not the commander "
                f"({mine.label() if mine else 'none yet'}); counted, never applied"
                for s in self.commander.newly_heard(now_ns)]

    def commander_error(self, now_ns: int) -> str | None:
        """The report's ERROR text while another publisher's commands are refused."""
        error, text = self.commander.report(now_ns)
        return text if error else None

    def published(self, k: int, now_ns: int) -> None:
        """Sample k left (the latency of its answer is measured from here)."""
        self.answer_latency.published(k, now_ns)

    def new_refusals(self) -> int:
        """Input samples refused since the last call (a diagnostic's WARN)."""
        refused = self.valve_gate.rejected + self.road_gate.rejected
        new = refused - self._reported_rejections
        self._reported_rejections = refused
        return new

    def values(self, now_ns: int) -> dict[str, object]:
        """The /diagnostics values: counters, the gates' counts, latency, valve age."""
        out: dict[str, object] = {"delay_ticks": self.handshake.delay}
        out.update(self.stats.counters())
        out.update(self.valve_gate.summary("valve_"))
        if self.handshake.active:
            out.update(self.commander.values())
        out.update(self.road_gate.summary("road_"))
        out["valve_latency_samples"] = len(self.latency)
        if len(self.latency):
            out["valve_latency_last_ms"] = self.latency.last * 1e3
        if self.handshake.active and not self.lockstep:
            seen = self.answers.last_arrival_ns
            out["valve_age_ms"] = -1.0 if seen is None else (now_ns - seen) * 1e-6
        return out

    def summary(self, configuration: str, mode: str, samples: int, dt: float,
                wall_time_s: float,
                loop_span_ns: tuple[int, int] | None = None) -> RunSummary:
        p50, p99, p999 = self.latency.percentiles((50, 99, 99.9))
        n = len(self.latency)
        return RunSummary(configuration, mode, self.handshake.delay, samples,
                          self.handshake.n_steps + 1, dt, wall_time_s, self.stats, n,
                          self.latency.max if n else math.nan, p50, p99, p999,
                          self.valve_gate.rejected, self.road_gate.rejected,
                          loop_span_ns)
