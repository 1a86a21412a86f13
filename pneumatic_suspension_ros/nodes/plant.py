"""plant: the quarter car (model.plant.QuarterCarPlant) ticking at 1 kHz.

Lockstep: the plant owns sim time. It publishes /clock and advances k -> k+1
only when road sample k and (integrated) the controller's answer stamped t_k
have arrived, in the order of ARCHITECTURE.md's reference loop, so a run
equals model.simulate.run_closed_loop bit for bit.

Realtime (hardware-in-the-loop): ticks against the steady clock; a late tick
is caught up by stepping the missed ticks (sim time never stretches), and the
latest valve voltage and road height are held.

Inputs are judged by model.safety.SampleGate (docs/HIL.md): a valve voltage
or road height that is not finite or beyond its bound is refused, counted,
and the last good value is held (in lockstep the sample is stepped with it
rather than stalling the run).
"""

from __future__ import annotations

import json
import math
import time
from array import array
from pathlib import Path

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, Imu, JointState

from ..model.health import LatencyHistogram
from ..model.params import Configuration, SuiteConfig
from ..model.plant import PlantDivergedError, PlantSample
from ..model.safety import GateLimits, SampleGate, Verdict
from ..model.simulate import build_plant
from .common import (
    ERROR,
    EXIT_ERROR,
    OK,
    QOS_CLOCK,
    QOS_SAMPLES,
    SampleInput,
    STOP,
    WARN,
    Diagnostics,
    HotLoop,
    NodeParam,
    SuspensionNode,
    index_of,
    run_node,
    sched_priority_param,
    stamp_of,
)

