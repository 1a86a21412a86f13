"""loop.plant_run.PlantRun on a fake clock and a scripted graph: the plant node's run, no DDS.

The fake IO is the node: its clock moves when the run spins, the graph
(subscriber counts, valve publishers and their names) changes at scripted
times, and every byte the run sends is kept per topic. The controller, where
there is one, is the model's own law answering each sprung_accel after a
scripted latency, so a lockstep run can be held against model.simulate to
the bit.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import pytest

from loop_fakes import MS, US, FakeIO
from pneumatic_suspension_ros.loop.plant_run import (
    ACCEL,
    ACTUATOR,
    DISP,
    ERROR,
    FLUSH_TIMEOUT_S,
    INPUTS,
    LISTENERS_REFRESH_NS,
    OK,
    PRESSURE,
    STATE,
    TOPICS,
    WARN,
    Listeners,
    Outcome,
    PlantRun,
    PlantSettings,
    ROAD_IN,
)
from pneumatic_suspension_ros.model.laws import make_law
from pneumatic_suspension_ros.model.paper import paper_suite_config
from pneumatic_suspension_ros.model.params import SuiteConfig
from pneumatic_suspension_ros.model.plant import PlantDivergedError, PlantSample
from pneumatic_suspension_ros.model.road import make_road
from pneumatic_suspension_ros.model.simulate import run_closed_loop, sensor_reading
from pneumatic_suspension_ros.wire import (
    JointStateEncoder,
    PointStampedEncoder,
    decode_imu,
    decode_point_stamped,
)

SETTINGS = PlantSettings()  # the node's defaults
GID = bytes(range(16))
INTRUDER = bytes(range(16, 32))
ROAD = PointStampedEncoder("road")


@dataclass
class Log:
    lines: list[tuple[str, str]] = field(default_factory=list)

    def info(self, message: str) -> None:
        self.lines.append(("info", message))

    def warning(self, message: str) -> None:
        self.lines.append(("warning", message))

    def error(self, message: str) -> None:
        self.lines.append(("error", message))

    def of(self, level: str) -> list[str]:
        return [m for lv, m in self.lines if lv == level]


@dataclass
class FakePlantIO(FakeIO):
    """FakeIO plus the node's publishers, graph and reports."""

    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(TOPICS, 0))
    valve_pubs: int = 0
    names: dict[bytes, str] = field(default_factory=dict)
    sent: dict[str, list[bytes]] = field(default_factory=lambda: {t: [] for t in TOPICS})
    #: called with (topic, bytes) after each send (the tests' controller)
    on_send: Callable[[str, bytes], None] | None = None
    clocks: list[int] = field(default_factory=list)
    reports: list[bool] = field(default_factory=list)
    #: acked(topic, timeout) calls, and how long each takes / whether it succeeds
    acks: list[tuple[str, float]] = field(default_factory=list)
    ack_ns: Mapping[str, int] = field(default_factory=dict)
    not_acked: frozenset[str] = frozenset()
    count_calls: int = 0

    def sender(self, topic: str) -> Callable[[bytes], None]:
        def send(data: bytes) -> None:
            self.sent[topic].append(data)
            if self.on_send is not None:
                self.on_send(topic, data)
        return send

    def topic_name(self, topic: str) -> str:
        return f"/car/{topic}"

    def subscribers(self, topic: str) -> int:
        self.count_calls += 1
        return self.counts[topic]

    def publish_clock(self, t_ns: int) -> None:
        self.clocks.append(t_ns)

    def valve_publishers(self) -> int:
        return self.valve_pubs

    def valve_names(self) -> Mapping[bytes, str]:
        return dict(self.names)

    def report(self, final: bool) -> None:
        self.reports.append(final)

    def acked(self, topic: str, timeout: float) -> bool:
        self.acks.append((topic, timeout))
        self.t_ns += self.ack_ns.get(topic, 0)
        return topic not in self.not_acked

    def peers_at(self, t_ns: int, *, accel: int = 1, state: int = 1, valve: int = 1,
                 names: Mapping[bytes, str] | None = None) -> None:
        """The controller and the metrics node appear at t_ns."""
        def appear() -> None:
            self.counts[ACCEL], self.counts[STATE], self.valve_pubs = accel, state, valve
            self.names.update(names or {GID: "/car/pi_controller"})
        self.at(t_ns, appear)


