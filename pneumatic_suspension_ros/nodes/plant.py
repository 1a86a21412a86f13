"""plant: the quarter car (model.plant.QuarterCarPlant) ticking at 1 kHz, on rclpy.

The run is pneumatic_suspension_ros.loop.plant_run's (ROS-free, tested with a
fake clock): waiting for peers, lockstep (the plant owns /clock; a run equals
model.simulate's to the bit) or realtime ticks, the inputs' guards, which
topics are sent, the reports. This module is the rclpy side of its PlantIO:
parameters, publishers (pre-serialized bytes), the graph, the hot loop
(nodes/hot_loop.py), /diagnostics. road_height and valve_voltage are taken
raw (wire decodes the stamp and the one value used), valve_voltage with its
publisher's GID (nodes/publisher_gid.py: one commander on the valve).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import time
from collections.abc import Callable, Mapping, MutableMapping
from dataclasses import fields
from pathlib import Path

from geometry_msgs.msg import PointStamped
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, Imu, JointState

from ..loop.plant_run import TOPICS, Outcome, PlantRun, PlantSettings
from ..model.params import ParameterError, SuiteConfig
from .dds_transport import PROFILE_ENV
from .diagnostics import Diagnostics
from .hot_loop import HotLoop
from .params import NodeParam
from .process import EXIT_ERROR, STOP, run_node
from .qos import QOS_CLOCK, QOS_SAMPLES
from .scheduling import cpu_affinity_param, pin_process, sched_priority_param
from .stamps import stamp_of
from .suspension_node import SuspensionNode
from .publisher_gid import GraphNames

_TYPES = dict(zip(TOPICS, (Imu, JointState, JointState, PointStamped, FluidPressure)))
#: flush(): how long the final samples may take to be acknowledged
FLUSH_TIMEOUT_S = 5.0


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
        NodeParam("wait_displacement_subscribers", 0,
                  "start only when sprung_displacement has this many subscribers (rms_metrics "
                  "with source sprung_topics, + recorder)", 0, 100),
        NodeParam("wait_pressure_subscribers", 0,
                  "start only when air_spring_pressure has this many subscribers "
                  "(1 with a recorder)", 0, 100),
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

    def flush(self) -> None:
        """Wait (bounded) until every reader acknowledged every sample; logs how long.

        A reader acknowledges on a heartbeat; the plant's writers send one
        every 50 ms (HEARTBEAT_PROFILE), so this ends within about that.
        """
        took = []
        for topic, pub in self.pubs.items():
            t0 = time.monotonic()
            acked = pub.wait_for_all_acked(Duration(seconds=FLUSH_TIMEOUT_S))
            took.append(f"{topic} {time.monotonic() - t0:.3f} s{'' if acked else ' (not acked)'}")
        self.get_logger().info("final flush: " + ", ".join(took))

    # -- the run ---------------------------------------------------------------------
    def run(self) -> int:
        # both raw (CDR bytes, decoded by wire in the core); valve_voltage with its GID
        road = (PointStamped, "road_height", self.core.on_road)
        valve = (JointState, "valve_voltage", self.core.on_valve)
        active = self.core.active  # valve waited for; otherwise heard to count what is ignored
        subs = self.open_sample_inputs([road, valve] if active else [road],
                                       self.param("wait_timeout"),
                                       raw={"road_height", "valve_voltage"})
        if subs is None:
            self.on_shutdown()
            return self.exit_code
        if not active:
            subs.append(self.create_subscription(*valve, QOS_SAMPLES, raw=True))
        sub_road, self.sub_valve = subs
        self.sub_valve.with_gid = True  # HotLoop: core.on_valve(bytes, publisher GID)
        pin_process("plant", self.param("cpu_affinity"), self.run_params.mode, self.get_logger())
        self.hot = HotLoop(self, [self.sub_valve, sub_road])  # also: gc off until close()
        try:
            if self.core.run() is Outcome.FAILED:
                self.finish(EXIT_ERROR)
        finally:
            self.hot.close()
        self.on_shutdown()
        return self.exit_code

    def on_shutdown(self) -> None:
        self.core.write_stats()


#: the plant's writers' Fast DDS profile (loaded unless the user gave one)
HEARTBEAT_PROFILE = """\
<?xml version="1.0" encoding="UTF-8"?>
<!-- pneumatic_suspension_ros plant: writers send a heartbeat every 50 ms (nodes/plant.py) -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="plant_writers" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
"""


def use_heartbeat_profile(env: MutableMapping[str, str] | None = None) -> str | None:
    """Point Fast DDS at HEARTBEAT_PROFILE (before rclpy.init); the file's path, or None
    when a profile file is already set (it decides) or the rmw is not Fast DDS.

    Why: a reader acknowledges samples only on a heartbeat, and Fast DDS's
    default period is 3 s: after the last tick the plant's final flush
    waited 2.3-2.8 s for sprung_accel's acknowledgement in every lockstep
    run (measured, docs/NODES.md); with 50 ms it waits 0-0.35 s. While the
    samples flow the heartbeats cost 20 small messages a second per reader.
    """
    env = os.environ if env is None else env
    rmw = env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") or "rmw_fastrtps_cpp"
    if not rmw.startswith("rmw_fastrtps") or any(env.get(k) for k in PROFILE_ENV):
        return None
    digest = hashlib.sha256(HEARTBEAT_PROFILE.encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / (
        f"pneumatic_suspension_ros-plant-heartbeat-{os.getuid()}-{digest}.xml")
    if not path.exists() or path.read_text() != HEARTBEAT_PROFILE:
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(HEARTBEAT_PROFILE)
        os.replace(tmp, path)  # atomically: plants of parallel runs share it
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(path)
    return str(path)


def main(argv: list[str] | None = None) -> None:
    use_heartbeat_profile()
    raise SystemExit(run_node(PlantNode, argv))


if __name__ == "__main__":
    main()
