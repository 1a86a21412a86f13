"""The plant node's run without ROS: wait for peers, settle, tick, report.

Why here and not in nodes/plant.py: when the plant may start (which
subscribers, which publisher, road sample 0), how long it waits, which
per-tick topics it sends, what a refused or undecodable input does, when a
run has failed and what /diagnostics and plant_stats.json say at the end are
decisions, tested with a fake clock and a scripted graph
(test/test_loop_plant_run.py). The node implements PlantIO over rclpy (its
publishers, the graph, the hot loop) and hands every input message over.

Per tick only topics someone reads are sent (docs/NODES.md, "Hot path"):
the subscriber counts are cached and looked at again every
LISTENERS_REFRESH_NS; a topic whose subscribers the plant waited for is
always sent, so a lockstep run stays complete for the readers it waited for.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any, Protocol

from ..model.params import Configuration, SuiteConfig, spec
from ..model.plant import PlantDivergedError, PlantSample
from ..model.safety import Verdict
from ..model.simulate import build_plant
from ..wire import ImuEncoder, PointStampedEncoder, decode_joint_state, decode_point_stamped
from ..wire_state import FluidPressureEncoder, JointStateArrayEncoder
from .commander import NameOf, name_matches
from .handshake import Handshake, LockstepLoop
from .inputs import PlantInputs
from .ports import LoopEnd, WaitOutcome, wait_until
from .realtime import RealtimeLoop

#: diagnostic_msgs/DiagnosticStatus levels (test_plant_wire.py checks them against rclpy's)
OK, WARN, ERROR = 0, 1, 2
#: the per-tick topics, in the order a tick sends them (the controller's input first)
ACCEL, ACTUATOR, STATE, DISP, PRESSURE = TOPICS = (
    "sprung_accel", "actuator_state", "suspension_state", "sprung_displacement",
    "air_spring_pressure")
#: the inputs (taken raw: wire decodes the stamp and the one value used)
ROAD_IN, VALVE_IN = INPUTS = ("road_height", "valve_voltage")
#: how often the per-tick topics' subscriber counts are looked at again
LISTENERS_REFRESH_NS = 50_000_000
#: while waiting for peers, the graph is looked at this often
WAIT_POLL_S = 0.05
#: settling looks at the stop flag this often
SETTLE_SLICE_S = 0.01
#: the final flush: how long each topic's samples may take to be acknowledged
FLUSH_TIMEOUT_S = 5.0

_FIELDS = PlantSample.field_names()  # suspension_state.name


class Logger(Protocol):
    """rclpy's node logger, or a test's list."""

    def info(self, message: str) -> Any: ...
    def warning(self, message: str) -> Any: ...
    def error(self, message: str) -> Any: ...


class PlantIO(Protocol):
    """What the run needs from the node: clock, waiting, publishers, graph, reports."""

    def now_ns(self) -> int:
        """The steady clock."""

    def spin(self, timeout: float) -> None:
        """Wait up to `timeout` s for input, handing it to on_road/on_valve (0: poll)."""

    def stopped(self) -> bool:
        """SIGINT/SIGTERM: leave."""

    def sender(self, topic: str) -> Callable[[bytes], None]:
        """The publish of one per-tick topic (TOPICS), taking CDR bytes."""

    def topic_name(self, topic: str) -> str:
        """The resolved name of a per-tick topic (for messages)."""

    def subscribers(self, topic: str) -> int:
        """Matched subscriptions of a per-tick topic."""

    def publish_clock(self, t_ns: int) -> None:
        """/clock at sim time t_ns."""

    def valve_publishers(self) -> int:
        """Matched publishers of valve_voltage."""

    def valve_names(self) -> Mapping[bytes, str]:
        """A fresh graph snapshot: GID -> node name of valve_voltage's publishers."""

    def report(self, final: bool) -> None:
        """Publish /diagnostics now (final: and wait until it is delivered)."""

    def acked(self, topic: str, timeout: float) -> bool:
        """Wait up to `timeout` s until every reader acknowledged the samples of `topic`."""


