"""rig_adapter: a test rig's sensor topics -> the suite's SI signals (model.rig).

    rig/imu (sensor_msgs/Imu, any axis/unit/sign/offset)  -> sprung_accel (Imu, z, m/s^2)
    rig/pressure (sensor_msgs/FluidPressure, any unit)     -> air_spring_pressure (Pa, abs)
    rig/displacement (geometry_msgs/PointStamped, any axis) -> sprung_displacement (m)
    rig/ride_height (PointStamped, any axis) + rig/delta_p (FluidPressure, any unit)
        -> actuator_state (JointState: travel z2-z1 [m], its rate [m/s], Sp*dP [N])

Remap the inputs to the rig's topics (`-r rig/imu:=/my_rig/accel`). Each
signal is `si = sign * scale * raw[axis] + offset` (see model/rig.py for the
table of common rigs). Header stamps pass through, so the controller's
answer carries the rig's own stamp; `rebase_stamps` shifts them so the first
accelerometer sample is t = 0, which the metrics node needs to index
samples when the rig stamps with its wall clock. Non-finite readings are
dropped and counted here (NaN would poison the metrics); whether a value is
plausible is the controller's judgement (its SampleGate), not the adapter's.

The actuator channel (`actuator_enabled`) is for the laws that read travel,
travel rate and actuator force: a rig has a ride-height sensor and a dP
transducer, no rate sensor, so the rate is derived from successive ride-height
samples (model.rig.TravelRateEstimator); each ride-height sample gives one
actuator_state sample, with its (rebased) stamp, and the newest dP reading
(the dP samples waiting are taken first; how old the one used was is counted).
That channel is on the controller's critical path for the laws that read it,
so its two inputs are taken raw and decoded by wire_state (stamp and the
values used: point x, y, z; fluid_pressure) and actuator_state goes out
pre-serialized (wire_state.JointStateArrayEncoder, the same bytes as the
JointState it published before); undecodable bytes are dropped, counted
(undecodable_<channel>) and logged once.

Managed (docs/NODES.md "Lifecycle"; nodes/lifecycle.ManagedHardware), with
ros2_control's meaning of a hardware component's states. Unconfigured: no
maps, no publishers, no inputs. Configure applies the parameters (a bad value
refuses it, named). Inactive: reads the rig's sensors and forwards them as
always, but the rig is told nothing but 0 V: with valve_relay, each command
of the commander is relayed as 0 V at its own stamp. Active: the commander's
commands are relayed. Deactivate sends one 0 V to the rig at once (stamped
one tick past the last command, model.safety.failsafe_stamp_ns), as do an
error while active (a relay that raised; then error processing to
unconfigured) and shutdown. Without valve_relay the controller's valve
topic goes to the rig directly (run_suite --rig) and its own state decides.
"""

from __future__ import annotations

import math
import time
from typing import Any

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import FluidPressure, Imu, JointState

from ..loop.commander import CommanderRule
from ..model.params import ParameterError
from ..model.health import RateMeter
from ..model.rig import (
    AXIS_CHOICES,
    PAPER_PISTON_AREA,
    SIGNALS,
    ActuatorChannel,
    RigMapping,
    RigSignalMap,
)
from ..model.safety import SampleGate, failsafe_stamp_ns
from ..wire_state import JointStateArrayEncoder, decode_fluid_pressure, decode_point_stamped_xyz
from .diagnostics import ERROR, OK, WARN, Diagnostics
from .lifecycle import ManagedHardware, autostart_param
from .params import NodeParam
from .hot_loop import HotLoop
from .process import STOP, run_node
from .qos import QOS_SAMPLES
from .stamps import stamp_of
from .suspension_node import SampleInput, SuspensionNode
from .publisher_gid import GraphNames, publisher_names
from .rig_end import end_params, make_run_end

CHANNELS = SIGNALS  # accel, pressure, displacement, ride_height, delta_p
#: the parameters of the optional channels that are not signal maps
_SWITCHES = ("displacement_enabled",)


