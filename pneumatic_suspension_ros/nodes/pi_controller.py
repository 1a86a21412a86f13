"""pi_controller: the valve law of `controller.law` (model.laws; default the paper's PI).

One valve_voltage answer per sprung_accel sample, stamped with that sample's
stamp, so the lockstep plant can match answer to sample. A law that reads
the suspension travel or the actuator force (pi_ride_height, skyhook) also
takes actuator_state, paired with sprung_accel by loop.pairing: in lockstep
sample k is answered once both topics' sample k are there (bit-exact with
the offline core); in realtime sample k is answered on arrival with the
newest actuator_state not newer than k and at most `actuator_max_age_ticks`
older, and without one it is a bad reading (held output; stale_ticks of them
trip the fail-safe). docs/CONTROL.md has the rule and why. Gains and limits are parameters that may change
while running; the law validates them (law.set_gains).

Fail-safe (docs/HIL.md), decided per sample by loop.controller_step (the
gate, the watchdog and the law; the C library is held to the same class): a
non-finite or impossible sample is answered with the held output and never
reaches the integrator; a repeated or older stamp is not answered; no good
sample for `stale_ticks` ticks means 0 V, a reset integrator and an ERROR
until fresh data returns; SIGINT/SIGTERM send a last 0 V command. The node
publishes and logs what it decides; the loop wakes at the watchdog's
deadline, and the node talks UDP only (nodes/dds_transport.py: a
shared-memory publish to a dead reader blocked the fail-safe for 1 s).

Managed (docs/NODES.md "Lifecycle"): a lifecycle node whose states decide
what the valve is told (loop/managed.ValveStates): the law only when
active, 0 V answers while inactive, nothing unconfigured; activate resets
the law, deactivate sends 0 V at once; an error while active sends the
fail-safe 0 V and goes through error processing to unconfigured. Configure
builds the law, guard and publisher from the parameters as they are then
(set while unconfigured, validated by the core). autostart (default true)
configures and activates at start, as a plain run always did.

Hot path (the 1 kHz loop's CPU): sprung_accel and actuator_state are taken raw and only
the fields the law uses are read (wire.decode_imu: stamp and
linear_acceleration.z; wire_state.decode_joint_state_heads: stamp, position[0],
velocity[0], effort[0]); valve_voltage goes out pre-serialized
(wire.JointStateEncoder patches a template: the same bytes as the
JointState(name ["servo_valve"], effort [u]) it published before). Bytes that
do not decode are refused, counted (undecodable_*) and logged once.
"""

from __future__ import annotations

import re
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState

from ..wire import JointStateEncoder, decode_imu
from ..wire_state import decode_joint_state_heads
from ..model.laws import make_law
from ..model.params import ControllerParams, ParameterError, param_fields
from ..loop.controller_step import ControllerStep, Outcome, StepCounts
from ..loop.managed import INACTIVE, ValveStates, ZeroCommand
from ..loop.pairing import ActuatorPairing
from ..loop.watchdog import Action
from ..model.safety import StreamState, Verdict
from .diagnostics import ERROR, OK, WARN, Diagnostics
from .hot_loop import GcQuiet, HotLoop
from .lifecycle import FAILURE, SUCCESS, autostart, autostart_param, init_lifecycle
from .params import NodeParam
from .process import EXIT_ERROR, STOP, run_node
from .qos import QOS_SAMPLES
from .scheduling import (
    cpu_affinity_param,
    cpu_wake_latency_param,
    hold_cpu_wake_latency,
    pin_process,
    sched_priority_param,
    sched_slice_param,
    timer_slack_param,
)
from .suspension_node import SuspensionNode
from .dds_transport import HEARTBEAT_WRITER, avoid_shared_memory, use_heartbeat_profile
from .rig_end import end_params, make_run_end


#: lockstep: how long the first answer waits for the plant's valve reader
_FIRST_ANSWER_WAIT = 5.0
#: the fail-safe's log line (_failsafe_zero): sent ms, last good stamp ns, detected ms,
#: the 0 V's own stamp ns ('' from a controller that did not log it yet); read by
#: benchmarks/failsafe.py and test/test_hil_plant_kill.py
FAILSAFE_LOG_RE = re.compile(r"fail-safe: 0 V sent ([0-9.]+) ms after the last good sample "
                             r"\(stamp (-?[0-9]+) ns, detected at ([0-9.]+) ms\)"
                             r"(?:; the 0 V is stamped (-?[0-9]+) ns)?")