def road_bytes(k: int, h: float, dt_ns: int = MS) -> bytes:
    return ROAD.encode(*divmod(k * dt_ns, 1_000_000_000), h)


def short(case: str, configuration: str, duration: float, **run: Any) -> SuiteConfig:
    cfg = paper_suite_config(case, configuration)
    return cfg.replace(run=cfg.run.replace(duration=duration, **run))


def make(cfg: SuiteConfig, **settings: Any) -> tuple[PlantRun, FakePlantIO, Log]:
    io, log = FakePlantIO(), Log()
    run = PlantRun(cfg, replace(SETTINGS, **settings), io, log,
                   name_of=lambda gid: io.names.get(gid))
    return run, io, log


def feed_road(run: PlantRun, io: FakePlantIO, cfg: SuiteConfig, t0_ns: int = 0,
              every_ns: int = 10 * US) -> None:
    """The road profile's samples, one every `every_ns` from t0 (ahead of the plant)."""
    road = make_road(cfg.road, cfg.run.dt, cfg.run.duration)
    for k in range(cfg.n_steps + 1):
        io.at(t0_ns + k * every_ns, lambda k=k: run.on_road(road_bytes(k, road.height_at(k))))


class RecordingPlantProxy:
    """The run's own plant, remembering its last sample (what a controller would read)."""

    def __init__(self, plant: Any) -> None:
        self.plant, self.last = plant, None
        self.substeps = plant.substeps

    def sample(self, h: float) -> PlantSample:
        self.last = self.plant.sample(h)
        return self.last

    def step(self, u: float, h: float) -> None:
        self.plant.step(u, h)


def with_controller(run: PlantRun, io: FakePlantIO, cfg: SuiteConfig,
                    latency_ns: Callable[[int], int | None] = lambda k: 200 * US,
                    gid: bytes = GID) -> None:
    """The model's law answers each sprung_accel k after latency_ns(k) (None: never)."""
    law = make_law(cfg.controller, cfg.run.dt)
    proxy = RecordingPlantProxy(run.plant)
    run.plant = proxy

    def on_send(topic: str, data: bytes) -> None:
        if topic != ACCEL:
            return
        sec, nanosec, _a = decode_imu(data)
        k = (sec * 1_000_000_000 + nanosec) // MS
        u = law.update(sensor_reading(proxy.last))
        lat = latency_ns(k)
        if lat is not None:
            io.at(io.t_ns + lat, lambda: run.on_valve_command(k, u, gid))

    io.on_send = on_send


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


# -- lockstep: the offline core to the bit ------------------------------------------
@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("configuration", ["passive", "integrated"])
def test_lockstep_run_equals_the_offline_core_to_the_bit(configuration: str, delay: int) -> None:
    cfg = short("step", configuration, 0.4, actuation_delay_ticks=delay)
    # a recorder: every topic sent
    run, io, log = make(cfg, wait_displacement_subscribers=1, wait_pressure_subscribers=1)
    io.peers_at(3 * MS)
    io.at(3 * MS, lambda: io.counts.update({DISP: 1, PRESSURE: 1}))
    feed_road(run, io, cfg, t0_ns=1 * MS)
    with_controller(run, io, cfg)
    assert run.run() is Outcome.FINISHED
    offline = run_closed_loop(cfg).series
    n = cfg.n_steps + 1
    disp = [decode_point_stamped(b)[2] for b in io.sent[DISP]]
    accel = [decode_imu(b)[2] for b in io.sent[ACCEL]]
    assert len(disp) == n == len(accel) == len(io.sent[STATE]) == len(io.sent[PRESSURE])
    assert [bits(x) for x in disp] == [bits(x) for x in offline["sprung_displacement"]]
    assert [bits(x) for x in accel] == [bits(x) for x in offline["sprung_accel"]]
    # /clock every 10th sample and at the last one; the final report delivered
    assert io.clocks == [k * MS for k in range(0, n, 10)] + ([cfg.n_steps * MS]
                                                           if cfg.n_steps % 10 else [])
    assert io.reports == [True] and io.acks == [(t, FLUSH_TIMEOUT_S) for t in TOPICS]
    assert run.k == n and run.state_text == "finished" and not log.of("error")


