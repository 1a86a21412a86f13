"""plant: the quarter car (model.plant.QuarterCarPlant) ticking at 1 kHz.

The timing is pneumatic_suspension_ros.loop's (ROS-free, tested with a fake
clock): lockstep (the plant owns /clock, steps k -> k+1 when road sample k and
the answer to sample k - d are in, d = actuation_delay_ticks, so a run equals
model.simulate's to the bit) and realtime (ticks against the steady clock,
catch-up, late answers held; d = 1 by default).
This module is the rclpy plumbing: parameters, topics, waiting for peers,
/diagnostics and the statistics file.

Hot path (docs/NODES.md, "Hot path"): the per-tick samples go out
pre-serialized (pneumatic_suspension_ros.wire / wire_state patch a template's
stamp and values; no message object per tick), and only to topics someone
reads: the subscriber counts are cached and refreshed every
LISTENERS_REFRESH_S, and a topic whose subscribers the plant waited for
(wait_*_subscribers > 0) is always sent, so a lockstep run stays complete for
the readers it waited for. road_height is taken raw and decoded by
wire.decode_point_stamped (stamp and height only); bytes that do not decode
are a refused road sample. The hot loop (nodes/common.py HotLoop) keeps the
garbage collector out of the run; `cpu_affinity` pins the process.

Inputs are judged by model.safety.SampleGate (docs/HIL.md): a valve voltage
or road height that is not finite or beyond its bound is refused, counted,
and the last good value is held (in lockstep the sample is stepped with it
rather than stalling the run).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, Imu, JointState

from ..loop.handshake import Handshake, LockstepLoop
from ..loop.commander import name_matches
from ..loop.inputs import PlantInputs
from ..loop.ports import LoopEnd, WaitOutcome, wait_until
from ..loop.realtime import RealtimeLoop
from ..model.params import Configuration, ParameterError, SuiteConfig
from ..model.plant import PlantDivergedError, PlantSample
from ..model.safety import Verdict
from ..model.simulate import build_plant
from ..wire import ImuEncoder, PointStampedEncoder, decode_point_stamped
from ..wire_state import FluidPressureEncoder, JointStateArrayEncoder
from .diagnostics import ERROR, OK, WARN, Diagnostics
from .hot_loop import HotLoop
from .params import NodeParam
from .process import EXIT_ERROR, STOP, run_node
from .qos import QOS_CLOCK, QOS_SAMPLES
from .scheduling import cpu_affinity_param, pin_process, sched_priority_param
from .stamps import index_of, stamp_of
from .suspension_node import SampleInput, SuspensionNode
from .publisher_gid import GraphNames

_FIELDS = PlantSample.field_names()  # suspension_state.name, set once
#: how often the per-tick topics' subscriber counts are looked at again
LISTENERS_REFRESH_S = 0.05


class SampleEncoders:
    """The plant's per-tick messages as CDR bytes, from one PlantSample (no ROS).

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


class _NodeIO:
    """loop.ports.LoopIO on rclpy: the steady clock, the hot loop, the stop flag."""

    def __init__(self, node: PlantNode, hot: HotLoop) -> None:
        self.now_ns = time.monotonic_ns
        self.spin = hot.spin
        self.publish = node.publish_sample

    def stopped(self) -> bool:
        return bool(STOP)


