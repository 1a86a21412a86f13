"""road_profile: the road height under the tyre (model.road), one sample per tick.

Lockstep: follows /clock and keeps `lookahead` seconds of samples published
ahead of sim time, so the plant never waits for the road. Realtime: sample 0
first, until its readers acknowledged it (both sides of discovery matched),
then sample k at t0 + k*dt of the steady clock, catching up (never skipping an
index) when late. A /clock more than `max_clock_jump` ahead of the last good
one (a foreign clock on the domain) is refused and counted (model.safety).

Managed (docs/NODES.md "Lifecycle"; nodes/lifecycle.ManagedHardware): the
road is the loop's excitation. Unconfigured: no road built, no publisher.
Configure builds the road from the parameters (a bad value refuses it,
named) and makes the publisher. Inactive: follows /clock, publishes nothing:
the road does not advance. Active: publishes as above (waiting for its
subscribers first). Deactivate stops before the next sample (none is
published after the reply); activate resumes at that sample (realtime: the
clock re-anchored so it is due at once, the pause is not counted late).
"""

from __future__ import annotations

import time

from geometry_msgs.msg import PointStamped
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock

from ..model.road import make_road
from ..model.safety import SampleGate
from ..wire import PointStampedEncoder
from .dds_transport import use_heartbeat_profile
from .diagnostics import OK, WARN, Diagnostics
from .hot_loop import HotLoop
from .lifecycle import ManagedHardware, autostart_param
from .params import NodeParam
from .process import STOP, run_node
from .qos import QOS_CLOCK, QOS_SAMPLES
from .scheduling import sched_priority_param, sched_slice_param
from .stamps import index_of
from .suspension_node import SuspensionNode


#: realtime: how long sample 0 may wait for its acknowledgement before the clock starts
FIRST_ACK_TIMEOUT_S = 5.0