#: the longest the loop sleeps without looking at the watchdog and the stop flag
_MAX_POLL = 0.05
#: what main() did to the middleware's transports, logged by the node
_TRANSPORT_NOTE = ""


class PiControllerNode(SuspensionNode, LifecycleNodeMixin):
    """PI controller: sprung_accel (Imu) -> valve_voltage (JointState effort, V)."""

    NAME = "pi_controller"
    GROUPS = ("controller",)
    MUTABLE_GROUPS = ("controller",)
    NODE_PARAMS = (
        sched_priority_param(), sched_slice_param(),
        cpu_affinity_param(),
        cpu_wake_latency_param(),
        timer_slack_param(),
        NodeParam("stale_ticks", 10,
                  "0 V and ERROR when no good sprung_accel came for longer than this many "
                  "ticks (realtime: steady clock; lockstep: sim time)", 1, 1_000_000, "ticks"),
        NodeParam("max_abs_accel", 500.0,
                  "|sprung_accel| beyond this is physically impossible: refused", 1e-3, 1e6,
                  "m/s^2"),
        NodeParam("failsafe_period", 0.1, "while stale, repeat the 0 V command this often",
                  1e-3, 60.0, "s"),
        NodeParam("wait_valve_subscribers", -1,
                  "lockstep: hold the first answer until valve_voltage has this many "
                  "subscribers (-1: 1 if integrated, else 0; +1 with a recorder)", -1, 100),
        NodeParam("actuator_pairing", "auto",
                  "laws that read actuator_state: exact = answer sample k once actuator_state k "
                  "is there too (waits); newest = answer on arrival with the newest "
                  "actuator_state within actuator_max_age_ticks (docs/CONTROL.md); auto = exact "
                  "in lockstep, newest in realtime", choices=("auto", "exact", "newest")),
        NodeParam("actuator_max_age_ticks", 10,
                  "realtime, laws that read actuator_state: answer sample k with the newest "
                  "actuator_state not newer than k and at most this much older; none: a bad "
                  "reading (held output)", 0, 1000, "ticks"),
        *end_params(),
        autostart_param(),
    )
    DEFERS_START_ERRORS = True

    def __init__(self) -> None:
        super().__init__()
        if self.start_error is not None:
            self._init_refused()
            return
        self.realtime = self.run_params.mode == "realtime"
        # lockstep judges staleness in sim time, which only the plant advances, and only
        # an integrated plant waits for this controller (otherwise it may run ahead of it)
        self.judged = self.realtime or self.run_params.configuration == "integrated"
        self.stale_ns = self.param("stale_ticks") * self.dt_ns
        self.repeat_ns = max(int(self.param("failsafe_period") * 1e9), 1)
        self.valve = ValveStates(self.dt_ns, self.repeat_ns)
        # the gate, the watchdog and the law: made by configure, from the parameters as
        # they are then; the counters are the node's, kept over configurations
        self.core: ControllerStep | None = None
        self.counts = StepCounts()
        self.pairing = False
        self.pub = None
        self._subs: list | None = None   # the 1 kHz inputs, opened by run() once configured
        self._release = False             # cleanup/error: run() closes the inputs
        self._fault: str | None = None    # an error while active, for on_deactivate
        self._actuator_sub = None  # realtime: drained before each answer (_take_actuator)
        self.undecodable = {"sprung_accel": 0, "actuator_state": 0}
        self.zero_commands = 0  # fail-safe, lifecycle and final 0 V commands (not answers)
        self.failsafe_sent_ms = float("nan")  # last trip: last good sample -> 0 V published
        self._reported = {"rejected": 0, "saturated": 0}
        self.run_end = make_run_end(self)
        self.encoder = JointStateEncoder("", "servo_valve")  # valve_voltage, pre-serialized
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.diagnostics = Diagnostics(self, self._status,
                                       counter=lambda: self.counts.answered)
        init_lifecycle(self, self._on_shutdown_transition)
        if _TRANSPORT_NOTE:
            self.get_logger().info(_TRANSPORT_NOTE)

    def _init_refused(self) -> None:
        """A start value refused with autostart false: only the lifecycle, for the client
        to hear configure refused (the value named) and shut the node down."""
        self.realtime = False
        self.valve = ValveStates(1_000_000, 100_000_000)
        self.core: ControllerStep | None = None  # what _status and on_shutdown read
        self.counts = StepCounts()
        self.pub = None
        self._fault = None
        self.diagnostics = Diagnostics(self, self._status,
                                       counter=lambda: self.counts.answered)
        init_lifecycle(self, self._on_shutdown_transition)

    # -- lifecycle transitions (loop/managed.py decides what the valve is told) -------
    def _controller_params(self) -> ControllerParams:
        """The controller group as its parameters are now (set while unconfigured)."""
        values = {name: self.get_parameter(f"controller.{name}").value
                  for name, _, _ in param_fields(ControllerParams)}
        return ControllerParams.from_mapping(values)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Build the law, the guard and the valve publisher; a bad value refuses, named."""
        if self.start_error is not None:
            self.get_logger().error(f"configure refused: {self.start_error}")
            return FAILURE
        try:
            params = self._controller_params()
            law = make_law(params, self.run_params.dt)
        except (ParameterError, ValueError) as exc:
            self.get_logger().error(f"configure refused: {exc}")
            return FAILURE
        self.core = ControllerStep(law, self.dt_ns, max_abs_accel=self.param("max_abs_accel"),
                                   stale_ns=self.stale_ns, repeat_ns=self.repeat_ns,
                                   judged=self.judged, counts=self.counts)
        self.pairing = law.needs_actuator_state
        # sprung_accel (sec, nanosec, accel) with actuator_state (travel, rate, force)
        self.pairs: ActuatorPairing[tuple[int, int, float], tuple[float, float, float]] = \
            ActuatorPairing(self._exact_pairing(), self.dt_ns,
                            self.param("actuator_max_age_ticks"))
        self.unpaired = self.pairs.unpaired
        self.pub = self.create_publisher(JointState, "valve_voltage", QOS_SAMPLES)
        need = self.param("wait_valve_subscribers")
        if need < 0:
            need = 1 if self.run_params.configuration == "integrated" else 0
        self._await_readers = 0 if self.realtime else need
        self.valve.configure()
        self._release = False
        self.get_logger().info(
            f"input guard: |a| <= {self.param('max_abs_accel'):g} m/s^2, stale after "
            f"{self.param('stale_ticks')} ticks"
            + ("" if self.judged else " (not judged: a lockstep plant that is not integrated "
               "does not wait for this controller)"))
        if self.run_params.configuration != "integrated":
            self.get_logger().info(
                f"configuration {self.run_params.configuration}: the plant ignores valve_voltage")
        self._log_gains("configured, inactive (valve 0 V): gains")
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Engage: the law from a reset state (integrators, filters, bias tracker)."""
        assert self.core is not None
        self.core.law.reset()
        self.valve.activate()
        self.get_logger().info("active: the law drives the valve (from a reset state)")
        self.diagnostics.publish()
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Disengage: 0 V now, held; an error while active leaves through here (ERROR)."""
        self._publish_zero(self.valve.deactivate(self._now_ns()))
        assert self.core is not None
        self.core.law.reset()
        if self._fault is not None:
            return TransitionCallbackReturn.ERROR
        self.get_logger().info("inactive: valve 0 V, held until activated")
        self.diagnostics.publish()
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.valve.cleanup()
        self._unconfigure()
        self.get_logger().info("unconfigured: valve publisher and inputs released")
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Error processing: the fail-safe 0 V (if not sent yet), then unconfigured."""
        zero = self.valve.error(self._now_ns())
        if zero is not None and self.pub is not None:
            self._publish_zero(zero)
        self.get_logger().error(f"error processing ({self._fault or 'a transition failed'}): "
                                "valve 0 V; unconfigured, configure to start again")
        self._fault = None
        self._unconfigure()
        self.diagnostics.publish()
        return SUCCESS

    def _on_shutdown_transition(self, state: LifecycleState) -> TransitionCallbackReturn:
        zero = self.valve.shutdown(self._now_ns())
        if zero is not None and self.pub is not None:
            self._publish_zero(zero)
        self.finish()
        return SUCCESS

    def _unconfigure(self) -> None:
        """Publisher now; the inputs once the hot loop is out (run() closes them)."""
        if self.pub is not None:
            self.pub.wait_for_all_acked(Duration(seconds=1.0))  # the 0 V reaches the valve
            self.destroy_publisher(self.pub)
            self.pub = None
        self.core = None
        self._release = True

    def _on_fault(self, exc: Exception) -> None:
        """An error while active: the fail-safe 0 V first, then deactivate -> error processing."""
        self._fault = f"{type(exc).__name__}: {exc}"
        self.get_logger().error(f"error while active: {self._fault}")
        self.trigger_deactivate()

    def _exact_pairing(self) -> bool:
        """auto: exact in lockstep (bit-exact, the plant waits), newest in realtime."""
        rule = self.param("actuator_pairing")
        return rule == "exact" or (rule == "auto" and not self.realtime)

    def _log_gains(self, what: str) -> None:
        assert self.core is not None
        p = self.core.law.params
        extra = (f", height_gain={p.height_gain:g} V/m, height_Ti={p.height_Ti:g} s"
                 if p.law != "pi" else "")
        self.get_logger().info(f"{what}: law {p.law}, kp={p.kp:g} V/(m/s^2), Ti={p.Ti:g} s, "
                               f"Td={p.Td:g} s, a_ref={p.a_ref:g}{extra}, "
                               f"u in [{p.u_min:g}, {p.u_max:g}] V"
                               + (" (with actuator_state)" if self.pairing else ""))

    # -- the staleness clock ----------------------------------------------------
    def _now_ns(self) -> int:
        """Steady wall time in realtime (what a valve holds a command for), else sim time."""
        return time.monotonic_ns() if self.realtime else self.get_clock().now().nanoseconds

    def _undecodable(self, topic: str, exc: ValueError) -> None:
        """Bytes that are not the message: no stamp to answer, so only counted (logged once)."""
        if self.undecodable[topic] == 0:
            self.get_logger().warning(f"{topic}: undecodable sample refused ({exc})")
        self.undecodable[topic] += 1

    def _on_accel(self, data: bytes) -> None:
        """sprung_accel sample (raw CDR: only header.stamp and linear_acceleration.z read)."""
        try:
            sec, nanosec, a = decode_imu(data)
        except ValueError as exc:
            self._undecodable("sprung_accel", exc)
            return
        t = sec * 1_000_000_000 + nanosec
        if not self.pairing:
            self._answer(sec, nanosec, t, a, None)
            return
        if self._actuator_sub is not None:
            self._take_actuator()
        for _, (s, ns, acc), reading in self.pairs.sample(t, (sec, nanosec, a)):
            self._answer(s, ns, s * 1_000_000_000 + ns, acc, reading)

    def _take_actuator(self) -> None:
        """Realtime: take the actuator_state samples that have arrived, newest last.

        Why: the plant sends actuator_state k right after sprung_accel k; when
        it arrives while sprung_accel k is being taken, it is sample k's own.
        """
        sub = self._actuator_sub
        with sub.handle:
            while (taken := sub.handle.take_message(JointState, True)) is not None:
                self._on_actuator(taken[0])

    def _on_actuator(self, data: bytes) -> None:
        """actuator_state sample (raw CDR: stamp, position[0], velocity[0], effort[0])."""
        try:
            sec, nanosec, (travel, rate, force) = decode_joint_state_heads(data)
        except ValueError as exc:
            self._undecodable("actuator_state", exc)
            return
        if travel is None or rate is None or force is None:  # not the plant's layout
            self.counts.actuator_rejected += 1
            return
        t = sec * 1_000_000_000 + nanosec
        for _, (s, ns, acc), reading in self.pairs.reading(t, (travel, rate, force)):
            self._answer(s, ns, s * 1_000_000_000 + ns, acc, reading)

    def _answer(self, sec: int, nanosec: int, t: int, a: float,
                actuator: tuple[float, float, float] | None) -> None:
        """Judge one reading (sprung_accel k, with its actuator_state if the law needs it).

        A law that needs actuator_state and got none (realtime: none recent
        enough, loop.pairing) has no reading: judged as non-finite, like a
        non-finite actuator_state. What to send is loop.controller_step's
        decision; inactive, the law is not run (activate resets it anyway).
        """
        valve = self.valve
        if not valve.configured:  # in flight across a cleanup: unconfigured answers nothing
            return
        # lockstep: a sample is judged at its own stamp, on the sim-time axis of /clock
        now = time.monotonic_ns() if self.realtime else t
        self.run_end.sample(now)
        out = self.core.offer(t, a, actuator, now, valve.drives)
        if out.zero:
            self._failsafe_zero(out, now)
        if out.recovered:
            self._recovered()
        if not out.answer:
            if out.fault is not None:
                self._on_fault(out.fault)
            return  # never answered twice, never out of order; a fault: not at all
        u = valve.answer(t, out.u, now)  # 0 V unless active
        data = self.encoder.encode(sec, nanosec, u)  # the sample's own stamp
        if self._await_readers:
            self._wait_for_valve_readers()
        self.pub.publish(data)

    def _wait_for_valve_readers(self) -> None:
        """Lockstep: hold the first answer until our writer has matched its readers.

        Why: the plant starts when its reader has matched this writer, but the
        writer's side of discovery can finish later; an answer published before
        that never reaches that (VOLATILE) reader: the plant would stall, a
        recorder would miss the answer to sample 0 (seen in test_run_suite).
        """
        need, self._await_readers = self._await_readers, 0
        deadline = time.monotonic() + _FIRST_ANSWER_WAIT
        while self.pub.get_subscription_count() < need and time.monotonic() < deadline:
            time.sleep(0.001)
        if self.pub.get_subscription_count() < need:
            self.get_logger().warning(
                f"valve_voltage has {self.pub.get_subscription_count()} of {need} subscribers "
                f"after {_FIRST_ANSWER_WAIT:g} s; answering anyway")

    # -- fail-safe -------------------------------------------------------------
    def _watch(self) -> None:
        """Go to 0 V when the input went stale, and keep saying so (the watchdog decides)."""
        core = self.core
        if core is None or core.watchdog is None:
            return
        now = self._now_ns()
        out = core.poll(now)
        if out.zero:
            self._failsafe_zero(out, now)

    def _between(self) -> None:
        """After every wake-up: the watchdog, the inactive hold, the rig mode's end."""
        self._watch()
        # the state first: active, no clock read (a sim-time read costs a few us a wake-up)
        if self.valve.state == INACTIVE and self.pub is not None \
                and (held := self.valve.poll(self._now_ns())) is not None:
            self._publish_zero(held)
        if self.run_end.enabled:
            now = time.monotonic_ns()
            reason = self.run_end.check(now)
            if reason is not None:
                self.get_logger().info(f"ending: {self.run_end.describe(reason, now)}")
                self.finish()

    def _poll_timeout(self) -> float:
        """Sleep until the watchdog's next deadline (at most _MAX_POLL): trips on time."""
        core = self.core
        wd = None if core is None else core.watchdog
        deadline = None if wd is None or not self.realtime else wd.next_deadline_ns()
        hold = self.valve.next_deadline_ns() if self.realtime else None
        if hold is not None:
            deadline = hold if deadline is None else min(deadline, hold)
        if deadline is None:
            return _MAX_POLL
        return min(_MAX_POLL, max(deadline - time.monotonic_ns(), 0) * 1e-9)

    def _failsafe_zero(self, out: Outcome, now: int) -> None:
        """The core's 0 V: sent first (logging and diagnostics may take their time); a trip
        (the fail-safe begins: the core reset the law) is logged with the very command."""
        self._publish_zero(ZeroCommand(out.zero_stamp_ns, "fail-safe"))
        if out.action is not Action.TRIP:
            return
        wd = self.core.watchdog
        assert wd is not None
        age = wd.age_ns(now) or 0
        sent = wd.age_ns(self._now_ns()) or 0
        self.failsafe_sent_ms = sent * 1e-6
        self.get_logger().error(
            f"sprung_accel stale: no good sample for {age * 1e-6:.1f} ms (limit "
            f"{self.stale_ns * 1e-6:g} ms): valve 0 V, integrator reset")
        self.get_logger().info(
            f"fail-safe: 0 V sent {sent * 1e-6:.3f} ms after the last good sample "
            f"(stamp {wd.last_stamp_ns} ns, detected at {age * 1e-6:.3f} ms); the 0 V is "
            f"stamped {out.zero_stamp_ns} ns")
        self.diagnostics.publish()  # the ERROR now, not at the next 1 Hz report

    def _publish_zero(self, zero: ZeroCommand) -> None:
        assert self.pub is not None
        sec, nanosec = divmod(zero.stamp_ns, 1_000_000_000)
        self.pub.publish(self.encoder.encode(sec, nanosec, 0.0))
        self.zero_commands += 1

    def _recovered(self) -> None:
        """The first good sample after a trip: the core resumed from a reset integrator."""
        self.get_logger().info("sprung_accel back: control resumes from a reset integrator",
                               throttle_duration_sec=1.0)
        self.diagnostics.publish()

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        changes = {}
        for p in params:
            if p.name.startswith("controller."):
                value = p.value
                if isinstance(value, int) and not isinstance(value, bool):
                    value = float(value)
                changes[p.name[len("controller."):]] = value
        if not changes or self.core is None:  # unconfigured: configure validates them
            return SetParametersResult(successful=True)
        try:
            self.core.law.set_gains(**changes)  # the integrals are kept: a bumpless gain change
        except (ParameterError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._log_gains("gains changed")
        return SetParametersResult(successful=True)

    def _status(self) -> tuple[int, str, dict[str, object]]:
        v = self.valve
        managed: dict[str, object] = {
            "lifecycle_state": v.state, "activations": v.activations,
            "inactive_answers": v.zero_answers, "held_zero_commands": v.held_zeros}
        counts, core = self.counts, self.core
        if core is None:
            return OK, f"{v.state}: no valve commands (configure, then activate)", {
                **managed, "answered": counts.answered}
        law, g, wd = core.law, core.gate, core.watchdog
        p = law.params
        age = core.input_age_ns(self._now_ns())
        new_rejected = g.rejected - self._reported["rejected"]
        new_saturated = counts.saturated - self._reported["saturated"]
        self._reported = {"rejected": g.rejected, "saturated": counts.saturated}
        if core.failsafe:
            level, text = ERROR, (f"sprung_accel stale for {(age or 0) * 1e-6:.0f} ms: "
                                  "valve 0 V until fresh data")
        elif g.state is StreamState.WAITING:
            level, text = WARN, "waiting for sprung_accel"
        elif not v.drives:
            level, text = OK, f"{v.state}: valve 0 V (activate to engage)"
        else:
            problems = []
            if new_rejected:
                problems.append(f"{new_rejected} sample(s) rejected")
            if new_saturated:
                problems.append(f"output saturated on {new_saturated} sample(s)")
            level, text = (WARN if problems else OK), ("; ".join(problems) or "running")
        values: dict[str, object] = {
            "answered": counts.answered, "held_answers": counts.held,
            "rejected_samples": g.rejected, **g.summary(),
            "stale_events": 0 if wd is None else wd.trips,
            "failsafe_sent_ms": self.failsafe_sent_ms,
            "input_age_ms": -1.0 if age is None else age * 1e-6,
            "stale_timeout_ms": self.stale_ns * 1e-6, "failsafe": core.failsafe,
            "saturated_samples": counts.saturated, "saturated_last_period": new_saturated,
            "saturated_now": law.saturated, "law": p.law,
            "undecodable_sprung_accel": self.undecodable["sprung_accel"],
            **({"unpaired_sprung_accel": self.unpaired["sprung_accel"],
                "unpaired_actuator_state": self.unpaired["actuator_state"],
                "rejected_actuator_state": counts.actuator_rejected,
                "undecodable_actuator_state": self.undecodable["actuator_state"],
                "pairing": "exact" if self.pairs.exact else "newest",
                **{f"actuator_age_{i}_ticks": n
                   for i, n in enumerate(self.pairs.age_counts)}}
               if self.pairing else {}),
            "kp": p.kp, "Ti": p.Ti, "Td": p.Td,
            "u_min": p.u_min, "u_max": p.u_max,
            "last_voltage": law.output if v.drives else 0.0, **managed,
        }
        return level, text, values

    def run(self) -> int:
        """Autostart (or wait for a client), then the hot loop whenever configured."""
        if self.get_parameter("autostart").value:
            why = autostart(self)
            if why is not None:
                self.get_logger().error(f"autostart: {why}")
                self.finish(EXIT_ERROR)
        else:
            self.get_logger().info("unconfigured: waiting for a lifecycle client "
                                   "(pneumatic-suspension lifecycle pi_controller configure)")
        wake = quiet_gc = None
        started = False  # the start-up work below is done once, at the first configure
        try:
            while not self.done and not STOP:
                if not self.valve.configured:
                    self._spin_services()
                    continue
                if not started:
                    # the slow start-up work before the readers exist (plant.run says why):
                    # pinned (cpu_affinity on: the CPU beside the plant's, DDS threads too),
                    # the PM QoS request held, the heap collected and frozen (HotLoop's
                    # GcQuiet nests inside)
                    started = True
                    pin_process("controller", self.param("cpu_affinity"), self.run_params.mode,
                                self.get_logger())
                    wake = hold_cpu_wake_latency(self.param("cpu_wake_latency"),
                                                 self.get_logger())
                    quiet_gc = GcQuiet()
                subs = self._open_inputs()
                if subs is None:  # stopped (or gave up) while waiting for its inputs
                    break
                self._spin_hot(subs)
                self._close_inputs()
        finally:
            if quiet_gc is not None:
                quiet_gc.close()
            if wake is not None:
                wake.close()
        self.on_shutdown()
        return self.exit_code

    def _spin_services(self, period: float = 0.05) -> None:
        """Unconfigured: only the node's services (lifecycle, parameters) and timers."""
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)
        try:
            while not self.done and not STOP and not self.valve.configured:
                executor.spin_once(timeout_sec=period)
        finally:
            executor.remove_node(self)
            executor.shutdown()

    def _open_inputs(self) -> list | None:
        inputs = [(Imu, "sprung_accel", self._on_accel)]
        if self.pairing:
            # realtime: actuator_state first, so a wake-up with both ready takes it first
            at = 1 if self.pairs.exact else 0
            inputs.insert(at, (JointState, "actuator_state", self._on_actuator))
        raw = ("sprung_accel", "actuator_state")  # decoded here (wire, wire_state)
        subs = self.open_sample_inputs(inputs, raw=raw)
        if subs is None:
            return None
        if self.pairing and not self.pairs.exact:
            self._actuator_sub = subs[0]
        self._subs = subs
        self._answered_sub = subs[[topic for _, topic, _ in inputs].index("sprung_accel")]
        return subs

    def _spin_hot(self, subs: list) -> None:
        """HotLoop until finished, or cleanup/error processing released the inputs."""
        # HotLoop services the node after an answer, not as the next sample comes
        hot = HotLoop(self, subs, service_after=[self._answered_sub])
        try:
            while not self.done and not STOP and not self._release:
                hot.spin(self._poll_timeout())
                self._between()
        finally:
            hot.close()

    def _close_inputs(self) -> None:
        if self._release and self._subs is not None:
            for sub in self._subs:
                self.destroy_subscription(sub)
            self._subs = self._actuator_sub = None
        self._release = False

    def on_shutdown(self) -> None:
        """Leave the valve at 0 V: a last command, acknowledged before the process goes."""
        counts, core = self.counts, self.core
        if self.pub is None or core is None:
            self.get_logger().info(f"{self.valve.state}: no valve publisher, nothing to send; "
                                   f"answered {counts.answered} samples")
            return
        self._publish_zero(ZeroCommand(core.shutdown(self._now_ns()), "fail-safe"))
        acked = self.pub.wait_for_all_acked(Duration(seconds=1.0))
        g, wd = core.gate, core.watchdog
        self.get_logger().info(
            f"final command 0 V sent{'' if acked else ' (not acknowledged within 1 s)'}; "
            f"summary: answered {counts.answered} samples, rejected {g.rejected} "
            f"(non-finite {g.counts[Verdict.NON_FINITE]}, out of range "
            f"{g.counts[Verdict.OUT_OF_RANGE]}, duplicate {g.counts[Verdict.DUPLICATE]}, "
            f"out of order {g.counts[Verdict.OUT_OF_ORDER]}), held {counts.held}, stale "
            f"{0 if wd is None else wd.trips} time(s), saturated {counts.saturated}; "
            f"published {counts.answered + self.zero_commands} valve commands "
            f"({self.zero_commands} of "
            "them 0 V fail-safe/final)"
            + (f"; unpaired sprung_accel {self.unpaired['sprung_accel']}, actuator_state "
               f"{self.unpaired['actuator_state']}; actuator_state paired ("
               f"{'exact' if self.pairs.exact else 'newest'}) 0/1/2/3+ ticks old: "
               + "/".join(str(n) for n in self.pairs.age_counts) if self.pairing else ""))


def main(argv: list[str] | None = None) -> None:
    global _TRANSPORT_NOTE
    # before rclpy.init creates the participant; the valve writer's heartbeat every 50 ms,
    # as the plant's (dds_transport.use_heartbeat_profile says why), in the same file or
    # (not LOCALHOST) its own
    _TRANSPORT_NOTE = avoid_shared_memory(writers=HEARTBEAT_WRITER)
    use_heartbeat_profile()
    raise SystemExit(run_node(PiControllerNode, argv))


if __name__ == "__main__":
    main()