def _map_params(group: str, axis: bool, doc: str, unit: str) -> tuple[NodeParam, ...]:
    params = [
        NodeParam(f"{group}_scale", 1.0, f"{doc}: SI units per raw unit", -1e9, 1e9,
                  f"{unit}/raw"),
        NodeParam(f"{group}_offset", 0.0, f"{doc}: added after scaling", -1e9, 1e9, unit),
        NodeParam(f"{group}_sign", 1.0, f"{doc}: +1 or -1 (axis points the other way)",
                  -1.0, 1.0),
    ]
    if axis:
        params.append(NodeParam(f"{group}_axis", "z",
                                f"{doc}: component of the raw vector, optionally signed "
                                "(-x: negated); write +y, a bare y is YAML for true",
                                choices=AXIS_CHOICES))
    return tuple(params)


class RigAdapterNode(SuspensionNode, ManagedHardware):
    """Rig adapter: a rig's Imu/FluidPressure/PointStamped -> the suite's SI topics."""

    NAME = "rig_adapter"
    NODE_PARAMS = (
        *_map_params("accel", True, "accelerometer", "m/s^2"),
        *_map_params("pressure", False, "pressure transducer", "Pa"),
        *_map_params("displacement", True, "displacement sensor", "m"),
        NodeParam("displacement_enabled", False,
                  "also convert rig/displacement (rms_metrics source sprung_topics needs it)"),
        *_map_params("ride_height", True, "ride-height sensor (-> travel z2-z1, > 0 compressed)",
                     "m"),
        *_map_params("delta_p", False, "actuator dP transducer", "Pa"),
        NodeParam("actuator_enabled", False,
                  "also map rig/ride_height and rig/delta_p onto actuator_state (the laws "
                  "pi_ride_height and skyhook need it)"),
        NodeParam("piston_area", PAPER_PISTON_AREA,
                  "actuator force = piston_area * dP (default: the paper's Sp)", 1e-9, 10.0,
                  "m^2"),
        NodeParam("travel_rate_time_constant", 0.002,
                  "first-order filter on the ride-height backward difference that gives the "
                  "travel rate (0: the bare difference)", 0.0, 1.0, "s"),
        NodeParam("rebase_stamps", False,
                  "shift stamps so that the first rig/imu sample is t = 0"),
        NodeParam("stale_timeout", 0.05, "report an input as stale (WARN) after this long",
                  0.001, 3600.0, "s"),
        NodeParam("frame_id", "sprung_mass", "header.frame_id of the converted samples"),
        NodeParam("valve_relay", False,
                  "relay valve_voltage to rig/valve_cmd, from one publisher only (the "
                  "commander, loop/commander.py; docs/HIL.md)"),
        NodeParam("commander_node", "",
                  "valve_relay: the node whose valve_voltage is relayed (a name, or "
                  "/ns/name); empty: the first publisher heard"),
        *end_params(),
        autostart_param(),
    )
    DEFERS_START_ERRORS = True

    def __init__(self) -> None:
        super().__init__()
        self._started_ns = time.monotonic_ns()  # the run end's start timeout counts from here
        self.forwarded: dict[str, int] = {}
        self._subs: list | None = None
        self.diagnostics = Diagnostics(self, lambda: self.managed_status(self._status),
                                       counter=lambda: self.forwarded.get("accel", 0))
        self.init_hardware()

    def configure_hardware(self) -> None:
        """The parameters applied: the maps, the channels, the publishers."""
        flat = {p.name: self.param(p.name) for p in self.NODE_PARAMS
                if any(p.name.startswith(c + "_") for c in CHANNELS)
                and p.name not in _SWITCHES}
        try:
            self.mapping = RigMapping.from_flat(flat)
        except ParameterError as exc:
            raise ParameterError(f"{self.NAME}.{exc}") from None
        self.rebase = bool(self.param("rebase_stamps"))
        self.base_ns: int | None = None if self.rebase else 0
        stale_ns = int(self.param("stale_timeout") * 1e9)
        enabled = ["accel", "pressure"] + (["displacement"] if self.param(
            "displacement_enabled") else [])
        self.actuator: ActuatorChannel | None = None
        if self.param("actuator_enabled"):
            enabled += ["delta_p", "ride_height"]
            # a ride-height gap longer than the stale timeout restarts the rate estimate
            self.actuator = ActuatorChannel(self.param("piston_area"),
                                            self.param("travel_rate_time_constant"),
                                            max(stale_ns, 1))
        self._delta_p_sub: Any = None
        # value checks only: finiteness (limits are the consumer's call), no stamp order
        self.gates = {c: SampleGate(stale_after_ns=stale_ns, ordered=False) for c in enabled}
        self.forwarded = {c: 0 for c in enabled}
        self.rates = {c: RateMeter() for c in enabled}
        self._reported_rejects = {c: 0 for c in enabled}
        frame = self.param("frame_id")

        self.out_accel = Imu()
        self.out_accel.header.frame_id = frame
        self.out_accel.orientation_covariance[0] = -1.0
        self.out_accel.angular_velocity_covariance[0] = -1.0
        self.out_pressure = FluidPressure()
        self.out_pressure.header.frame_id = frame
        self.out_disp = PointStamped()
        self.out_disp.header.frame_id = frame
        self.pub_accel = self.create_publisher(Imu, "sprung_accel", QOS_SAMPLES)
        self.pub_pressure = self.create_publisher(FluidPressure, "air_spring_pressure",
                                                  QOS_SAMPLES)
        self.inputs: list[SampleInput] = [(Imu, "rig/imu", self._on_imu),
                                          (FluidPressure, "rig/pressure", self._on_pressure)]
        if "displacement" in enabled:
            self.pub_disp = self.create_publisher(PointStamped, "sprung_displacement",
                                                  QOS_SAMPLES)
            self.inputs.append((PointStamped, "rig/displacement", self._on_disp))
        self.undecodable = {"delta_p": 0, "ride_height": 0}
        if self.actuator is not None:
            self.actuator_enc = JointStateArrayEncoder(frame, ("suspension_actuator",), 1, 1, 1)
            self.pub_actuator = self.create_publisher(JointState, "actuator_state", QOS_SAMPLES)
            # dP before ride height: a wake-up with both ready takes dP first
            self.inputs += [(FluidPressure, "rig/delta_p", self._on_delta_p),
                            (PointStamped, "rig/ride_height", self._on_ride_height)]
        self.commander: CommanderRule | None = None  # valve_relay: the one commander
        self.relayed = 0
        self.zero_relayed = 0   # commands relayed as 0 V (not active), 0 V sent on leaving
        self._last_cmd_ns: int | None = None  # newest command's stamp sent to the rig
        self._last_cmd_at = 0                 # when (steady clock)
        self.dt_ns_run = self.dt_ns
        self.out_valve = JointState()
        if self.param("valve_relay"):
            try:
                self.commander = CommanderRule(
                    self.param("commander_node"),
                    GraphNames(self, self.resolve_topic_name("valve_voltage")))
            except ValueError as exc:
                raise ParameterError(f"{self.NAME}.{exc}") from None
            self.pub_valve = self.create_publisher(JointState, "rig/valve_cmd", QOS_SAMPLES)
            self.inputs.append((JointState, "valve_voltage", self._on_valve))
        self.run_end = make_run_end(self, self._started_ns)
        m = self.mapping
        self.get_logger().info(
            f"sprung_accel = {m.accel.describe('m/s^2')}; air_spring_pressure = "
            f"{m.pressure.describe('Pa', vector=False)}"
            + (f"; sprung_displacement = {m.displacement.describe('m')}"
               if "displacement" in enabled else "")
            + (f"; actuator_state: travel = {m.ride_height.describe('m')}, its rate a "
               f"backward difference filtered with tau = "
               f"{self.param('travel_rate_time_constant') * 1e3:g} ms, force = "
               f"{self.param('piston_area'):g} m^2 * ({m.delta_p.describe('Pa', vector=False)})"
               if self.actuator is not None else "")
            + ("; stamps rebased to the first rig/imu sample" if self.rebase else ""))

    # -- conversion -------------------------------------------------------------
    def _stamp(self, stamp: Time, channel: str) -> Time | None:
        """The outgoing stamp; None while rebasing waits for the first accelerometer sample."""
        if self.base_ns == 0:
            return stamp
        t = self._rebased(stamp.sec * 1_000_000_000 + stamp.nanosec, channel)
        return None if t is None else stamp_of(t)

    def _rebased(self, t: int, channel: str) -> int | None:
        if self.base_ns is None:
            if channel != "accel":
                return None
            self.base_ns = t
        return max(t - self.base_ns, 0)

    def _convert_raw(self, channel: str, value: float, sec: int,
                     nanosec: int) -> tuple[int, int] | None:
        """_convert for a raw input: the outgoing (sec, nanosec), or None."""
        if not self.gates[channel].offer(value, None, time.monotonic_ns()).accepted:
            return None
        if self.base_ns != 0:
            t = self._rebased(sec * 1_000_000_000 + nanosec, channel)
            if t is None:
                return None
            sec, nanosec = divmod(t, 1_000_000_000)
        self.forwarded[channel] += 1
        return sec, nanosec

    def _undecodable(self, channel: str, exc: ValueError) -> None:
        if self.undecodable[channel] == 0:
            self.get_logger().warning(f"{channel}: undecodable sample dropped ({exc})")
        self.undecodable[channel] += 1

    def _convert(self, channel: str, value: float, stamp: Time) -> Time | None:
        """Gate one converted value; the outgoing stamp if it is to be forwarded."""
        gate = self.gates[channel]
        if not gate.offer(value, None, time.monotonic_ns()).accepted:
            return None
        out = self._stamp(stamp, channel)
        if out is not None:
            self.forwarded[channel] += 1
        return out

    def _on_imu(self, msg: Imu) -> None:
        self.run_end.sample(time.monotonic_ns())
        m: RigSignalMap = self.mapping.accel
        a = msg.linear_acceleration
        value = m.apply_vector((a.x, a.y, a.z))
        stamp = self._convert("accel", value, msg.header.stamp)
        if stamp is None:
            return
        out = self.out_accel
        out.header.stamp = stamp
        out.linear_acceleration.z = value
        raw_cov = msg.linear_acceleration_covariance
        if raw_cov[0] == -1.0:
            out.linear_acceleration_covariance[0] = -1.0  # unknown stays unknown
        else:
            i = m.axis_index
            out.linear_acceleration_covariance[8] = raw_cov[4 * i] * m.scale * m.scale
        self.pub_accel.publish(out)

    def _on_pressure(self, msg: FluidPressure) -> None:
        m = self.mapping.pressure
        value = m.apply(msg.fluid_pressure)
        stamp = self._convert("pressure", value, msg.header.stamp)
        if stamp is None:
            return
        out = self.out_pressure
        out.header.stamp = stamp
        out.fluid_pressure = value
        out.variance = msg.variance * m.scale * m.scale
        self.pub_pressure.publish(out)

    def _on_disp(self, msg: PointStamped) -> None:
        m = self.mapping.displacement
        p = msg.point
        value = m.apply_vector((p.x, p.y, p.z))
        stamp = self._convert("displacement", value, msg.header.stamp)
        if stamp is None:
            return
        out = self.out_disp
        out.header.stamp = stamp
        out.point.z = value
        self.pub_disp.publish(out)

    def _on_valve(self, msg: JointState, sender: bytes | None = None) -> None:
        """The controller's command to the rig: relayed only from the commander, and
        only while active; not active, it is relayed as 0 V (its own stamp)."""
        rule = self.commander
        assert rule is not None
        now = time.monotonic_ns()
        if not rule.offer(sender, now):
            self._log_intruders(now)
            return
        stamp = msg.header.stamp
        self._last_cmd_ns, self._last_cmd_at = stamp.sec * 1_000_000_000 + stamp.nanosec, now
        if not self.hw.drives:
            self._send_zero(stamp_ns=self._last_cmd_ns)
            return
        try:
            self.pub_valve.publish(msg)
        except Exception as exc:  # noqa: BLE001  any: the rig must be left at 0 V
            self.get_logger().error(f"valve relay failed: {type(exc).__name__}: {exc}")
            self.fault(f"valve relay: {type(exc).__name__}: {exc}")
            return
        self.relayed += 1

    def _send_zero(self, stamp_ns: int | None = None) -> None:
        """0 V to the rig: at `stamp_ns`, else one tick past the last command sent."""
        if stamp_ns is None:
            elapsed = 0 if self._last_cmd_ns is None else time.monotonic_ns() - self._last_cmd_at
            stamp_ns = failsafe_stamp_ns(self._last_cmd_ns, elapsed, self.dt_ns_run)
            self._last_cmd_ns, self._last_cmd_at = stamp_ns, time.monotonic_ns()
        out = self.out_valve
        out.header.stamp = stamp_of(stamp_ns)
        out.name = ["servo_valve"]
        out.effort = [0.0]
        try:
            self.pub_valve.publish(out)
        except Exception as exc:  # noqa: BLE001  reported; nothing else can be done here
            self.get_logger().error(f"0 V to the rig failed: {exc}")
            return
        self.zero_relayed += 1

    def make_safe(self, why: str) -> None:
        """Leaving active (deactivate, error, shutdown): 0 V to the rig at once (relay on)."""
        if getattr(self, "commander", None) is not None and self.pub_valve is not None:
            self._send_zero()
            self.get_logger().info(f"{why}: 0 V sent to the rig")

    def release_hardware(self) -> None:
        for sub in self._subs or ():
            self.destroy_subscription(sub)
        self._subs = None
        for name in ("pub_accel", "pub_pressure", "pub_disp", "pub_actuator", "pub_valve"):
            pub = getattr(self, name, None)
            if pub is not None:
                self.destroy_publisher(pub)
            setattr(self, name, None)
        self.commander = None
        self.forwarded = {}
        self.released = False

    def _log_intruders(self, now_ns: int) -> None:
        rule = self.commander
        assert rule is not None
        mine = rule.commander.label() if rule.commander else "none yet"
        for s in rule.newly_heard(now_ns):
            self.get_logger().error(f"refused valve commands from {s.label()}: not the "
                                    f"commander ({mine}); never relayed to the rig")

    def _commander_status(self, now: int, values: dict[str, Any]) -> str | None:
        """valve_relay: names the senders, hands over, and the ERROR text (or None)."""
        rule = self.commander
        if rule is None:
            return None
        if rule.commander is not None or rule.intruders:
            rule.graph(publisher_names(self, self.resolve_topic_name("valve_voltage")), now)
        self._log_intruders(now)
        values["valve_relayed"] = self.relayed
        values["valve_zero_relayed"] = self.zero_relayed
        values.update(rule.values())
        error, text = rule.report(now)
        return text if error else None

    def _on_delta_p(self, data: bytes) -> None:
        """rig/delta_p (raw: stamp and fluid_pressure)."""
        assert self.actuator is not None
        try:
            sec, nanosec, raw = decode_fluid_pressure(data)
        except ValueError as exc:
            self._undecodable("delta_p", exc)
            return
        value = self.mapping.delta_p.apply(raw)
        if self._convert_raw("delta_p", value, sec, nanosec) is not None:
            self.actuator.take_delta_p(sec * 1_000_000_000 + nanosec, value)

    def _take_waiting_delta_p(self) -> None:
        """Take the dP samples that have arrived, so a ride-height sample gets the newest.

        Why: the two topics are separate readers; when a rig publishes both of
        one sample, the ride-height one may be taken first.
        """
        sub = self._delta_p_sub
        if sub is None:
            return
        with sub.handle:
            while (taken := sub.handle.take_message(FluidPressure, True)) is not None:
                self._on_delta_p(taken[0])

    def _on_ride_height(self, data: bytes) -> None:
        """rig/ride_height (raw: stamp and point) -> one actuator_state sample."""
        actuator = self.actuator
        assert actuator is not None
        self._take_waiting_delta_p()
        try:
            sec, nanosec, xyz = decode_point_stamped_xyz(data)
        except ValueError as exc:
            self._undecodable("ride_height", exc)
            return
        value = self.mapping.ride_height.apply_vector(xyz)
        out = self._convert_raw("ride_height", value, sec, nanosec)
        if out is None:
            return
        sample = actuator.take_ride_height(sec * 1_000_000_000 + nanosec, value)
        if sample is None:  # no dP reading yet
            return
        self.pub_actuator.publish(self.actuator_enc.encode(
            out[0], out[1], (sample.travel, sample.travel_rate, sample.force)))

    # -- health -------------------------------------------------------------------
    def _status(self) -> tuple[int, str, dict[str, Any]]:
        now = time.monotonic_ns()
        values: dict[str, Any] = {}
        problems = []
        for channel, gate in self.gates.items():
            gate.check(now)
            age = gate.age_ns(now)
            values[f"{channel}_rate_hz"] = self.rates[channel].rate(gate.accepted, now)
            values[f"{channel}_forwarded"] = self.forwarded[channel]
            values[f"{channel}_rejected_non_finite"] = gate.rejected
            values[f"{channel}_age_ms"] = math.nan if age is None else age * 1e-6
            if gate.rejected > self._reported_rejects[channel]:  # new since the last report
                problems.append(f"{channel}: "
                                f"{gate.rejected - self._reported_rejects[channel]} "
                                "non-finite dropped")
                self._reported_rejects[channel] = gate.rejected
            if age is None:
                problems.append(f"{channel}: no sample yet")
            elif gate.stale:
                problems.append(f"{channel}: stale {age * 1e-6:.0f} ms")
        ch = self.actuator
        if ch is not None:
            values.update({
                "actuator_state_published": ch.samples,
                "actuator_delta_p_stale": ch.stale,  # samples that used an older dP reading
                "actuator_delta_p_age_max_ms": ch.max_age_ns * 1e-6,
                "actuator_waiting_for_delta_p": ch.waiting_for_delta_p,
                "travel_rate_duplicates": ch.rate.duplicates,
                "travel_rate_late": ch.rate.late,
                "travel_rate_restarts": ch.rate.restarts,
            })
        # readers matched by the per-tick outputs: a sample sent before its reader matched
        # never reaches it (VOLATILE), so a test or an operator can wait for these
        values["readers_sprung_accel"] = self.pub_accel.get_subscription_count()
        values["readers_air_spring_pressure"] = self.pub_pressure.get_subscription_count()
        if "displacement" in self.forwarded:  # the channel is on (displacement_enabled)
            values["readers_sprung_displacement"] = self.pub_disp.get_subscription_count()
        if self.commander is not None:  # the relay's writer to the rig
            values["readers_valve_cmd"] = self.pub_valve.get_subscription_count()
        if ch is not None:
            values["readers_actuator_state"] = self.pub_actuator.get_subscription_count()
            values.update({f"undecodable_{c}": n for c, n in self.undecodable.items()})
        intruders = self._commander_status(now, values)
        if intruders is not None:
            return ERROR, "; ".join([intruders, *problems]), values
        return (WARN if problems else OK), ("; ".join(problems) or "converting"), values

    def _check_end(self) -> None:
        """Realtime rig mode: end when the rig's accelerometer never starts, stops or overruns."""
        now = time.monotonic_ns()
        reason = self.run_end.check(now)
        if reason is not None:
            self.get_logger().info(f"ending: {self.run_end.describe(reason, now)}")
            self.finish()

    def run(self) -> int:
        """Autostart (or wait for a client); configured, the inputs in the hot loop."""
        self.start_managed()
        while not self.done and not STOP:
            if self.released:
                self.release_hardware()
            if not self.hw.configured:
                self.spin_unconfigured()
                continue
            subs = self.open_sample_inputs(self.inputs, raw={"rig/delta_p", "rig/ride_height"})
            if subs is None:
                break
            self._subs = subs
            if self.actuator is not None:
                self._delta_p_sub = subs[[t for _, t, _ in self.inputs].index("rig/delta_p")]
            if self.commander is not None:
                valve = subs[[t for _, t, _ in self.inputs].index("valve_voltage")]
                valve.with_gid = True  # HotLoop gives _on_valve the publisher's GID
            hot = HotLoop(self, subs)
            try:
                while not self.done and not STOP and not self.released:
                    hot.spin(0.05)
                    if self.run_end.enabled:
                        self._check_end()
            finally:
                hot.close()
        self.on_shutdown()
        return self.exit_code

    def on_shutdown(self) -> None:
        if not self.forwarded:  # never configured: nothing converted
            return
        parts = [f"{c} {self.forwarded[c]} forwarded, {g.rejected} non-finite dropped"
                 for c, g in self.gates.items()]
        if self.commander is not None:
            parts.append(f"valve {self.relayed} relayed ({self.zero_relayed} as 0 V: not "
                         f"active), {self.commander.refused} refused "
                         f"from {len(self.commander.intruders)} other publisher(s)")
        ch = self.actuator
        if ch is not None:
            parts.append(f"actuator_state {ch.samples} published, {ch.stale} with an older "
                         f"delta_p (max {ch.max_age_ns * 1e-6:g} ms), "
                         f"{ch.waiting_for_delta_p} before any delta_p; travel rate "
                         f"{ch.rate.duplicates} duplicate, {ch.rate.late} late, "
                         f"{ch.rate.restarts} restarts")
        self.get_logger().info("summary: " + "; ".join(parts))


def main(argv: list[str] | None = None) -> None:
    raise SystemExit(run_node(RigAdapterNode, argv))


if __name__ == "__main__":
    main()
