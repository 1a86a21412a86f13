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
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import fields

from geometry_msgs.msg import PointStamped
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, Imu, JointState

from ..loop.plant_run import INPUTS, TOPICS, Outcome, PlantRun, PlantSettings
from ..model.params import ParameterError, SuiteConfig
from .dds_transport import use_heartbeat_profile
from .diagnostics import Diagnostics
from .hot_loop import GcQuiet, HotLoop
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
    sched_slice_param,
)
from .stamps import stamp_of
from .suspension_node import SuspensionNode

_TYPES = dict(zip(TOPICS, (Imu, JointState, JointState, PointStamped, FluidPressure)))


class PlantNode(SuspensionNode):
    """Quarter-car plant at 1 kHz (lockstep: owns /clock; realtime: steady clock)."""

    NAME = "plant"
    GROUPS = ("vehicle", "air_spring", "actuator")
    USE_SIM_TIME_IN_LOCKSTEP = False  # the plant is the clock source
    NODE_PARAMS = (*node_params(PlantSettings), sched_priority_param(), sched_slice_param(), cpu_affinity_param(),
                   cpu_wake_latency_param())

    def __init__(self) -> None:
        super().__init__()
        self.pubs = {t: self.create_publisher(_TYPES[t], t, QOS_SAMPLES) for t in TOPICS}
        self.pub_clock = self.create_publisher(Clock, "/clock", QOS_CLOCK)
        self.msg_clock = Clock()
        self.hot: HotLoop | None = None
        # valve commands: one commander, by publisher GID (loop/commander.py)
        self.valve_graph = GraphNames(self, self.resolve_topic_name("valve_voltage"))
        self.sub_valve = None
        settings = PlantSettings(**{f.name: self.param(f.name) for f in fields(PlantSettings)})
        try:
            self.core = PlantRun(SuiteConfig(run=self.run_params, **self.groups), settings,
                                 self, self.get_logger(), self.valve_graph)
        except ValueError as exc:
            raise ParameterError(f"{self.NAME}.{exc}") from None
        self.diagnostics = Diagnostics(self, self.core.status, counter=lambda: self.core.k)
        self.get_logger().info(self.core.describe())

    # -- loop.plant_run.PlantIO ------------------------------------------------
    now_ns = staticmethod(time.monotonic_ns)

    def spin(self, timeout: float) -> None:
        assert self.hot is not None, "spin() before run()"
        self.hot.spin(timeout)

    def stopped(self) -> bool:
        return bool(STOP)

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
        # the slow start-up work first, then the 1 kHz readers: road_profile starts its
        # clock once sample 0 is acknowledged (by the middleware, not by us), and beside
        # a busy process the collection of HotLoop's GcQuiet took 2.0 s after the readers
        # existed: the first road sample taken was 1019-1546 (a 1000-deep history), and
        # the plant waited 30 s for sample 0. road_height's history holds the whole run
        # too (open_sample_inputs), as whatever else delays the first take (seen: 1.1 s).
        pin_process("plant", self.param("cpu_affinity"), self.run_params.mode, self.get_logger())
        wake = hold_cpu_wake_latency(self.param("cpu_wake_latency"), self.get_logger())
        quiet_gc = GcQuiet()  # HotLoop's own nests inside: collected and frozen here
        try:
            # both raw (CDR bytes, decoded by wire in the core); valve_voltage with its GID
            inputs = [(PointStamped, "road_height", self.core.on_road),
                      (JointState, "valve_voltage", self.core.on_valve)]
            subs = self.open_sample_inputs(inputs, self.param("wait_timeout"), raw=INPUTS,
                                           waited=self.core.waited_inputs,
                                           whole_run=("road_height",))
            if subs is None:
                self.on_shutdown()
                return self.exit_code
            sub_road, self.sub_valve = subs
            self.sub_valve.with_gid = True  # HotLoop: core.on_valve(bytes, publisher GID)
            # also: gc off until close(); the rest of the node serviced after an answer came
            self.hot = HotLoop(self, [self.sub_valve, sub_road], service_after=[self.sub_valve])
            try:
                if self.core.run() is Outcome.FAILED:
                    self.finish(EXIT_ERROR)
            finally:
                self.hot.close()
        finally:
            quiet_gc.close()
            if wake is not None:
                wake.close()
        self.on_shutdown()
        return self.exit_code

    def on_shutdown(self) -> None:
        self.core.write_stats()


def main(argv: list[str] | None = None) -> None:
    use_heartbeat_profile()
    raise SystemExit(run_node(PlantNode, argv))


if __name__ == "__main__":
    main()