@dataclass(frozen=True)
class PlantSettings:
    """The plant node's own parameters: default, range, unit and doc of each.

    Why here: the run reads them, so what they mean is stated where they are
    used; nodes/plant.py declares exactly these (params.node_params).
    """

    clock_every: int = spec(10, 1, 1000, "ticks", "publish /clock every this many ticks")
    wait_state_subscribers: int = spec(
        1, 0, 100, doc="start only when suspension_state has this many subscribers "
        "(metrics, + recorder)")
    wait_accel_subscribers: int = spec(
        -1, -1, 100, doc="start only when sprung_accel has this many subscribers "
        "(-1: 1 if integrated, else 0)")
    wait_displacement_subscribers: int = spec(
        0, 0, 100, doc="start only when sprung_displacement has this many subscribers "
        "(rms_metrics with source sprung_topics, + recorder)")
    wait_pressure_subscribers: int = spec(
        0, 0, 100, doc="start only when air_spring_pressure has this many subscribers "
        "(1 with a recorder)")
    wait_actuator_subscribers: int = spec(
        0, 0, 100, doc="start only when actuator_state has this many subscribers (1 when "
        "the controller's law needs it, + 1 with a recorder)")
    wait_valve_publishers: int = spec(
        1, 1, 100, doc="integrated: start only when the valve_voltage reader has matched "
        "this many publishers, on its own side of the match (a command from a writer it "
        "has not matched yet is dropped until that writer's next heartbeat); 2 where a "
        "second publisher must be heard from the first sample, e.g. a test's intruder")
    wait_timeout: float = spec(30.0, 0.0, 3600.0, "s",
                               "give up when the loop's peers do not appear")
    stall_timeout: float = spec(10.0, 0.0, 3600.0, "s",
                                "lockstep: error out when road or valve sample k does not come")
    answer_window: float = spec(
        0.0008, 0.0, 0.1, "s", "realtime: how long after its tick the plant waits for the "
        "answer that tick needs before stepping with the last voltage held")
    tick_spin_us: int = spec(
        0, 0, 1000, "us", "realtime: wait for each tick asleep until this long before it, "
        "then on the clock alone (a busy-wait: the thread stays on its CPU, at the cost of "
        "this much CPU a tick); 0: asleep all the way")
    settle_time: float = spec(0.5, 0.0, 60.0, "s", "realtime: wait this long after the "
                              "peers appeared before the first tick")
    stats_path: str = spec("", doc="write timing statistics as JSON here at exit")
    frame_id: str = spec("sprung_mass", doc="header.frame_id of the published samples")
    max_abs_valve_voltage: float = spec(
        1000.0, 1e-3, 1e9, "V", "valve_voltage beyond this is refused (last good held)")
    max_abs_road_height: float = spec(
        2.0, 1e-3, 1e3, "m", "road_height beyond this is refused (last good held)")
    commander_node: str = spec(
        "", doc="valve_voltage is obeyed from one publisher only: this node's (a name, or "
        "/ns/name); empty: the first publisher heard (docs/HIL.md)")


class Outcome(Enum):
    FINISHED = "finished"  # every sample sent (or stopped while running: those sent delivered)
    STOPPED = "stopped"    # asked to stop before the run started
    FAILED = "failed"      # gave up waiting for peers, lockstep stalled, or the plant diverged
    PAUSED = "paused"      # held (the node deactivated): run() again resumes where it stopped


class SampleEncoders:
    """The plant's per-tick messages as CDR bytes, from one PlantSample.

    Each gives what the node published as message objects before (same
    fields, frame_id and names); test_plant_wire.py checks that rclpy
    deserializes them to exactly those messages.
    """

    def __init__(self, frame_id: str) -> None:
        self.accel = ImuEncoder(frame_id)
        self.displacement = PointStampedEncoder(frame_id)
        self.pressure = FluidPressureEncoder(frame_id)
        self.state = JointStateArrayEncoder(frame_id, _FIELDS, len(_FIELDS))
        self.actuator = JointStateArrayEncoder(frame_id, ("suspension_actuator",), 1, 1, 1)

    def actuator_bytes(self, sec: int, nanosec: int, s: PlantSample) -> bytes:
        """position z2 - z1 (m), velocity of that (m/s), effort Sp*dP (N)."""
        return self.actuator.encode(sec, nanosec, (
            s.suspension_travel, s.unsprung_velocity - s.sprung_velocity, s.actuator_force))

    def state_bytes(self, sec: int, nanosec: int, s: PlantSample) -> bytes:
        return self.state.encode(sec, nanosec, s.values())