def test_each_actuator_state_goes_out_before_its_sprung_accel() -> None:
    """In realtime the controller answers sprung_accel k on arrival with the newest
    actuator_state it has: sent after it, that reading was k - 1's (60 s random runs
    missed the offline max |z1| by up to +307 %)."""
    cfg = short("step", "integrated", 0.05, actuation_delay_ticks=1)
    run, io, log = make(cfg, wait_actuator_subscribers=1)
    io.peers_at(0)
    io.at(0, lambda: io.counts.update({ACTUATOR: 1}))
    feed_road(run, io, cfg)
    with_controller(run, io, cfg)
    answer = io.on_send
    order: list[tuple[str, int]] = []

    def record(topic: str, data: bytes) -> None:
        if topic in (ACCEL, ACTUATOR):
            sec, nanosec = struct.unpack_from("<iI", data, 4)
            order.append((topic, (sec * 1_000_000_000 + nanosec) // MS))
        if answer is not None:
            answer(topic, data)

    io.on_send = record
    assert run.run() is Outcome.FINISHED
    n = cfg.n_steps + 1
    assert order == [pair for k in range(n) for pair in ((ACTUATOR, k), (ACCEL, k))]


def test_lockstep_waits_for_each_answer_and_stalls_when_one_never_comes() -> None:
    cfg = short("step", "integrated", 0.1, actuation_delay_ticks=1)
    run, io, log = make(cfg, stall_timeout=0.5)
    io.peers_at(0)
    feed_road(run, io, cfg)
    with_controller(run, io, cfg, latency_ns=lambda k: None if k == 42 else 100 * US)
    assert run.run() is Outcome.FAILED
    # tick 43 needs the answer to 42: sample 43 went out, 44 never did
    assert len(io.sent[ACCEL]) == 44 and run.k == 43
    assert log.of("error") == ["lockstep stalled: no valve_voltage for sample 42 "
                               "(t=0.042 s) within 0.5 s"]
    assert run.level == ERROR and io.reports == [False] and io.acks == []


# -- waiting for peers --------------------------------------------------------------
def test_waits_for_every_peer_then_starts_and_names_what_is_missing() -> None:
    cfg = short("step", "integrated", 0.02)
    run, io, log = make(cfg, wait_displacement_subscribers=1, wait_pressure_subscribers=1)
    seen: list[str] = []
    io.at(0, lambda: seen.append(run.state_text))
    io.peers_at(200 * MS)
    io.at(250 * MS, lambda: seen.append(run.state_text))
    io.at(300 * MS, lambda: io.counts.update({DISP: 1, PRESSURE: 1}))
    feed_road(run, io, cfg, t0_ns=400 * MS)
    with_controller(run, io, cfg)
    assert run.run() is Outcome.FINISHED
    assert seen[0] == ("waiting for 1 car/sprung_accel subscriber(s) (pi_controller), "
                       "1 car/suspension_state subscriber(s) (rms_metrics), "
                       "1 car/sprung_displacement subscriber(s) (rms_metrics on sprung topics, recorder), "
                       "1 car/air_spring_pressure subscriber(s) (recorder), "
                       "road_height sample 0 (road_profile), "
                       "a valve_voltage publisher (pi_controller)")
    assert seen[1] == ("waiting for 1 car/sprung_displacement subscriber(s) "
                       "(rms_metrics on sprung topics, recorder), "
                       "1 car/air_spring_pressure subscriber(s) (recorder), "
                       "road_height sample 0 (road_profile)")
    assert len(io.sent[ACCEL]) == cfg.n_steps + 1 and not log.of("error")


def test_waits_for_every_valve_publisher_its_reader_must_match() -> None:
    cfg = short("step", "integrated", 0.02)
    run, io, log = make(cfg, wait_valve_publishers=2)
    feed_road(run, io, cfg)
    io.counts.update({ACCEL: 1, STATE: 1})
    io.valve_pubs = 1  # the controller's writer only: the second one is not matched yet
    seen: list[str] = []
    io.at(100 * MS, lambda: seen.append(run.state_text))
    io.at(200 * MS, lambda: setattr(io, "valve_pubs", 2))
    with_controller(run, io, cfg)
    assert run.run() is Outcome.FINISHED
    assert seen == ["waiting for 2 valve_voltage publishers matched by our reader "
                    "(pi_controller, +1; wait_valve_publishers)"]
    assert io.t_ns >= 200 * MS and len(io.sent[ACCEL]) == cfg.n_steps + 1


def test_gives_up_after_wait_timeout_with_an_error_naming_the_missing() -> None:
    cfg = short("step", "integrated", 0.02)
    run, io, log = make(cfg, wait_timeout=0.3)
    io.at(0, lambda: run.on_road(road_bytes(0, 0.0)))
    assert run.run() is Outcome.FAILED
    assert log.of("error") == ["gave up waiting for 1 car/sprung_accel subscriber(s) "
                               "(pi_controller), 1 car/suspension_state subscriber(s) "
                               "(rms_metrics), a valve_voltage publisher (pi_controller)"]
    assert 300 * MS < io.t_ns <= 300 * MS + 50 * MS  # polled every 50 ms
    assert run.level == ERROR and io.reports == [False] and io.sent[ACCEL] == []
    level, text, _ = run.status()
    assert level == ERROR and text.startswith("gave up waiting for")


def test_a_named_commander_must_be_in_the_graph_before_the_start() -> None:
    cfg = short("step", "integrated", 0.01)
    run, io, log = make(cfg, commander_node="pi_controller", wait_timeout=1.0)
    io.peers_at(0, names={INTRUDER: "/car/bag_player"})
    io.at(0, lambda: run.on_road(road_bytes(0, 0.0)))
    assert run.run() is Outcome.FAILED
    assert log.of("error") == ["gave up waiting for valve_voltage publisher node "
                               "pi_controller (commander_node)"]


def test_stopped_while_waiting_is_not_an_error() -> None:
    cfg = short("step", "passive", 0.01)
    run, io, log = make(cfg)
    io.stop_at_ns = 120 * MS
    assert run.run() is Outcome.STOPPED
    assert run.level == OK and io.reports == [] and not log.of("error")


def test_realtime_settles_before_the_first_tick() -> None:
    cfg = short("step", "integrated", 0.02, mode="realtime")
    run, io, _ = make(cfg, settle_time=0.25)
    io.peers_at(100 * MS)
    feed_road(run, io, cfg, t0_ns=0, every_ns=1)
    with_controller(run, io, cfg, latency_ns=lambda k: 300 * US)
    first: list[int] = []
    io.on_send, controller = None, io.on_send

    def on_send(topic: str, data: bytes) -> None:
        if not first:
            first.append(io.t_ns)
        assert controller is not None
        controller(topic, data)

    io.on_send = on_send
    assert run.run() is Outcome.FINISHED
    # peers seen at 100 ms, 250 ms of settling, then tick 0
    assert first == [350 * MS]
    st = run.inputs.stats
    # d = 1: ticks 1 .. N-1 apply the answer to the sample before, every one on time
    assert st.answers_on_time == cfg.n_steps - 1 and st.late_answers == 0 and st.drift_ns == 0


# -- which topics go out ------------------------------------------------------------
def test_listeners_waited_topics_always_others_only_when_subscribed() -> None:
    counts = dict.fromkeys(TOPICS, 0)
    out = Listeners({ACCEL: 1, STATE: 0}, counts.__getitem__)
    assert (out.accel, out.actuator, out.state, out.disp, out.pressure) == (True,) * 5
    assert out.due(0)
    out.refresh(0)
    assert (out.accel, out.actuator, out.state, out.disp, out.pressure) == (
        True, False, False, False, False)
    counts[DISP] = 1
    assert not out.due(LISTENERS_REFRESH_NS - 1) and out.due(LISTENERS_REFRESH_NS)
    out.refresh(LISTENERS_REFRESH_NS)
    assert out.disp and not out.pressure
    with pytest.raises(ValueError, match="'rig_state'"):
        Listeners({"rig_state": 1}, counts.__getitem__)


def test_a_late_reader_gets_samples_from_the_next_refresh_on() -> None:
    cfg = short("step", "integrated", 0.3, mode="realtime")
    run, io, _ = make(cfg, settle_time=0.0)
    io.peers_at(0)
    feed_road(run, io, cfg, every_ns=1)
    with_controller(run, io, cfg)
    io.at(120 * MS, lambda: io.counts.update({ACTUATOR: 1}))
    assert run.run() is Outcome.FINISHED
    n = cfg.n_steps + 1
    assert len(io.sent[ACCEL]) == n and len(io.sent[STATE]) == n  # waited for
    # tick 0 refreshes right after its sprung_accel: no reader, nothing sent
    assert io.sent[DISP] == [] and io.sent[PRESSURE] == []
    # the reader joined at 120 ms: counted at the refresh of tick 150 (0, 50, 100, 150 ms)
    assert len(io.sent[ACTUATOR]) == n - 150
    # two looks at all five while waiting for peers, then per refresh (never per tick)
    # only at the three not waited for
    assert io.count_calls == 5 * 2 + 3 * len(range(0, n, 50))


# -- inputs ---------------------------------------------------------------------------
def test_undecodable_and_out_of_range_road_samples_are_refused_and_logged_once() -> None:
    cfg = short("step", "passive", 0.01)
    run, io, log = make(cfg)
    run.on_road(b"\x00\x01\x00\x00garbage")
    run.on_road(b"")
    run.on_road(road_bytes(0, 5.0))  # beyond max_abs_road_height 2 m: last good (0) held
    assert run.road_undecodable == 2 and run.inputs.road_gate.rejected == 3
    assert run.inputs.road.has(0)
    warnings = log.of("warning")
    assert len([w for w in warnings if w.startswith("road_height: undecodable")]) == 1
    assert len([w for w in warnings if w.startswith("refused road sample")]) == 1
    level, text, values = run.status()
    assert level == WARN and "3 input sample(s) refused" in text
    assert values["road_rejected"] == 3


def test_an_intruder_is_refused_counted_and_named_in_an_error() -> None:
    cfg = short("step", "integrated", 0.01)
    run, io, log = make(cfg)
    io.names.update({GID: "/car/pi_controller", INTRUDER: "/car/stray"})
    run.on_valve_command(0, 1.5, GID)
    run.on_valve_command(0, 9.0, INTRUDER)
    run.on_valve_command(1, 9.0, INTRUDER)
    assert run.inputs.stats.intruder_voltages == 2
    assert log.of("error") == ["refused valve commands from /car/stray: not the commander "
                               "(/car/pi_controller); counted, never applied"]
    level, text, values = run.status()
    assert level == ERROR and "/car/stray (2 refused)" in text
    assert values["commander"] == "/car/pi_controller" and values["commander_refused"] == 2


def test_valve_bytes_are_decoded_and_undecodable_ones_counted_and_logged_once() -> None:
    cfg = short("step", "integrated", 0.01)
    run, io, log = make(cfg)
    enc = JointStateEncoder()
    run.on_valve(enc.encode(0, 3_000_000, 1.5), GID)  # sample 3
    run.on_valve(b"\x00\x01\x00\x00short", GID)
    run.on_valve(enc.encode(0, 4_000_000, 2.0)[:-4], GID)  # effort cut off
    assert run.inputs.answers.has(3) and run.inputs.answers.take(3).voltage == 1.5
    assert run.valve_undecodable == 2 and run.inputs.valve_gate.rejected == 0
    assert [w for w in log.of("warning") if "undecodable" in w] == [
        "valve_voltage: undecodable command ignored (sensor_msgs/JointState: 9 bytes "
        "(00 01 00 00) is too short for a header)"]
    _, _, values = run.status()
    assert values["undecodable_valve_voltage"] == 2


def test_passive_plant_ignores_valve_commands() -> None:
    cfg = short("step", "passive", 0.01)
    run, io, log = make(cfg)
    run.on_valve_command(0, 1.0, GID)
    assert run.inputs.stats.ignored_voltages == 1 and not run.inputs.answers.has(0)


# -- the end ------------------------------------------------------------------------
def test_divergence_is_an_error_reported_and_delivered() -> None:
    cfg = short("step", "passive", 0.05)
    run, io, log = make(cfg)
    io.peers_at(0, accel=0)
    feed_road(run, io, cfg)

    class Diverging(RecordingPlantProxy):
        steps = 0

        def step(self, u: float, h: float) -> None:
            if self.steps == 7:
                raise PlantDivergedError("bellows volume collapsed")
            self.steps += 1
            super().step(u, h)

    run.plant = Diverging(run.plant)
    assert run.run() is Outcome.FAILED
    assert log.of("error") == ["plant diverged at sample 7: bellows volume collapsed; stopping"]
    assert run.state_text == "diverged: bellows volume collapsed" and io.reports == [True]


def test_stats_file_holds_the_summary_and_a_bad_path_is_logged(tmp_path: Path) -> None:
    cfg = short("step", "passive", 0.02)
    path = tmp_path / "plant_stats.json"
    run, io, log = make(cfg, stats_path=str(path), wait_state_subscribers=0)
    feed_road(run, io, cfg)
    assert run.run() is Outcome.FINISHED
    run.write_stats({"scheduling": {"sched_got": "normal"}})  # the node's own, added
    stats = json.loads(path.read_text())
    assert stats["samples"] == stats["samples_expected"] == cfg.n_steps + 1
    assert stats["scheduling"] == {"sched_got": "normal"}
    assert stats["mode"] == "lockstep" and stats["configuration"] == "passive"
    assert math.isfinite(stats["wall_time_s"]) and stats["wall_time_s"] > 0
    # the loop's span on the io's steady clock, the wall time its length
    start, end = stats["loop_start_monotonic_s"], stats["loop_end_monotonic_s"]
    assert 0 <= start < end and end - start == pytest.approx(stats["wall_time_s"])
    assert log.of("info")[-1].startswith(f"summary: {cfg.n_steps + 1}/{cfg.n_steps + 1} samples")
    bad, _, blog = make(cfg, stats_path=str(tmp_path / "missing" / "x.json"))
    bad.write_stats()
    assert blog.of("error") and "cannot write" in blog.of("error")[0]


def test_a_bad_setting_is_a_value_error_naming_it() -> None:
    with pytest.raises(ValueError, match="commander_node"):
        make(short("step", "integrated", 0.01), commander_node="bad name")


def test_the_final_flush_waits_for_every_topic_and_logs_how_long_each_took() -> None:
    run, io, log = make(short("step", "passive", 0.01))
    io.ack_ns = {ACCEL: 3 * MS, STATE: 52 * MS}
    io.not_acked = frozenset({PRESSURE})
    run.flush()
    assert io.acks == [(t, 5.0) for t in TOPICS]  # each topic, 5 s at most
    assert log.of("info") == [
        "final flush: sprung_accel 0.003 s, actuator_state 0.000 s, suspension_state "
        "0.052 s, sprung_displacement 0.000 s, air_spring_pressure 0.000 s (not acked)"]


def test_lockstep_waits_for_a_valve_publisher_only_when_the_plant_obeys_one() -> None:
    assert INPUTS == ("road_height", "valve_voltage")
    for configuration, waited in (("integrated", INPUTS), ("pneumatic", (ROAD_IN,)),
                                  ("passive", (ROAD_IN,))):
        run, _, _ = make(short("step", configuration, 0.01))
        assert run.waited_inputs == waited, configuration


def test_the_settings_defaults_are_the_nodes_and_carry_their_ranges() -> None:
    specs = {f.name: (f.default, f.metadata["spec"]) for f in fields(PlantSettings)}
    assert specs["clock_every"][0] == 10 and specs["clock_every"][1].range_text() == (
        "[1, 1000] ticks")
    assert specs["wait_accel_subscribers"][0] == -1  # 1 if integrated, else 0
    # at least the controller's writer: 0 would start a loop nobody can answer
    assert specs["wait_valve_publishers"][0] == 1
    assert specs["wait_valve_publishers"][1].range_text().startswith("[1, 100]")
    assert specs["answer_window"][0] == 0.0008 and specs["answer_window"][1].unit == "s"
    assert specs["frame_id"][0] == "sprung_mass" and specs["commander_node"][0] == ""
    assert all(spec.doc for _, spec in specs.values())