_RING = 1 << 14  # publish times kept for the latency of late answers
_FIELDS = PlantSample.field_names()  # suspension_state.name, set once
_WARN_EVERY_NS = 1_000_000_000  # refused inputs: at most one warning line a second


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
        NodeParam("wait_timeout", 30.0, "give up when the loop's peers do not appear",
                  0.0, 3600.0, "s"),
        NodeParam("stall_timeout", 10.0,
                  "lockstep: error out when road or valve sample k does not come",
                  0.0, 3600.0, "s"),
        NodeParam("answer_window", 0.0008,
                  "realtime: how long after its tick the plant waits for the answer to "
                  "that sample before stepping with the last voltage held", 0.0, 0.1, "s"),
        NodeParam("settle_time", 0.5, "realtime: wait this long after the peers appeared "
                  "before the first tick", 0.0, 60.0, "s"),
        NodeParam("stats_path", "", "write timing statistics as JSON here at exit"),
        NodeParam("frame_id", "sprung_mass", "header.frame_id of the published samples"),
        NodeParam("max_abs_valve_voltage", 1000.0,
                  "valve_voltage beyond this is refused (last good held)", 1e-3, 1e9, "V"),
        NodeParam("max_abs_road_height", 2.0,
                  "road_height beyond this is refused (last good held)", 1e-3, 1e3, "m"),
        sched_priority_param(),
    )

    def __init__(self) -> None:
        super().__init__()
        cfg = SuiteConfig(run=self.run_params, **self.groups)
        self.cfg = cfg
        self.plant = build_plant(cfg)
        self.active = cfg.configuration is Configuration.INTEGRATED
        self.lockstep = self.run_params.mode == "lockstep"
        self.N = cfg.n_steps
        self.k = 0
        self._road: dict[int, float] = {}
        self._u: dict[int, float] = {}
        self._u_last = 0.0
        self._u_last_k = -1
        self._h_last = 0.0
        self._t_pub = array("q", bytes(8 * _RING))
        # bounded: a list of every latency grew the soak's RSS by ~2 MB a minute
        self.latency = LatencyHistogram(resolution=1e-5, limit=1.0)
        self.valve_gate = SampleGate(
            GateLimits.symmetric(self.param("max_abs_valve_voltage")), ordered=False)
        self.road_gate = SampleGate(
            GateLimits.symmetric(self.param("max_abs_road_height")), ordered=False)
        self._u_good = 0.0   # lockstep: the last good voltage, for a refused answer
        self._h_good = 0.0   # the last good road height, for a refused sample
        self._warned_ns = {"valve": 0, "road": 0}
        self._reported_rejections = 0
        self._valve_seen_ns: int | None = None
        self.counts = {"overruns": 0, "late_ticks": 0, "rejected_voltages": 0,
                       "ignored_voltages": 0, "road_held": 0, "max_lag_sample": 0,
                       "late_answers": 0, "max_lag_ms": 0.0, "mean_lag_ms": 0.0}
        self.drift_ms = math.nan
        self.wall = math.nan
        self.state_text = "waiting for peers"
        self.level = OK

        self.pub_accel = self.create_publisher(Imu, "sprung_accel", QOS_SAMPLES)
        self.pub_disp = self.create_publisher(PointStamped, "sprung_displacement", QOS_SAMPLES)
        self.pub_pressure = self.create_publisher(FluidPressure, "air_spring_pressure",
                                                  QOS_SAMPLES)
        self.pub_state = self.create_publisher(JointState, "suspension_state", QOS_SAMPLES)
        self.pub_clock = self.create_publisher(Clock, "/clock", QOS_CLOCK)
        # prebuilt messages, mutated per tick (no per-sample allocation but the stamp)
        frame = self.param("frame_id")
        self.msg_accel = Imu()
        self.msg_accel.header.frame_id = frame
        self.msg_accel.orientation_covariance[0] = -1.0  # no orientation estimate
        self.msg_accel.angular_velocity_covariance[0] = -1.0
        self.msg_disp = PointStamped()
        self.msg_disp.header.frame_id = frame
        self.msg_pressure = FluidPressure()
        self.msg_pressure.header.frame_id = frame
        self.msg_state = JointState()
        self.msg_state.header.frame_id = frame
        self.msg_state.name = list(_FIELDS)
        self.msg_clock = Clock()
        self.diagnostics = Diagnostics(self, self._status, counter=lambda: self.k)
        self.get_logger().info(
            f"{cfg.configuration.value} plant, {self.run_params.mode}, "
            f"{self.N + 1} samples of dt={self.run_params.dt:g} s, "
            f"{self.plant.substeps} RK4 sub-steps")

    # -- inputs -------------------------------------------------------------
    def _refused(self, what: str, k: int, value: float, verdict: Verdict, held: float) -> None:
        """Count is the gate's; say so in the log, at most once a second per input."""
        now = time.monotonic_ns()
        if now - self._warned_ns[what] >= _WARN_EVERY_NS:
            self._warned_ns[what] = now
            gate = self.valve_gate if what == "valve" else self.road_gate
            self.get_logger().warning(
                f"refused {what} sample {k}: {value!r} ({verdict.value.replace('_', ' ')}); "
                f"holding {held:g} ({gate.rejected} refused so far)")

    def _on_road(self, msg: PointStamped) -> None:
        k = index_of(msg.header.stamp, self.dt_ns)
        h = msg.point.z
        verdict = self.road_gate.offer(h, None, time.monotonic_ns())
        if verdict.accepted:
            self._h_good = h
        else:
            self._refused("road", k, h, verdict, self._h_good)
            h = self._h_good
        self._road[k] = h

    def _on_valve(self, msg: JointState) -> None:
        now = time.monotonic_ns()
        k = index_of(msg.header.stamp, self.dt_ns)
        if not self.active:  # passive/pneumatic have no valve: answers are ignored
            self.counts["ignored_voltages"] += 1
            return
        if k < self.k - (0 if self.lockstep else _RING):
            self.counts["rejected_voltages"] += 1  # an answer to a sample long gone
            return
        u = msg.effort[0] if len(msg.effort) else math.nan
        verdict = self.valve_gate.offer(u, None, now)
        if not verdict.accepted:
            self.counts["rejected_voltages"] += 1
            held = self._u_good if self.lockstep else self._u_last
            self._refused("valve", k, u, verdict, held)
            if self.lockstep:
                self._u[k] = held   # sample k is answered, with the last good voltage
            elif k > self._u_last_k:
                self._u_last_k = k  # answered (held): no need to wait for it
            return
        self._valve_seen_ns = now
        # the first answer to a published sample; not a fail-safe command stamped ahead
        if k <= min(self.k, self.N) and self._t_pub[k % _RING] and k >= self.k - _RING:
            self.latency.add((now - self._t_pub[k % _RING]) * 1e-9)
            self._t_pub[k % _RING] = 0
        if self.lockstep:
            self._u[k] = u
            self._u_good = u
        elif k > self._u_last_k:
            self._u_last, self._u_last_k = u, k

    # -- outputs ------------------------------------------------------------
    def _publish(self, k: int, s: PlantSample) -> None:
        stamp = stamp_of(k * self.dt_ns, Time())
        m = self.msg_accel
        m.header.stamp = stamp
        m.linear_acceleration.z = s.sprung_accel
        self.pub_accel.publish(m)  # first: the controller's critical path
        self._t_pub[k % _RING] = time.monotonic_ns()
        m = self.msg_state
        m.header.stamp = stamp
        m.position = array("d", [getattr(s, name) for name in _FIELDS])
        self.pub_state.publish(m)
        m = self.msg_disp
        m.header.stamp = stamp
        m.point.z = s.sprung_displacement
        self.pub_disp.publish(m)
        m = self.msg_pressure
        m.header.stamp = stamp
        m.fluid_pressure = s.air_spring_pressure
        self.pub_pressure.publish(m)
        if k % self.param("clock_every") == 0 or k == self.N:
            self.msg_clock.clock = stamp
            self.pub_clock.publish(self.msg_clock)

    # -- loops --------------------------------------------------------------
    def run(self) -> int:
        inputs: list[SampleInput] = [(PointStamped, "road_height", self._on_road)]
        valve: SampleInput = (JointState, "valve_voltage", self._on_valve)
        if self.active:  # waited for; otherwise heard only to count what is ignored
            inputs.append(valve)
        subs = self.open_sample_inputs(inputs, self.param("wait_timeout"))
        if subs is None:
            self.on_shutdown()
            return self.exit_code
        if not self.active:
            subs.append(self.create_subscription(*valve, QOS_SAMPLES))
        self.sub_road, self.sub_valve = subs
        hot = HotLoop(self, [self.sub_valve, self.sub_road])
        try:
            if not self._wait_peers(hot):
                return self.exit_code
            self.state_text = "running"
            t0 = time.monotonic()
            if self.lockstep:
                self._run_lockstep(hot)
            else:
                self._run_realtime(hot)
            self.wall = time.monotonic() - t0
            if not self.done:  # finished the run (not stopped)
                self.state_text = "finished"
                for pub in (self.pub_accel, self.pub_state, self.pub_disp, self.pub_pressure):
                    pub.wait_for_all_acked(Duration(seconds=5.0))
                self._final_status()
        except PlantDivergedError as exc:
            self.level, self.state_text = ERROR, f"diverged: {exc}"
            self.get_logger().error(f"plant diverged at sample {self.k}: {exc}; stopping")
            self._final_status()
            self.exit_code = EXIT_ERROR
        finally:
            hot.close()
        self.on_shutdown()
        return self.exit_code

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
        need_accel = self.param("wait_accel_subscribers")
        if need_accel < 0:
            need_accel = 1 if self.active else 0
        need_state = self.param("wait_state_subscribers")
        need_sensor = self.param("wait_sensor_subscribers")
        deadline = time.monotonic() + self.param("wait_timeout")
        while not STOP:
            missing = []
            if self.pub_accel.get_subscription_count() < need_accel:
                missing.append(f"{need_accel} sprung_accel subscriber(s) (pi_controller)")
            if self.pub_state.get_subscription_count() < need_state:
                missing.append(f"{need_state} suspension_state subscriber(s) (rms_metrics)")
            for pub in (self.pub_disp, self.pub_pressure):
                if pub.get_subscription_count() < need_sensor:
                    missing.append(f"{need_sensor} {pub.topic_name} subscriber(s) (recorder)")
            if 0 not in self._road:
                missing.append("road_height sample 0 (road_profile)")
            if self.active and self.sub_valve.get_publisher_count() < 1:
                missing.append("a valve_voltage publisher (pi_controller)")
            if not missing:
                return self._settle(hot)
            self.state_text = "waiting for " + ", ".join(missing)
            if time.monotonic() > deadline:
                return self._fail("gave up waiting for " + ", ".join(missing))
            hot.spin(0.05)
        return False

    def _settle(self, hot: HotLoop) -> bool:
        """Realtime: let discovery finish on the peers' side too before the clock starts.

        Why: get_subscription_count() says our writer matched the controller's
        reader, not that its reader matched our writer; samples sent in between
        arrive only after the reliability repair, ~150 ms late (measured), which
        a realtime loop cannot afford. Lockstep needs no settling: its readers
        subscribe only once our writer exists (open_sample_inputs), so they
        have matched it before it matches them.
        """
        if self.lockstep:
            return True
        until = time.monotonic() + self.param("settle_time")
        while not STOP and time.monotonic() < until:
            hot.spin(0.01)
        return not STOP

    def _take(self, hot: HotLoop, store: dict[int, float], k: int, what: str) -> float | None:
        """Block (lockstep) until sample k of `store` arrives; None when stopped."""
        if k in store:
            return store.pop(k)
        deadline = time.monotonic() + self.param("stall_timeout")
        while not STOP:
            hot.spin(0.1)
            if k in store:
                return store.pop(k)
            if time.monotonic() > deadline:
                self._fail(f"lockstep stalled: no {what} for sample {k} "
                           f"(t={k * self.run_params.dt:.3f} s) within "
                           f"{self.param('stall_timeout'):g} s")
                return None
        return None

    def _run_lockstep(self, hot: HotLoop) -> None:
        plant, n, active = self.plant, self.N, self.active
        road, volts = self._road, self._u
        for k in range(n + 1):
            self.k = k
            h = self._take(hot, road, k, "road_height")
            if h is None:
                return
            s = plant.sample(h)                       # the reference loop, in order
            self._publish(k, s)
            if active:
                u = self._take(hot, volts, k, "valve_voltage")
                if u is None:
                    return
            else:
                u = 0.0
                if k % 20 == 0:
                    hot.spin(0.0)  # keep the road's queue drained
            if k < n:
                plant.step(u, h)
        self.k = n + 1

    def _run_realtime(self, hot: HotLoop) -> None:
        plant, n, dt_ns = self.plant, self.N, self.dt_ns
        road = self._road
        counts = self.counts
        t0 = time.monotonic_ns()
        max_lag = prev_lag = sum_lag = 0
        window_ns = int(self.param("answer_window") * 1e9)
        for k in range(n + 1):
            self.k = k
            deadline = t0 + k * dt_ns
            now = time.monotonic_ns()
            while now < deadline:
                hot.spin((deadline - now) * 1e-9)
                now = time.monotonic_ns()
                if STOP:
                    return
            lag = now - deadline
            if lag > max_lag:
                max_lag = lag
                counts["max_lag_sample"] = k
            if lag >= dt_ns:  # started after the next tick was due: caught up
                counts["late_ticks"] += 1
                if prev_lag < dt_ns:  # an overrun is one fall behind, however long
                    counts["overruns"] += 1
            prev_lag = lag
            sum_lag += lag
            h = road.pop(k, None)
            if h is None:
                counts["road_held"] += 1
                h = self._h_last
            else:
                self._h_last = h
                for old in [i for i in road if i < k]:
                    del road[old]
            s = plant.sample(h)
            self._publish(k, s)
            if k < n:
                u = 0.0
                if self.active:
                    u = self._await_answer(hot, k, deadline + window_ns)
                plant.step(u, h)
            hot.spin(0.0)
        self.k = n + 1
        # wall minus sim time when the final sample was taken (its tick's lag)
        self.drift_ms = prev_lag * 1e-6
        counts["max_lag_ms"] = max_lag * 1e-6
        counts["mean_lag_ms"] = sum_lag / (n + 1) * 1e-6

    def _await_answer(self, hot: HotLoop, k: int, until_ns: int) -> float:
        """Realtime: the answer to sample k if it comes by until_ns, else the last one held.

        Why wait at all: stepping with the answer to k-1 adds a sample of delay
        to a loop whose ultimate frequency is near Nyquist (MODEL_NOTES item 8).
        """
        now = time.monotonic_ns()
        while self._u_last_k < k and now < until_ns:
            hot.spin((until_ns - now) * 1e-9)
            now = time.monotonic_ns()
        if self._u_last_k < k:
            self.counts["late_answers"] += 1
        return self._u_last

    # -- reporting ------------------------------------------------------------
    def stats(self) -> dict[str, float | int | str]:
        p50, p99, p999 = self.latency.percentiles((50, 99, 99.9))
        ticks = min(self.k, self.N + 1)
        sim = max(ticks - 1, 0) * self.run_params.dt
        return {
            "configuration": self.cfg.configuration.value,
            "mode": self.run_params.mode,
            "samples": ticks,
            "samples_expected": self.N + 1,
            "sim_time_s": sim,
            "wall_time_s": self.wall,
            "real_time_factor": sim / self.wall if self.wall and self.wall > 0 else math.nan,
            "tick_rate_hz": max(ticks - 1, 0) / self.wall if self.wall and self.wall > 0
            else math.nan,
            "overruns": self.counts["overruns"],
            "late_ticks": self.counts["late_ticks"],
            "max_lag_ms": self.counts["max_lag_ms"],
            "max_lag_sample": self.counts["max_lag_sample"],
            "mean_lag_ms": self.counts["mean_lag_ms"],
            "drift_ms": self.drift_ms,
            "road_held": self.counts["road_held"],
            "rejected_voltages": self.counts["rejected_voltages"],
            "ignored_voltages": self.counts["ignored_voltages"],
            "late_answers": self.counts["late_answers"],
            "latency_samples": len(self.latency),
            "latency_max_ms": self.latency.max * 1e3 if len(self.latency) else math.nan,
            "valve_refused": self.valve_gate.rejected,
            "road_refused": self.road_gate.rejected,
            "latency_p50_ms": p50 * 1e3,
            "latency_p99_ms": p99 * 1e3,
            "latency_p999_ms": p999 * 1e3,
        }

    def _status(self) -> tuple[int, str, dict[str, object]]:
        level, text = self.level, self.state_text
        refused = self.valve_gate.rejected + self.road_gate.rejected
        new_refused = refused - self._reported_rejections
        self._reported_rejections = refused
        if level == OK and (self.counts["late_ticks"] or new_refused):
            level = WARN
            if new_refused:
                text = f"{text}; {new_refused} input sample(s) refused, last good held"
        values: dict[str, object] = {"sample": self.k, "sim_time": self.k * self.run_params.dt}
        values.update({k: v for k, v in self.counts.items()})
        values.update(self.valve_gate.summary("valve_"))
        values.update(self.road_gate.summary("road_"))
        values["valve_latency_samples"] = len(self.latency)
        if len(self.latency):
            values["valve_latency_last_ms"] = self.latency.last * 1e3
        if self.active and not self.lockstep:
            seen = self._valve_seen_ns
            values["valve_age_ms"] = (-1.0 if seen is None
                                      else (time.monotonic_ns() - seen) * 1e-6)
        return level, text, values

    def on_shutdown(self) -> None:
        st = self.stats()
        self.get_logger().info(
            "summary: {samples}/{samples_expected} samples, sim {sim_time_s:.3f} s in "
            "wall {wall_time_s:.3f} s (RTF {real_time_factor:.3f}, {tick_rate_hz:.1f} ticks/s), "
            "overruns {overruns}, late ticks {late_ticks}, late answers {late_answers}, "
            "lag mean/max {mean_lag_ms:.3f}/{max_lag_ms:.3f} ms, "
            "drift {drift_ms:.3f} ms, road held {road_held}, rejected voltages "
            "{rejected_voltages}, sample->valve latency p50/p99/p99.9 "
            "{latency_p50_ms:.3f}/{latency_p99_ms:.3f}/{latency_p999_ms:.3f} ms".format(**st))
        path = self.param("stats_path")
        if path:
            try:
                Path(path).write_text(json.dumps(st, indent=2, allow_nan=True) + "\n")
            except OSError as exc:
                self.get_logger().error(f"stats_path {path!r}: cannot write: {exc.strerror}")


def main(argv: list[str] | None = None) -> None:
    raise SystemExit(run_node(PlantNode, argv))


if __name__ == "__main__":
    main()