class Listeners:
    """Which per-tick topics go out: waited-for ones always, the others if subscribed.

    Why cached: a subscription count takes a lock and walks the matched
    readers; once every `every_ns` is enough for a reader that joins late (it
    misses at most that much), never per tick. Every topic is sent until the
    first refresh.
    """

    def __init__(self, waited: Mapping[str, int], count: Callable[[str], int],
                 every_ns: int = LISTENERS_REFRESH_NS) -> None:
        unknown = set(waited) - set(TOPICS)
        if unknown:
            raise ValueError(f"waited: {sorted(unknown)!r} are not per-tick topics {TOPICS}")
        self.waited = {t: waited.get(t, 0) > 0 for t in TOPICS}
        self.count = count
        self.every_ns = every_ns
        self.next_ns = 0
        self.accel = self.actuator = self.state = self.disp = self.pressure = True

    def due(self, now_ns: int) -> bool:
        return now_ns >= self.next_ns

    def refresh(self, now_ns: int) -> None:
        self.next_ns = now_ns + self.every_ns
        w, count = self.waited, self.count
        self.accel, self.actuator, self.state, self.disp, self.pressure = (
            w[t] or count(t) > 0 for t in TOPICS)


class PlantRun:
    """One plant run: inputs judged and stored, peers waited for, the loop, the reports."""

    def __init__(self, cfg: SuiteConfig, settings: PlantSettings, io: PlantIO, log: Logger,
                 name_of: NameOf | None = None) -> None:
        """ValueError names a bad setting (the node reports it as a parameter error)."""
        run = cfg.run
        self.cfg, self.settings, self.io, self.log = cfg, settings, io, log
        self.plant = build_plant(cfg)
        self.active = cfg.configuration is Configuration.INTEGRATED
        self.lockstep = run.mode == "lockstep"
        self.N = cfg.n_steps
        self.dt_ns = int(round(run.dt * 1e9))
        self.handshake = Handshake(self.N, run.delay_ticks, self.active)
        self.inputs = PlantInputs(self.handshake, self.lockstep, settings.max_abs_valve_voltage,
                                  settings.max_abs_road_height, settings.commander_node,
                                  name_of)
        self.loop: LockstepLoop | RealtimeLoop | None = None
        self.wall = math.nan
        self.loop_span_ns: tuple[int, int] | None = None  # the loop's start, end (steady clock)
        self.state_text = "waiting for peers"
        self.level = OK
        self.road_undecodable = 0  # road_height messages that were not a PointStamped
        self.valve_undecodable = 0  # valve_voltage messages that were not a JointState
        s = settings
        accel = s.wait_accel_subscribers if s.wait_accel_subscribers >= 0 else int(self.active)
        self.waited = {ACCEL: accel, ACTUATOR: s.wait_actuator_subscribers,
                       STATE: s.wait_state_subscribers, DISP: s.wait_displacement_subscribers,
                       PRESSURE: s.wait_pressure_subscribers}
        self.listeners = Listeners(self.waited, io.subscribers)
        self.enc = SampleEncoders(settings.frame_id)
        self._send = {t: io.sender(t) for t in TOPICS}
        self._clock_every = settings.clock_every
        # the LoopIO the loops see (self): the node's clock and waiting, this run's publish
        self.now_ns, self.spin = io.now_ns, io.spin
        #: the node is not active: the loop stops before its next tick and run() says PAUSED
        self.hold = False
        self._wall_ns = 0  # the loop's running time over its active spans

    def stopped(self) -> bool:
        """Leave the loop: a stop (SIGINT/SIGTERM), or held (the node is not active)."""
        return self.hold or self.io.stopped()

    @property
    def waited_inputs(self) -> tuple[str, ...]:
        """The inputs whose publisher lockstep waits for before subscribing.

        valve_voltage only when the plant obeys it (integrated); otherwise it is
        still heard, to count the commands ignored, but nothing waits for it.
        """
        return INPUTS if self.active else (ROAD_IN,)

    @property
    def k(self) -> int:
        """The sample being handled (N+1 when finished)."""
        return self.loop.k if self.loop is not None else 0

    def describe(self) -> str:
        hs = self.handshake
        return (f"{self.cfg.configuration.value} plant, {self.cfg.run.mode}, {self.N + 1} "
                f"samples of dt={self.cfg.run.dt:g} s, {self.plant.substeps} RK4 sub-steps, "
                f"actuation delay d={hs.delay}")

    # -- inputs -------------------------------------------------------------
    def _refused(self, what: str, k: int, value: float, verdict: Verdict | None,
                 now_ns: int) -> None:
        line = self.inputs.refusal_message(what, k, value, verdict, now_ns)
        if line is not None:
            self.log.warning(line)

    def _index(self, sec: int, nanosec: int) -> int:
        """Sample index of a stamp k*dt (rounded, as nodes/stamps.index_of)."""
        return (sec * 1_000_000_000 + nanosec + self.dt_ns // 2) // self.dt_ns

    def on_road(self, data: bytes) -> None:
        """A road_height message (CDR; only its stamp and point.z are read)."""
        now = self.io.now_ns()
        try:
            sec, nanosec, h = decode_point_stamped(data)
        except ValueError as exc:  # not a PointStamped we can read: a refused road sample
            verdict = self.inputs.road_gate.offer(math.nan, None, now)
            self._refused("road", -1, math.nan, verdict, now)
            if self.road_undecodable == 0:
                self.log.warning(f"road_height: undecodable sample refused ({exc})")
            self.road_undecodable += 1
            return
        k = self._index(sec, nanosec)
        self._refused("road", k, h, self.inputs.offer_road(k, h, now), now)

    def on_valve(self, data: bytes, sender: bytes | None = None) -> None:
        """A valve_voltage message (CDR; stamp and effort[0] read) from publisher `sender`
        (its GID; None: unknown)."""
        try:
            sec, nanosec, u = decode_joint_state(data)
        except ValueError as exc:  # not a JointState: counted and logged once, never applied
            if self.valve_undecodable == 0:
                self.log.warning(f"valve_voltage: undecodable command ignored ({exc})")
            self.valve_undecodable += 1
            return
        self.on_valve_command(self._index(sec, nanosec), u, sender)

    def on_valve_command(self, k: int, u: float, sender: bytes | None = None) -> None:
        """The answer `u` to sample k from publisher `sender`."""
        now = self.io.now_ns()
        verdict = self.inputs.offer_valve(k, u, now, sender)
        if verdict is None:  # ignored (passive) or not the commander's
            for line in self.inputs.intruder_lines(now):
                self.log.error(line)
            return
        self._refused("valve", k, u, verdict, now)

    # -- outputs ------------------------------------------------------------
    def publish(self, k: int, s: PlantSample) -> None:
        """Sample k on the topics that are read, the controller's first; /clock every clock_every.

        actuator_state goes out before sprung_accel: in realtime the controller
        answers sprung_accel k on arrival with the newest actuator_state it has
        (loop/pairing.py), so sent second it was nearly always k - 1's, a
        reading one tick older than the model's (random 60 s: max |z1| +10 to
        +21 % off the offline prediction with the skyhook law).
        """
        sec, nanosec = divmod(k * self.dt_ns, 1_000_000_000)
        enc, out, send = self.enc, self.listeners, self._send
        if out.actuator:  # first: the laws that need it pair it with sprung_accel k
            send[ACTUATOR](enc.actuator_bytes(sec, nanosec, s))
        if out.accel:  # then the sample the controller answers
            send[ACCEL](enc.accel.encode(sec, nanosec, s.sprung_accel))
        now = self.io.now_ns()
        self.inputs.published(k, now)
        if now >= out.next_ns:
            out.refresh(now)
        if out.state:
            send[STATE](enc.state_bytes(sec, nanosec, s))
        if out.disp:
            send[DISP](enc.displacement.encode(sec, nanosec, s.sprung_displacement))
        if out.pressure:
            send[PRESSURE](enc.pressure.encode(sec, nanosec, s.air_spring_pressure))
        if k % self._clock_every == 0 or k == self.N:
            self.io.publish_clock(k * self.dt_ns)

    # -- the run --------------------------------------------------------------
    def run(self) -> Outcome:
        """Wait for the peers, run the loop, say how it ended (logged and reported).

        Held (`hold`, the node deactivated) it returns PAUSED: the plant keeps
        its state at the sample it stopped at, and a later run() resumes there
        (the peers are not waited for again).
        """
        try:
            if self.loop is None:
                if not self.wait_peers():
                    if self.level == ERROR:
                        return Outcome.FAILED
                    return self._paused() if self.hold and not self.io.stopped() \
                        else Outcome.STOPPED
                self._make_loop()
            return self._run_loop()
        except PlantDivergedError as exc:
            self.level, self.state_text = ERROR, f"diverged: {exc}"
            self.log.error(f"plant diverged at sample {self.k}: {exc}; stopping")
            self.io.report(True)
            return Outcome.FAILED

    def _make_loop(self) -> None:
        inp, s = self.inputs, self.settings
        if self.lockstep:
            self.loop = LockstepLoop(self.plant, self, self.handshake, inp.road, inp.answers,
                                     int(s.stall_timeout * 1e9), self.cfg.run.dt)
        else:
            self.loop = RealtimeLoop(self.plant, self, self.handshake, inp.road, inp.answers,
                                     self.dt_ns, int(s.answer_window * 1e9), inp.stats,
                                     spin_ns=s.tick_spin_us * 1000)

    def _paused(self) -> Outcome:
        self.state_text = (f"inactive: holding sample {self.k} "
                           f"(t={self.k * self.cfg.run.dt:.3f} s), not stepping")
        return Outcome.PAUSED

    def _run_loop(self) -> Outcome:
        io = self.io
        assert self.loop is not None
        self.state_text = "running"
        t0 = io.now_ns()
        end = self.loop.run()
        t1 = io.now_ns()
        self._wall_ns += t1 - t0
        start = t0 if self.loop_span_ns is None else self.loop_span_ns[0]
        self.wall, self.loop_span_ns = self._wall_ns * 1e-9, (start, t1)
        if end is LoopEnd.STOPPED and self.hold and not io.stopped():
            return self._paused()
        if end is LoopEnd.STALLED:
            self._fail(self.loop.stall_message)
            return Outcome.FAILED
        self.state_text = "finished"  # (also when stopped: the samples sent are delivered)
        self.flush()
        io.report(True)
        return Outcome.FINISHED

    def flush(self) -> None:
        """Wait (bounded) until every reader acknowledged every sample; logs how long.

        A reader acknowledges on a heartbeat; the plant's writers send one
        every 50 ms (nodes/dds_transport.HEARTBEAT_PROFILE), so this ends
        within about that; FLUSH_TIMEOUT_S per topic when a reader is gone.
        """
        took = []
        for topic in TOPICS:
            t0 = self.io.now_ns()
            acked = self.io.acked(topic, FLUSH_TIMEOUT_S)
            seconds = (self.io.now_ns() - t0) * 1e-9
            took.append(f"{topic} {seconds:.3f} s{'' if acked else ' (not acked)'}")
        self.log.info("final flush: " + ", ".join(took))

    def _fail(self, message: str) -> None:
        self.level, self.state_text = ERROR, message
        self.log.error(message)
        self.io.report(False)

    def missing_peers(self) -> list[str]:
        """What the loop still lacks to close (empty: it can start)."""
        io = self.io
        missing = [f"{need} {io.topic_name(t).lstrip('/')} subscriber(s) ({who})"
                   for t, who in ((ACCEL, "pi_controller"),
                                  (ACTUATOR, "pi_controller's law, recorder"),
                                  (STATE, "rms_metrics"), (DISP, "rms_metrics on sprung topics, recorder"),
                                  (PRESSURE, "recorder"))
                   if io.subscribers(t) < (need := self.waited[t])]
        if not self.inputs.road.has(0):
            missing.append("road_height sample 0 (road_profile)")
        commander = self.settings.commander_node  # in the graph before the first command
        valves = self.settings.wait_valve_publishers
        if self.active and io.valve_publishers() < valves:
            missing.append("a valve_voltage publisher (pi_controller)" if valves == 1 else
                           f"{valves} valve_voltage publishers matched by our reader "
                           f"(pi_controller, +{valves - 1}; wait_valve_publishers)")
        elif self.active and commander and not any(
                name_matches(n, commander) for n in io.valve_names().values()):
            missing.append(f"valve_voltage publisher node {commander} (commander_node)")
        return missing

    def wait_peers(self) -> bool:
        """Start only when the loop can close: subscribers matched, road sample 0 here;
        False: stopped, or gave up after wait_timeout (ERROR, reported)."""
        io = self.io
        deadline = io.now_ns() + int(self.settings.wait_timeout * 1e9)
        while not self.stopped():
            missing = self.missing_peers()
            if not missing:
                return self._settle()
            self.state_text = "waiting for " + ", ".join(missing)
            if io.now_ns() > deadline:
                self._fail("gave up waiting for " + ", ".join(missing))
                return False
            io.spin(WAIT_POLL_S)
        return False

    def _settle(self) -> bool:
        """Realtime: let discovery finish on the peers' side too before the clock starts.

        Why: a subscription count says our writer matched their reader, not
        that their reader matched our writer; samples sent in between arrive
        only after the reliability repair, ~150 ms late (measured). Lockstep
        needs none: its readers subscribe once our writer exists.
        """
        if self.lockstep:
            return True
        io = self.io
        until = io.now_ns() + int(self.settings.settle_time * 1e9)
        outcome, _ = wait_until(lambda: False, until, io.now_ns, io.spin, self.stopped,
                                SETTLE_SLICE_S)
        return outcome is not WaitOutcome.STOPPED

    # -- reporting ------------------------------------------------------------
    def status(self) -> tuple[int, str, dict[str, object]]:
        """The /diagnostics report: level, text, values (logs a commander change)."""
        inputs, now = self.inputs, self.io.now_ns()
        warn, text = inputs.health(self.state_text)
        level = WARN if warn and self.level == OK else self.level
        rule = inputs.commander
        if self.active and (rule.commander is not None or rule.intruders):
            if rule.graph(self.io.valve_names(), now):  # names, and a commander gone
                self.log.warning("valve commander left the graph: the next "
                                 "valve_voltage publisher heard takes over")
        for line in inputs.intruder_lines(now):  # one the graph named meanwhile
            self.log.error(line)
        intruders = inputs.commander_error(now) if self.active else None
        if intruders is not None and self.level != ERROR:
            level, text = ERROR, f"{text}; {intruders}"
        values: dict[str, object] = {"sample": self.k, "sim_time": self.k * self.cfg.run.dt}
        values.update(inputs.values(now))
        if self.valve_undecodable:
            values["undecodable_valve_voltage"] = self.valve_undecodable
        return level, text if self.level == OK else self.state_text, values

    def summary(self) -> dict[str, Any]:
        """plant_stats.json's content (logs the summary line)."""
        run = self.cfg.run
        summary = self.inputs.summary(self.cfg.configuration.value, run.mode,
                                      min(self.k, self.N + 1), run.dt, self.wall,
                                      self.loop_span_ns)
        self.log.info(summary.summary_line())
        return summary.as_dict()

    def write_stats(self, extra: Mapping[str, Any] | None = None) -> None:
        """The summary line, and plant_stats.json where stats_path says (an error logged),
        with `extra` added (the node's: the scheduling its process got)."""
        stats = {**self.summary(), **(extra or {})}
        path = self.settings.stats_path
        if path:
            try:
                Path(path).write_text(json.dumps(stats, indent=2, allow_nan=True) + "\n")
            except OSError as exc:
                self.log.error(f"stats_path {path!r}: cannot write: {exc.strerror}")


__all__ = ["ERROR", "FLUSH_TIMEOUT_S", "INPUTS", "OK", "ROAD_IN", "TOPICS", "VALVE_IN", "WARN",
           "Listeners", "Logger", "Outcome", "PlantIO", "PlantRun", "PlantSettings",
           "SampleEncoders"]