class PlantNode(SuspensionNode):
    """Quarter-car plant at 1 kHz (lockstep: owns /clock; realtime: steady clock)."""

    NAME = "plant"
    GROUPS = ("vehicle", "air_spring", "actuator")
    USE_SIM_TIME_IN_LOCKSTEP = False  # the plant is the clock source
    NODE_PARAMS = (
        NodeParam("clock_every", 10, "publish /clock every this many ticks", 1, 1000, "ticks"),
        NodeParam("wait_state_subscribers", 1,
                  "start only when suspension_state has this many subscribers "
                  "(metrics, + recorder)", 0, 100),
        NodeParam("wait_accel_subscribers", -1,
                  "start only when sprung_accel has this many subscribers "
                  "(-1: 1 if integrated, else 0)", -1, 100),
        NodeParam("wait_sensor_subscribers", 0,
                  "start only when sprung_displacement and air_spring_pressure each have "
                  "this many subscribers (1 with a recorder)", 0, 100),
        NodeParam("wait_actuator_subscribers", 0,
                  "start only when actuator_state has this many subscribers (1 when the "
                  "controller's law needs it, + 1 with a recorder)", 0, 100),
        NodeParam("wait_timeout", 30.0, "give up when the loop's peers do not appear",
                  0.0, 3600.0, "s"),
        NodeParam("stall_timeout", 10.0,
                  "lockstep: error out when road or valve sample k does not come",
                  0.0, 3600.0, "s"),
        NodeParam("answer_window", 0.0008,
                  "realtime: how long after its tick the plant waits for the answer that "
                  "tick needs before stepping with the last voltage held", 0.0, 0.1, "s"),
        NodeParam("settle_time", 0.5, "realtime: wait this long after the peers appeared "
                  "before the first tick", 0.0, 60.0, "s"),
        NodeParam("stats_path", "", "write timing statistics as JSON here at exit"),
        NodeParam("frame_id", "sprung_mass", "header.frame_id of the published samples"),
        NodeParam("max_abs_valve_voltage", 1000.0,
                  "valve_voltage beyond this is refused (last good held)", 1e-3, 1e9, "V"),
        NodeParam("max_abs_road_height", 2.0,
                  "road_height beyond this is refused (last good held)", 1e-3, 1e3, "m"),
        NodeParam("commander_node", "",
                  "valve_voltage is obeyed from one publisher only: this node's (a name, or "
                  "/ns/name); empty: the first publisher heard (docs/HIL.md)"),
        sched_priority_param(),
        cpu_affinity_param(),
    )

    def __init__(self) -> None:
        super().__init__()
        cfg = SuiteConfig(run=self.run_params, **self.groups)
        self.cfg = cfg
        self.plant = build_plant(cfg)
        self.active = cfg.configuration is Configuration.INTEGRATED
        self.lockstep = self.run_params.mode == "lockstep"
        self.N = cfg.n_steps
        self.handshake = Handshake(self.N, self.run_params.delay_ticks, self.active)
        # valve commands: one commander, by publisher GID (loop/commander.py)
        self.valve_names = GraphNames(self, self.resolve_topic_name("valve_voltage"))
        try:
            self.inputs = PlantInputs(self.handshake, self.lockstep,
                                      self.param("max_abs_valve_voltage"),
                                      self.param("max_abs_road_height"),
                                      self.param("commander_node"), self.valve_names)
        except ValueError as exc:
            raise ParameterError(f"{self.NAME}.{exc}") from None
        self.loop: LockstepLoop | RealtimeLoop | None = None
        self.wall = math.nan
        self.state_text = "waiting for peers"
        self.level = OK

        pub = self.create_publisher
        self.pub_accel = pub(Imu, "sprung_accel", QOS_SAMPLES)
        self.pub_disp = pub(PointStamped, "sprung_displacement", QOS_SAMPLES)
        self.pub_pressure = pub(FluidPressure, "air_spring_pressure", QOS_SAMPLES)
        self.pub_state = pub(JointState, "suspension_state", QOS_SAMPLES)
        self.pub_actuator = pub(JointState, "actuator_state", QOS_SAMPLES)
        self.pub_clock = pub(Clock, "/clock", QOS_CLOCK)
        self.msg_clock = Clock()
        self.enc = SampleEncoders(self.param("frame_id"))
        # which per-tick topics are sent (cached; _refresh_listeners)
        self.send_accel = self.send_actuator = self.send_state = True
        self.send_disp = self.send_pressure = True
        self._listeners_next_ns = 0
        self._listeners_every_ns = int(LISTENERS_REFRESH_S * 1e9)
        self._clock_every = self.param("clock_every")
        self._road_undecodable = 0  # road_height messages that were not a PointStamped
        self.diagnostics = Diagnostics(self, self._status, counter=lambda: self.k)
        self.get_logger().info(
            f"{cfg.configuration.value} plant, {self.run_params.mode}, "
            f"{self.N + 1} samples of dt={self.run_params.dt:g} s, "
            f"{self.plant.substeps} RK4 sub-steps, actuation delay d={self.handshake.delay}")

    @property
    def k(self) -> int:
        """The sample being handled (N+1 when finished)."""
        return self.loop.k if self.loop is not None else 0

    # -- inputs -------------------------------------------------------------
    def _refused(self, what: str, k: int, value: float, verdict: Verdict | None) -> None:
        line = self.inputs.refusal_message(what, k, value, verdict, time.monotonic_ns())
        if line is not None:
            self.get_logger().warning(line)

    def _on_road(self, data: bytes) -> None:
        """road_height sample k (raw: only its stamp and point.z are read)."""
        now = time.monotonic_ns()
        try:
            sec, nanosec, h = decode_point_stamped(data)
        except ValueError as exc:  # not a PointStamped we can read: a refused road sample
            verdict = self.inputs.road_gate.offer(math.nan, None, now)
            self._refused("road", -1, math.nan, verdict)
            if self._road_undecodable == 0:
                self.get_logger().warning(f"road_height: undecodable sample refused ({exc})")
            self._road_undecodable += 1
            return
        k = (sec * 1_000_000_000 + nanosec + self.dt_ns // 2) // self.dt_ns
        verdict = self.inputs.offer_road(k, h, now)
        self._refused("road", k, h, verdict)

    def _on_valve(self, msg: JointState, sender: bytes | None = None) -> None:
        """A valve command from publisher `sender` (its GID, from HotLoop's take)."""
        now = time.monotonic_ns()
        k = index_of(msg.header.stamp, self.dt_ns)
        u = msg.effort[0] if len(msg.effort) else math.nan
        verdict = self.inputs.offer_valve(k, u, now, sender)
        if verdict is None:  # ignored (passive) or not the commander's
            for line in self.inputs.intruder_lines(now):
                self.get_logger().error(line)
            return
        self._refused("valve", k, u, verdict)

    # -- outputs ------------------------------------------------------------
    def _refresh_listeners(self, now_ns: int) -> None:
        """Which per-tick topics go out: waited-for ones always, others if subscribed.

        Why cached: get_subscription_count() takes a lock and walks the
        matched readers; once every LISTENERS_REFRESH_S is enough for a reader
        that joins late (it misses at most that much), never per tick.
        """
        self._listeners_next_ns = now_ns + self._listeners_every_ns
        accel, sensor = self._wait_accel(), self.param("wait_sensor_subscribers")
        self.send_accel = accel > 0 or self.pub_accel.get_subscription_count() > 0
        self.send_actuator = (self.param("wait_actuator_subscribers") > 0
                              or self.pub_actuator.get_subscription_count() > 0)
        self.send_state = (self.param("wait_state_subscribers") > 0
                           or self.pub_state.get_subscription_count() > 0)
        self.send_disp = sensor > 0 or self.pub_disp.get_subscription_count() > 0
        self.send_pressure = sensor > 0 or self.pub_pressure.get_subscription_count() > 0

    def _wait_accel(self) -> int:
        accel = self.param("wait_accel_subscribers")
        return accel if accel >= 0 else int(self.active)

    def publish_sample(self, k: int, s: PlantSample) -> None:
        sec, nanosec = divmod(k * self.dt_ns, 1_000_000_000)
        enc = self.enc
        if self.send_accel:  # first: the controller's critical path
            self.pub_accel.publish(enc.accel.encode(sec, nanosec, s.sprung_accel))
        now = time.monotonic_ns()
        self.inputs.published(k, now)
        if now >= self._listeners_next_ns:
            self._refresh_listeners(now)
        if self.send_actuator:  # second: the laws that need it pair it with sprung_accel k
            self.pub_actuator.publish(enc.actuator_bytes(sec, nanosec, s))
        if self.send_state:
            self.pub_state.publish(enc.state_bytes(sec, nanosec, s))
        if self.send_disp:
            self.pub_disp.publish(enc.displacement.encode(sec, nanosec, s.sprung_displacement))
        if self.send_pressure:
            self.pub_pressure.publish(enc.pressure.encode(sec, nanosec, s.air_spring_pressure))
        if k % self._clock_every == 0 or k == self.N:
            self.msg_clock.clock = stamp_of(k * self.dt_ns, Time())
            self.pub_clock.publish(self.msg_clock)

    # -- the run --------------------------------------------------------------
    def run(self) -> int:
        inputs: list[SampleInput] = [(PointStamped, "road_height", self._on_road)]
        valve: SampleInput = (JointState, "valve_voltage", self._on_valve)
        if self.active:  # waited for; otherwise heard only to count what is ignored
            inputs.append(valve)
        subs = self.open_sample_inputs(inputs, self.param("wait_timeout"), raw={"road_height"})
        if subs is None:
            self.on_shutdown()
            return self.exit_code
        if not self.active:
            subs.append(self.create_subscription(*valve, QOS_SAMPLES))
        self.sub_road, self.sub_valve = subs
        self.sub_valve.with_gid = True  # HotLoop: _on_valve(msg, publisher GID)
        pin_process("plant", self.param("cpu_affinity"), self.run_params.mode, self.get_logger())
        hot = HotLoop(self, [self.sub_valve, self.sub_road])  # also: gc off until close()
        try:
            if self._wait_peers(hot):
                self._run_loop(hot)
        except PlantDivergedError as exc:
            self.level, self.state_text = ERROR, f"diverged: {exc}"
            self.get_logger().error(f"plant diverged at sample {self.k}: {exc}; stopping")
            self._final_status()
            self.exit_code = EXIT_ERROR
        finally:
            hot.close()
        self.on_shutdown()
        return self.exit_code

    def _run_loop(self, hot: HotLoop) -> None:
        io, inp = _NodeIO(self, hot), self.inputs
        if self.lockstep:
            self.loop = LockstepLoop(self.plant, io, self.handshake, inp.road, inp.answers,
                                     int(self.param("stall_timeout") * 1e9), self.run_params.dt)
        else:
            self.loop = RealtimeLoop(self.plant, io, self.handshake, inp.road, inp.answers,
                                     self.dt_ns, int(self.param("answer_window") * 1e9),
                                     inp.stats)
        self.state_text = "running"
        t0 = time.monotonic()
        end = self.loop.run()
        self.wall = time.monotonic() - t0
        if end is LoopEnd.STALLED:
            self._fail(self.loop.stall_message)
            return
        self.state_text = "finished"  # (also when stopped: the samples sent are delivered)
        for pub in (self.pub_accel, self.pub_actuator, self.pub_state, self.pub_disp,
                    self.pub_pressure):
            pub.wait_for_all_acked(Duration(seconds=5.0))
        self._final_status()

    def _final_status(self) -> None:
        """The last word on /diagnostics (finished, diverged), delivered before exit."""
        self.diagnostics.publish()
        self.diagnostics.pub.wait_for_all_acked(Duration(seconds=1.0))

    def _fail(self, message: str) -> bool:
        self.level, self.state_text = ERROR, message
        self.get_logger().error(message)
        self.diagnostics.publish()
        self.finish(EXIT_ERROR)
        return False

    def _wait_peers(self, hot: HotLoop) -> bool:
        """Start only when the loop can close: subscribers matched, road sample 0 here."""
        accel, sensor = self._wait_accel(), self.param("wait_sensor_subscribers")
        needs = [(self.pub_accel, accel, "pi_controller"),
                 (self.pub_actuator, self.param("wait_actuator_subscribers"),
                  "pi_controller's law, recorder"),
                 (self.pub_state, self.param("wait_state_subscribers"), "rms_metrics"),
                 (self.pub_disp, sensor, "recorder"), (self.pub_pressure, sensor, "recorder")]
        deadline = time.monotonic() + self.param("wait_timeout")
        commander = self.param("commander_node")  # in the graph before the first command
        while not STOP:
            missing = [f"{need} {pub.topic_name.lstrip('/')} subscriber(s) ({who})"
                       for pub, need, who in needs if pub.get_subscription_count() < need]
            if not self.inputs.road.has(0):
                missing.append("road_height sample 0 (road_profile)")
            if self.active and self.sub_valve.get_publisher_count() < 1:
                missing.append("a valve_voltage publisher (pi_controller)")
            elif self.active and commander and not any(
                    name_matches(n, commander) for n in self.valve_names.refresh().values()):
                missing.append(f"valve_voltage publisher node {commander} (commander_node)")
            if not missing:
                return self._settle(hot)
            self.state_text = "waiting for " + ", ".join(missing)
            if time.monotonic() > deadline:
                return self._fail("gave up waiting for " + ", ".join(missing))
            hot.spin(0.05)
        return False

    def _settle(self, hot: HotLoop) -> bool:
        """Realtime: let discovery finish on the peers' side too before the clock starts.

        Why: a subscription count says our writer matched their reader, not
        that their reader matched our writer; samples sent in between arrive
        only after the reliability repair, ~150 ms late (measured). Lockstep
        needs none: its readers subscribe once our writer exists.
        """
        if self.lockstep:
            return True
        until = time.monotonic_ns() + int(self.param("settle_time") * 1e9)
        io = _NodeIO(self, hot)
        outcome, _ = wait_until(lambda: False, until, io.now_ns, io.spin, io.stopped, 0.01)
        return outcome is not WaitOutcome.STOPPED

    # -- reporting ------------------------------------------------------------
    def _status(self) -> tuple[int, str, dict[str, object]]:
        warn, text = self.inputs.health(self.state_text)
        level = WARN if warn and self.level == OK else self.level
        now = time.monotonic_ns()
        rule = self.inputs.commander
        if self.active and (rule.commander is not None or rule.intruders):
            if rule.graph(self.valve_names.refresh(), now):  # names, and a commander gone
                self.get_logger().warning("valve commander left the graph: the next "
                                          "valve_voltage publisher heard takes over")
        for line in self.inputs.intruder_lines(now):  # one the graph named meanwhile
            self.get_logger().error(line)
        intruders = self.inputs.commander_error(now) if self.active else None
        if intruders is not None and self.level != ERROR:
            level, text = ERROR, f"{text}; {intruders}"
        values: dict[str, object] = {"sample": self.k, "sim_time": self.k * self.run_params.dt}
        values.update(self.inputs.values(now))
        return level, text if self.level == OK else self.state_text, values

    def on_shutdown(self) -> None:
        summary = self.inputs.summary(self.cfg.configuration.value, self.run_params.mode,
                                      min(self.k, self.N + 1), self.run_params.dt, self.wall)
        self.get_logger().info(summary.summary_line())
        path = self.param("stats_path")
        if path:
            try:
                Path(path).write_text(json.dumps(summary.as_dict(), indent=2,
                                                 allow_nan=True) + "\n")
            except OSError as exc:
                self.get_logger().error(f"stats_path {path!r}: cannot write: {exc.strerror}")


def main(argv: list[str] | None = None) -> None:
    raise SystemExit(run_node(PlantNode, argv))


if __name__ == "__main__":
    main()
