"""plant: the quarter car (model.plant.QuarterCarPlant) ticking at 1 kHz, on rclpy.

The run is pneumatic_suspension_ros.loop.plant_run's (ROS-free, tested with a
fake clock): waiting for peers, lockstep (the plant owns /clock; a run equals
model.simulate's to the bit) or realtime ticks, the inputs' guards, which
topics are sent and flushed, the reports, and the parameters (PlantSettings).
This module is the rclpy side of its PlantIO: publishers (pre-serialized
bytes), the graph, the hot loop (nodes/hot_loop.py), /diagnostics.
road_height and valve_voltage are taken raw (wire decodes the stamp and the
one value used), valve_voltage with its publisher's GID
(nodes/publisher_gid.py: one commander on the valve).

Managed (docs/NODES.md "Lifecycle"; nodes/lifecycle.ManagedHardware), with
ros2_control's meaning of the states. Unconfigured: no publishers, nothing
built. Configure applies the parameters (builds the model and the run;
a bad value refuses it, named). Inactive: subscribed, taking road_height and
valve_voltage, holding its state at the sample it is at: it does not step,
does not apply any valve voltage and publishes no per-tick sample and no
/clock (sim time stands still), only /diagnostics. Active: the run (waiting
for its peers and road sample 0 first, as always). Deactivate holds it
before its next tick (no sample is sent after the reply); activate resumes
at that sample. An error while active (a stall, a divergence, peers that
never came) goes through error processing to unconfigured, then the process
exits 1 as before; a finished run exits 0, whatever the state.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import fields

from geometry_msgs.msg import PointStamped
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, Imu, JointState

from ..loop.plant_run import INPUTS, TOPICS, Outcome, PlantRun, PlantSettings
from ..model.params import ParameterError, SuiteConfig
from .dds_transport import use_heartbeat_profile
from .diagnostics import Diagnostics
from .hot_loop import GcQuiet, HotLoop
from .lifecycle import ManagedHardware, autostart_param
from .params import node_params
from .process import EXIT_ERROR, STOP, run_node
from .publisher_gid import GraphNames
from .qos import QOS_CLOCK, QOS_SAMPLES
from .scheduling import (
    cpu_affinity_param,
    cpu_wake_latency_param,
    hold_cpu_wake_latency,
    pin_process,
    sched_priority_param,
    scheduling_values,
    sched_slice_param,
    timer_slack_param,
)
from .stamps import stamp_of
from .suspension_node import SuspensionNode

_TYPES = dict(zip(TOPICS, (Imu, JointState, JointState, PointStamped, FluidPressure)))


class PlantNode(SuspensionNode, ManagedHardware):
    """Quarter-car plant at 1 kHz (lockstep: owns /clock; realtime: steady clock)."""

    NAME = "plant"
    GROUPS = ("vehicle", "air_spring", "actuator")
    USE_SIM_TIME_IN_LOCKSTEP = False  # the plant is the clock source
    NODE_PARAMS = (*node_params(PlantSettings), sched_priority_param(), sched_slice_param(),
                   cpu_affinity_param(), cpu_wake_latency_param(), timer_slack_param(),
                   autostart_param())
    DEFERS_START_ERRORS = True

    def __init__(self) -> None:
        super().__init__()
        self.msg_clock = Clock()
        self.hot: HotLoop | None = None
        self.sub_valve = None
        self._subs: list | None = None
        self.core: PlantRun | None = None  # configure builds it
        self.diagnostics = Diagnostics(self, lambda: self.managed_status(self._status),
                                       counter=lambda: 0 if self.core is None else self.core.k)
        self.init_hardware()

    # -- lifecycle (nodes/lifecycle.ManagedHardware) -----------------------------
    def configure_hardware(self) -> None:
        """The parameters applied: the model and the run built, the publishers made."""
        settings = PlantSettings(**{f.name: self.param(f.name) for f in fields(PlantSettings)})
        # valve commands: one commander, by publisher GID (loop/commander.py)
        self.valve_graph = GraphNames(self, self.resolve_topic_name("valve_voltage"))
        self.pubs = {t: self.create_publisher(_TYPES[t], t, QOS_SAMPLES) for t in TOPICS}
        self.pub_clock = self.create_publisher(Clock, "/clock", QOS_CLOCK)
        try:
            core = PlantRun(SuiteConfig(run=self.run_params, **self.groups), settings,
                            self, self.get_logger(), self.valve_graph)
        except ValueError as exc:
            self.release_hardware()
            raise ParameterError(f"{self.NAME}.{exc}") from None
        self.core = core
        self.get_logger().info(core.describe())

    def make_safe(self, why: str) -> None:
        """The simulated actuator is safe when the plant does not step: hold it."""
        if self.core is not None:
            self.core.hold = True

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        assert self.core is not None
        self.core.hold = False
        return super().on_activate(state)

    def release_hardware(self) -> None:
        for sub in self._subs or ():
            self.destroy_subscription(sub)
        for pub in (*getattr(self, "pubs", {}).values(), getattr(self, "pub_clock", None)):
            if pub is not None:
                self.destroy_publisher(pub)
        self.pubs, self.pub_clock = {}, None
        self._subs = self.sub_valve = None
        self.core = None
        self.released = False

    def _status(self) -> tuple[int, str, dict[str, object]]:
        assert self.core is not None
        return self.core.status()

    # -- loop.plant_run.PlantIO ------------------------------------------------
    now_ns = staticmethod(time.monotonic_ns)

    def spin(self, timeout: float) -> None:
        assert self.hot is not None, "spin() before run()"
        self.hot.spin(timeout)

    def stopped(self) -> bool:
        return bool(STOP) or self.done

    def sender(self, topic: str) -> Callable[[bytes], None]:
        return self.pubs[topic].publish

    def topic_name(self, topic: str) -> str:
        return self.pubs[topic].topic_name

    def subscribers(self, topic: str) -> int:
        return self.pubs[topic].get_subscription_count()

    def publish_clock(self, t_ns: int) -> None:
        self.msg_clock.clock = stamp_of(t_ns, self.msg_clock.clock)
        self.pub_clock.publish(self.msg_clock)

    def valve_publishers(self) -> int:
        return self.sub_valve.get_publisher_count() if self.sub_valve is not None else 0

    def valve_names(self) -> Mapping[bytes, str]:
        return self.valve_graph.refresh()

    def report(self, final: bool) -> None:
        self.diagnostics.publish()
        if final:  # the last word (finished, diverged), delivered before exit
            self.diagnostics.pub.wait_for_all_acked(Duration(seconds=1.0))

    def acked(self, topic: str, timeout: float) -> bool:
        return self.pubs[topic].wait_for_all_acked(Duration(seconds=timeout))

    # -- the run ---------------------------------------------------------------------
    def run(self) -> int:
        """Autostart (or wait for a client); inactive, take the inputs; active, the run."""
        self.start_managed()
        wake = quiet_gc = None
        try:
            while not self.done and not STOP:
                if self.released:
                    self._close_hot()
                    self.release_hardware()
                if not self.hw.configured:
                    self.spin_unconfigured()
                    continue
                if quiet_gc is None:
                    # the slow start-up work first, then the 1 kHz readers: road_profile
                    # starts its clock once sample 0 is acknowledged (by the middleware,
                    # not by us), and beside a busy process the collection of HotLoop's
                    # GcQuiet took 2.0 s after the readers existed: the first road sample
                    # taken was 1019-1546 (a 1000-deep history), and the plant waited 30 s
                    # for sample 0. road_height's history holds the whole run too
                    # (open_sample_inputs), as whatever else delays the first take (1.1 s).
                    pin_process("plant", self.param("cpu_affinity"), self.run_params.mode,
                                self.get_logger())
                    wake = hold_cpu_wake_latency(self.param("cpu_wake_latency"),
                                                 self.get_logger())
                    quiet_gc = GcQuiet()  # HotLoop's own nests inside: collected and frozen
                if self.hot is None and not self._open_hot():
                    break  # stopped (or gave up) while waiting for its inputs' publishers
                if not self.hw.drives:
                    self.hot.spin(0.05)  # inactive: inputs taken, services served, no step
                    continue
                outcome = self.core.run()
                if outcome is Outcome.PAUSED:
                    continue
                if outcome is Outcome.FAILED:
                    self.fault(self.core.state_text)
                    self.finish(EXIT_ERROR)
                break  # finished (or stopped): the run is over
        finally:
            self._close_hot()
            if quiet_gc is not None:
                quiet_gc.close()
            if wake is not None:
                wake.close()
        self.on_shutdown()
        return self.exit_code

    def _open_hot(self) -> bool:
        core = self.core
        assert core is not None
        # both raw (CDR bytes, decoded by wire in the core); valve_voltage with its GID
        inputs = [(PointStamped, "road_height", core.on_road),
                  (JointState, "valve_voltage", core.on_valve)]
        subs = self.open_sample_inputs(inputs, self.param("wait_timeout"), raw=INPUTS,
                                       waited=core.waited_inputs, whole_run=("road_height",))
        if subs is None:
            return False
        self._subs = subs
        sub_road, self.sub_valve = subs
        self.sub_valve.with_gid = True  # HotLoop: core.on_valve(bytes, publisher GID)
        # also: gc off until close(); the rest of the node serviced after an answer came
        self.hot = HotLoop(self, [self.sub_valve, sub_road], service_after=[self.sub_valve])
        return True

    def _close_hot(self) -> None:
        if self.hot is not None:
            self.hot.close()
            self.hot = None

    def on_shutdown(self) -> None:
        if self.core is not None:  # (unconfigured: no run, nothing to say)
            # what the process asked for and got, beside the timing it gave (benchmarks.suite)
            self.core.write_stats({"scheduling": scheduling_values()})


def main(argv: list[str] | None = None) -> None:
    use_heartbeat_profile()
    raise SystemExit(run_node(PlantNode, argv))


if __name__ == "__main__":
    main()