class RoadProfileNode(SuspensionNode, ManagedHardware):
    """Road profile publisher: road_height (PointStamped point.z, m) at 1 kHz."""

    NAME = "road_profile"
    GROUPS = ("road",)
    NODE_PARAMS = (
        NodeParam("lookahead", 0.05, "lockstep: publish this far ahead of /clock", 0.0, 10.0,
                  "s"),
        NodeParam("wait_subscribers", 1, "start when road_height has this many subscribers",
                  0, 100),
        NodeParam("exit_on_complete", True,
                  "exit 0 once the last sample is published and acknowledged"),
        NodeParam("frame_id", "road", "header.frame_id of road_height"),
        NodeParam("max_clock_jump", 1.0,
                  "lockstep: refuse a /clock this far ahead of the last good one", 1e-3, 1e6,
                  "s"),
        sched_priority_param(), sched_slice_param(),
        autostart_param(),
    )
    DEFERS_START_ERRORS = True

    def __init__(self) -> None:
        super().__init__()
        self.next_k = 0            # the next sample index to publish
        self.clock_k = -1          # the newest sim-time sample index seen on /clock
        self.late = 0
        self.pub = None
        self.sub_clock = None
        self.diagnostics = Diagnostics(self, lambda: self.managed_status(self._status),
                                       counter=lambda: self.next_k)
        self.init_hardware()

    def configure_hardware(self) -> None:
        """The parameters applied: the road built, the publisher and /clock reader made."""
        self.road = make_road(self.groups["road"], self.run_params.dt, self.run_params.duration)
        self.N = self.n_steps
        self.next_k = 0
        self.clock_k = -1
        self.late = 0
        self.pub = self.create_publisher(PointStamped, "road_height", QOS_SAMPLES)
        # pre-serialized (wire.py): a message object serialized by rclpy cost ~15 us of the
        # ~70 us of CPU a sample took here in lockstep (docs/NODES.md, "Hot path")
        self.encoder = PointStampedEncoder(self.param("frame_id"))
        self.lockstep = self.run_params.mode == "lockstep"
        self.ahead = int(round(self.param("lookahead") / self.run_params.dt))
        self.sub_clock = self.create_subscription(Clock, "/clock", self._on_clock, QOS_CLOCK)
        self.clock_gate = SampleGate(ordered=False, max_jump=self.param("max_clock_jump"))
        self._reported_clock_rejects = 0
        self._started = False  # realtime: sample 0 out and heard (its first activation)
        p = self.groups["road"]
        self.get_logger().info(f"{p.profile} road, {self.N + 1} samples, {self.run_params.mode}")

    def _on_clock(self, msg: Clock) -> None:
        t = msg.clock.sec + msg.clock.nanosec * 1e-9
        verdict = self.clock_gate.offer(t, None, time.monotonic_ns())
        if not verdict.accepted:
            self.get_logger().warning(
                f"refused /clock {t:.6g} s: more than {self.param('max_clock_jump'):g} s "
                f"ahead of {self.clock_gate.last_value:.6g} s; following the last good time",
                throttle_duration_sec=1.0)
            return
        self.clock_k = max(self.clock_k, index_of(msg.clock, self.dt_ns))

    def _publish_until(self, last: int) -> None:
        last = min(last, self.N)
        dt_ns, encode, publish, height_at = (self.dt_ns, self.encoder.encode, self.pub.publish,
                                             self.road.height_at)
        for k in range(self.next_k, last + 1):
            sec, nanosec = divmod(k * dt_ns, 1_000_000_000)
            publish(encode(sec, nanosec, height_at(k)))
        self.next_k = max(self.next_k, last + 1)

    def release_hardware(self) -> None:
        if self.sub_clock is not None:
            self.destroy_subscription(self.sub_clock)
        if self.pub is not None:
            self.destroy_publisher(self.pub)
        self.pub = self.sub_clock = None
        self.released = False

    def _wait_subscribers(self, hot: HotLoop) -> bool:
        need = self.param("wait_subscribers")
        while not STOP and not self.done and self.hw.drives:
            if self.pub.get_subscription_count() >= need:
                return True
            hot.spin(0.02)
        return False

    def run(self) -> int:
        """Autostart (or wait for a client); inactive, follow /clock; active, publish."""
        self.start_managed()
        hot: HotLoop | None = None
        try:
            while not self.done and not STOP:
                if self.released:
                    if hot is not None:
                        hot.close()
                        hot = None
                    self.release_hardware()
                if not self.hw.configured:
                    self.spin_unconfigured()
                    continue
                if hot is None:
                    hot = HotLoop(self, [self.sub_clock])
                if not self.hw.drives or not self._wait_subscribers(hot):
                    hot.spin(0.05)  # inactive: the road does not advance
                    continue
                if self.lockstep:
                    self._run_lockstep(hot)
                else:
                    self._run_realtime(hot)
                if self.next_k > self.N and not STOP:
                    self.pub.wait_for_all_acked(Duration(seconds=5.0))
                    self.get_logger().info(f"published all {self.N + 1} road samples")
                    if not self.param("exit_on_complete"):
                        while not STOP and not self.done:
                            hot.spin(0.1)
                    break
        finally:
            if hot is not None:
                hot.close()
        self.on_shutdown()
        return self.exit_code

    def _run_lockstep(self, hot: HotLoop) -> None:
        if self.hw.drives:
            self._publish_until(max(self.clock_k, 0) + self.ahead if self.clock_k >= 0
                                else self.ahead)
        while not STOP and not self.done and self.hw.drives and self.next_k <= self.N:
            hot.spin(0.1)
            if self.clock_k >= 0 and self.hw.drives:
                self._publish_until(self.clock_k + self.ahead)

    def _first_sample_heard(self, hot: HotLoop) -> None:
        """Realtime: sample 0 out and acknowledged before the clock starts.

        Why: a subscription count says our writer matched a reader, not that the
        reader matched our writer; what it receives meanwhile it drops, and the
        repair comes from our history, which holds the newest 1000 samples: a
        rig plant whose side of discovery took ~1 s under load got samples
        1..1000 of a 1 s road and gave up waiting for sample 0 (fresh-clone CI).
        An acknowledgement needs both sides.
        """
        self._publish_until(0)
        deadline = time.monotonic() + FIRST_ACK_TIMEOUT_S
        while not STOP and not self.pub.wait_for_all_acked(Duration(seconds=0.02)):
            if time.monotonic() > deadline:
                self.get_logger().warning(
                    f"road_height sample 0 not acknowledged within {FIRST_ACK_TIMEOUT_S:g} s: "
                    "starting anyway")
                return
            hot.spin(0.0)

    def _run_realtime(self, hot: HotLoop) -> None:
        dt_ns = self.dt_ns
        if not self._started:
            self._first_sample_heard(hot)
            self._started = True
            t0 = time.monotonic_ns()  # sample k at t0 + k*dt (0 is out)
        else:  # resumed: the next sample is due now (the pause is not lateness)
            t0 = time.monotonic_ns() - self.next_k * dt_ns
        drives = self.hw
        while not STOP and not self.done and drives.drives and self.next_k <= self.N:
            due = (time.monotonic_ns() - t0) // dt_ns  # every index up to now, none skipped
            if due > self.next_k:
                self.late += 1
            self._publish_until(due)
            wait = t0 + self.next_k * dt_ns - time.monotonic_ns()
            if wait > 0:
                hot.spin(0.0)
                wait = t0 + self.next_k * dt_ns - time.monotonic_ns()
                if wait > 0:
                    time.sleep(wait * 1e-9)

    def _status(self) -> tuple[int, str, dict[str, object]]:
        rejected = self.clock_gate.rejected
        new_rejected = rejected - self._reported_clock_rejects
        self._reported_clock_rejects = rejected
        level = WARN if self.late or new_rejected else OK
        text = "finished" if self.next_k > self.N else "publishing"
        if new_rejected:
            text += f"; {new_rejected} /clock message(s) refused"
        return level, text, {"published": self.next_k, "sim_time_seen": self.clock_k * 1e-9
                             * self.dt_ns, "late_publishes": self.late,
                             "clock_rejected": rejected,
                             "profile": self.groups["road"].profile}

    def on_shutdown(self) -> None:
        total = f"{self.N + 1}" if hasattr(self, "N") else "?"
        self.get_logger().info(f"summary: published {self.next_k}/{total} samples, "
                               f"late publishes {self.late}")


def main(argv: list[str] | None = None) -> None:
    use_heartbeat_profile()  # as the plant's writers (dds_transport says why), before rclpy.init
    raise SystemExit(run_node(RoadProfileNode, argv))


if __name__ == "__main__":
    main()
