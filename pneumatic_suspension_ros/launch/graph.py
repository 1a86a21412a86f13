"""The suite's process graph, in one place: which node runs with which parameters and
arguments, which writer waits for how many readers, and how a run ends.

Why here: run_suite.sh (through ``python -m pneumatic_suspension_ros.launch``),
the node tests (test/nodes_support.py) and the benchmarks start the same
graph; a reader added to one copy and not the others made lockstep writers
wait for a subscriber that never comes, or start before one that does (the
first samples lost). Lockstep writers hold their first sample until every
reader counted here is matched (docs/NODES.md). ROS-free: plain data.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import yaml

CONFIGURATIONS = ("passive", "pneumatic", "integrated")
MODES = ("lockstep", "realtime")
#: the nodes a realtime loop runs at SCHED_FIFO when asked (--sched-priority)
LOOP_NODES = ("plant", "pi_controller", "road_profile")
#: the nodes that hold the PM QoS request (their cpu_wake_latency; --cpu-wake-latency)
WAKE_NODES = ("plant", "pi_controller")
WAKE_SETTINGS = ("auto", "on", "off")  # nodes.scheduling.SETTINGS (launch imports no ROS)
#: the controller implementations and their executables: the Python reference (default)
#: and the native rcl node in C (ecu/node, docs/ECU.md). Both are the node pi_controller
#: of the graph (its name, parameters, topics and /diagnostics are the same)
CONTROLLER_EXES = {"python": "pi_controller", "ecu": "ecu_controller"}
CONTROLLERS = tuple(CONTROLLER_EXES)
#: how the controller is engaged: autostart = it configures and activates itself (a plain
#: run); auto = the launch configures and checks it, then activates it; manual = the launch
#: configures it and leaves it inactive (valve 0 V) for an operator (docs/HIL.md)
ENGAGE_SETTINGS = ("autostart", "auto", "manual")
#: the managed nodes the launch drives through their lifecycle services, in the order it
#: activates them (--engage auto, manual): the hardware first (plant; on a rig the
#: adapter), then the controller, then the road, which is the run's excitation and start
#: (the plant waits for road sample 0): activated before the controller it would
#: excite the car with the valve disengaged, and a lockstep run would no longer be the
#: offline core's. At the end the controller is deactivated first (valve 0 V).
SUITE_ACTIVATION = ("plant", "pi_controller", "road_profile")
RIG_ACTIVATION = ("rig_adapter", "pi_controller")
#: the node deactivated first at the end, before anything else stops
CONTROLLER = "pi_controller"
#: the 1 kHz sample topics of a simulated run (actuator_state: integrated only)
SAMPLE_TOPICS = ("road_height", "sprung_accel", "sprung_displacement", "air_spring_pressure",
                 "suspension_state", "valve_voltage")
#: what the recorder records by default: the loop's messages and the full state
LOOP_RECORDED = ("road_height", "sprung_accel", "suspension_state", "valve_voltage")
#: the recorder drains right after this one, the loop's last message of a tick (bag/pacing.py)
DRAIN_AFTER = "valve_voltage"
#: how long rms_metrics may take to exit by itself after the plant's final sample
METRICS_GRACE_S = 10.0
#: how long a node stopped at the end of a run gets after SIGINT
STOP_GRACE_S = 15.0


@dataclass(frozen=True)
class NodeSpec:
    """One process of the graph: the installed executable and its arguments."""

    name: str
    exe: str
    args: tuple[str, ...] = ()


@dataclass(frozen=True)
class EndRule:
    """How the run waits for one node to end by itself.

    ``timeout`` None: as long as it takes. Overdue, the node is stopped
    (``message`` printed); ``overdue_fails`` makes that a failed run. Once it
    ended, the ``then_stop`` nodes get SIGINT at once (they have no more work:
    the loop closed), while the next rule waits; their exit codes count as usual.
    """

    node: str
    timeout: float | None
    overdue_fails: bool = False
    message: str = ""
    then_stop: tuple[str, ...] = ()


@dataclass(frozen=True)
class Graph:
    """The nodes in start order (readers before writers) and the order they end in."""

    nodes: tuple[NodeSpec, ...]
    ends: tuple[EndRule, ...]
    #: node parameters the graph decides: {node: {key: value}} (the params file gets them)
    node_params: Mapping[str, Mapping[str, object]] = field(default_factory=dict)
    #: managed nodes the run configures once started (in start order), {node: activate
    #: it too}; at the end they are deactivated before anything is stopped
    managed: Mapping[str, bool] = field(default_factory=dict)
    #: the order the managed nodes are activated in, once every node started and is
    #: configured (the managed order when empty)
    activation: tuple[str, ...] = ()
    #: deactivated first at the end, as soon as the loop's end rule ended (the others
    #: last, in the reverse of their activation, before the nodes still running stop)
    first_off: str = ""

    def activation_order(self) -> tuple[str, ...]:
        return tuple(n for n in (self.activation or tuple(self.managed)) if n in self.managed)

    def deactivation_order(self) -> tuple[str, ...]:
        rest = tuple(reversed(self.activation_order()))
        return tuple(n for n in rest if n == self.first_off) + tuple(
            n for n in rest if n != self.first_off)

    def sets(self) -> list[str]:
        """``node.key=value`` words for ``run_params --set`` (the run folder's params.yaml)."""
        return [f"{node}.{key}={_yaml_word(value)}"
                for node, params in self.node_params.items() for key, value in params.items()]

    def names(self) -> tuple[str, ...]:
        return tuple(n.name for n in self.nodes)


def _yaml_word(value: object) -> str:
    """`value` as YAML that reads back as itself: a string YAML takes for another
    type (on, off, 1) is quoted."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str) and yaml.safe_load(value) != value:
        return json.dumps(value)
    return str(value)


def _check_wake(wake: str) -> None:
    if wake not in WAKE_SETTINGS:
        raise ValueError(f"cpu wake latency must be one of {', '.join(WAKE_SETTINGS)}, "
                         f"not {wake!r}")


def _check_controller(controller: str) -> None:
    if controller not in CONTROLLER_EXES:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, not {controller!r}")


def _managed(engage: str, nodes: tuple[str, ...]) -> dict[str, bool]:
    """{node: activate it} of the managed `nodes`: manual leaves the controller inactive."""
    if engage not in ENGAGE_SETTINGS:
        raise ValueError(f"engage must be one of {', '.join(ENGAGE_SETTINGS)}, not {engage!r}")
    if engage == "autostart":
        return {}
    return {n: engage == "auto" or n != CONTROLLER for n in nodes}


def _check(configuration: str, mode: str, prio: int) -> None:
    if configuration not in CONFIGURATIONS:
        raise ValueError(f"configuration must be one of {CONFIGURATIONS}, not {configuration!r}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, not {mode!r}")
    if not isinstance(prio, int) or not 0 <= prio <= 99:
        raise ValueError(f"sched priority must be an int 0..99, not {prio!r}")


def subscriber_counts(configuration: str, record: bool, needs_actuator: bool,
                      metrics_source: str = "suspension_state", *,
                      record_all: bool = False) -> dict[str, dict[str, int]]:
    """How many readers each lockstep writer waits for, by node and parameter.

    road_height: the plant, + the recorder; suspension_state: rms_metrics
    (source suspension_state), + the recorder; sprung_accel: the controller
    (integrated), rms_metrics (source sprung_topics), + the recorder;
    sprung_displacement: rms_metrics (sprung_topics), + the recorder;
    air_spring_pressure: the recorder only; valve_voltage: the plant
    (integrated), + the recorder; actuator_state: the controller when its law
    reads it, + the recorder (integrated runs). The recorder counts on a topic
    only where it records it (:func:`recorded_topics`: sprung_displacement,
    air_spring_pressure and an unread actuator_state with ``record_all``
    only). Why per topic: the plant sends a topic nobody was waited for only
    once it saw a subscriber (refreshed every 50 ms), so a reader left out
    here loses the first samples.
    """
    _check(configuration, "lockstep", 0)
    if metrics_source not in ("suspension_state", "sprung_topics"):
        raise ValueError("metrics_source must be suspension_state or sprung_topics, "
                         f"not {metrics_source!r}")
    rec = int(bool(record))
    integrated = configuration == "integrated"
    sprung = int(metrics_source == "sprung_topics")
    recorded = set(recorded_topics(configuration, needs_actuator, record_all)) if rec else set()

    def also(topic: str) -> int:  # the recorder, where it reads the topic
        return int(topic in recorded)

    return {
        "pi_controller": {"wait_valve_subscribers": int(integrated) + also("valve_voltage")},
        "road_profile": {"wait_subscribers": 1 + also("road_height")},
        "plant": {
            "wait_state_subscribers": 1 - sprung + also("suspension_state"),
            "wait_accel_subscribers": int(integrated) + sprung + also("sprung_accel"),
            "wait_displacement_subscribers": sprung + also("sprung_displacement"),
            "wait_pressure_subscribers": also("air_spring_pressure"),
            "wait_actuator_subscribers": int(bool(needs_actuator)) + also("actuator_state"),
        },
    }


def recorded_topics(configuration: str, needs_actuator: bool = False,
                    record_all: bool = False) -> list[str]:
    """What bag_recorder records in a simulated run.

    By default the loop's own messages (road_height, sprung_accel,
    valve_voltage, actuator_state where the law reads it) and
    suspension_state, which holds every PlantSample field:
    sprung_displacement, air_spring_pressure and an unread actuator_state
    repeat its values, and recording them made the plant publish three more
    messages a tick (lockstep 1.34-1.42x -> 1.54-1.86x real time,
    benchmarks/suite.py). ``record_all``: every per-tick topic.
    """
    if record_all:
        topics = list(SAMPLE_TOPICS)
        if configuration == "integrated":
            topics.append("actuator_state")
    else:
        topics = list(LOOP_RECORDED)
        if configuration == "integrated" and needs_actuator:
            topics.append("actuator_state")
    return topics + ["suspension_metrics", "/diagnostics"]


def _topic_list(topics: list[str]) -> str:
    """A ROS string-array parameter value: ['a','b']."""
    return "[" + ",".join(f"'{t}'" for t in topics) + "]"


def suite_graph(*, configuration: str, mode: str, record: bool, needs_actuator: bool,
                params: Path, run_dir: Path, label: str, case_name: str = "",
                prio: int = 0, record_all: bool = False, wake: str = "auto",
                controller: str = "python", engage: str = "autostart") -> Graph:
    """The simulated loop: rms_metrics, pi_controller, [bag_recorder], road_profile, plant.

    ``controller``: which implementation runs as pi_controller (:data:`CONTROLLER_EXES`).
    Every node reads ``params`` (the run folder's params.yaml, which must hold
    :meth:`Graph.sets`). The run ends when the plant does (its final sample),
    then rms_metrics within :data:`METRICS_GRACE_S`; the rest are stopped.
    ``engage`` (:data:`ENGAGE_SETTINGS`): with auto the controller is active
    before the plant starts, so a lockstep run stays the offline core's.
    """
    _check(configuration, mode, prio)
    _check_wake(wake)
    _check_controller(controller)
    # in start order (the order they are configured in)
    managed = _managed(engage, ("pi_controller", "road_profile", "plant"))
    run_dir = Path(run_dir)
    node_params: dict[str, dict[str, object]] = {
        "rms_metrics": {"summary_path": str(run_dir / "metrics.json"), "label": label},
        "plant": {"stats_path": str(run_dir / "plant_stats.json")},
    }
    for node, counts in subscriber_counts(configuration, record, needs_actuator,
                                          record_all=record_all).items():
        node_params.setdefault(node, {}).update(counts)
    if prio:
        for node in LOOP_NODES:
            node_params[node]["sched_priority"] = prio
    if wake != "auto":
        for node in WAKE_NODES:
            node_params.setdefault(node, {})["cpu_wake_latency"] = wake
    for node in managed:
        node_params.setdefault(node, {})["autostart"] = False
    file_args = ("--ros-args", "--params-file", str(params))
    nodes = [NodeSpec("rms_metrics", "rms_metrics", file_args),
             NodeSpec("pi_controller", CONTROLLER_EXES[controller], file_args)]
    if record:
        custom = [f"label={label}", f"case={case_name}", f"configuration={configuration}",
                  f"mode={mode}", f"controller={controller}"]
        nodes.append(NodeSpec("bag_recorder", "bag_recorder", (
            "--ros-args", "-p", f"output:={run_dir / 'bag'}",
            "-p", f"topics:={_topic_list(recorded_topics(configuration, needs_actuator, record_all))}",
            "-p", f"drain_after:={DRAIN_AFTER}",
            "-p", f"custom_data:={_topic_list(custom)}")))
    nodes += [NodeSpec("road_profile", "road_profile", file_args),
              NodeSpec("plant", "plant", file_args)]
    # the plant's end is the loop's: the controller stops while rms_metrics finishes (the
    # recorder stays until then: it records the metrics node's final summary).
    # road_profile exits by itself after its last sample (which may come after the
    # plant's end): waited for, not signalled, since a SIGINT racing its exit lands after
    # its handler is gone (exit 130, seen under load)
    ends = (EndRule("plant", None, then_stop=("pi_controller",)),
            EndRule("rms_metrics", METRICS_GRACE_S), EndRule("road_profile", METRICS_GRACE_S))
    return Graph(tuple(nodes), ends, node_params, managed,
                 SUITE_ACTIVATION if managed else (), CONTROLLER if managed else "")


@dataclass(frozen=True)
class RigOptions:
    """run_suite.sh --rig's choices (docs/HIL.md)."""

    ns: str = "/rig"
    adapter: bool = True
    adapter_params: Path | None = None
    rebase: bool = False
    start_timeout: float = 60.0
    idle_timeout: float = 5.0

    def __post_init__(self) -> None:
        for name in ("start_timeout", "idle_timeout"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"rig {name} must be a positive number of seconds, not {value!r}")
        if not self.ns.startswith("/") or self.ns.endswith("/") and self.ns != "/":
            raise ValueError(f"rig namespace must look like /name, not {self.ns!r}")


def _seconds(value: float) -> str:
    """A timeout as the shell passed it (60, not 60.0, for a whole number)."""
    return str(int(value)) if float(value).is_integer() else repr(float(value))


def rig_graph(*, params: Path, run_dir: Path, rig: RigOptions, needs_actuator: bool,
              record: bool, duration: str | None, run_seconds: float,
              mode: Literal["realtime"] = "realtime", configuration: str = "integrated",
              prio: int = 0, wake: str = "auto", controller: str = "python",
              engage: str = "autostart") -> Graph:
    """The loop on a rig: rms_metrics, pi_controller, [bag_recorder], [rig_adapter]; no plant.

    Every node gets ``params`` and node-scoped overrides (``-p node:key:=value``:
    rcl lets a file's node section beat a plain -p). The run ends when
    rms_metrics does (final sample or its own start/idle timeouts), bounded by
    run + both timeouts + 20 s, which fails the run; the rest are stopped.
    """
    _check(configuration, mode, prio)
    _check_wake(wake)
    _check_controller(controller)
    managed = _managed(engage, ("pi_controller",) + (("rig_adapter",) if rig.adapter else ()))
    run_dir, ns = Path(run_dir), rig.ns

    def overrides(node: str) -> list[str]:
        words = ["-p", f"{node}:mode:={mode}", "-p", f"{node}:configuration:={configuration}"]
        if duration:
            words += ["-p", f"{node}:duration:={duration}"]
        if node in LOOP_NODES and prio:
            words += ["-p", f"{node}:sched_priority:={prio}"]
        if node in WAKE_NODES and wake != "auto":
            words += ["-p", f"{node}:cpu_wake_latency:={_yaml_word(wake)}"]
        if node in managed:
            words += ["-p", f"{node}:autostart:=false"]
        return words

    def ends(node: str) -> list[str]:
        return ["-p", f"{node}:start_timeout:={_seconds(rig.start_timeout)}",
                "-p", f"{node}:idle_timeout:={_seconds(rig.idle_timeout)}"]

    nodes: list[NodeSpec] = []
    adapter: NodeSpec | None = None
    ctrl_remaps = ["-r", f"valve_voltage:={ns}/valve_cmd"]
    metrics_remaps: list[str] = []
    sensed = ["sprung_accel", "sprung_displacement", "air_spring_pressure"]
    rig_topics: list[str] = []
    if rig.adapter:
        args = ["--ros-args", "--params-file", str(params)]
        if rig.adapter_params is not None:
            args += ["--params-file", str(rig.adapter_params)]
        # rms_metrics pairs accel with displacement (source sprung_topics)
        args += ["-p", "rig_adapter:displacement_enabled:=true"]
        if rig.rebase:
            args += ["-p", "rig_adapter:rebase_stamps:=true"]
        args += ends("rig_adapter") + ["-p", "rig_adapter:mode:=realtime"]
        if "rig_adapter" in managed:
            args += ["-p", "rig_adapter:autostart:=false"]
        if duration:
            args += ["-p", f"rig_adapter:duration:={duration}"]
        args += ["-r", f"rig/imu:={ns}/imu", "-r", f"rig/pressure:={ns}/pressure",
                 "-r", f"rig/displacement:={ns}/displacement"]
        rig_topics = [f"{ns}/imu", f"{ns}/pressure", f"{ns}/displacement"]
        if needs_actuator:  # the law reads actuator_state: ride-height sensor and dP transducer
            args += ["-p", "rig_adapter:actuator_enabled:=true",
                     "-r", f"rig/ride_height:={ns}/ride_height", "-r", f"rig/delta_p:={ns}/delta_p"]
            rig_topics += [f"{ns}/ride_height", f"{ns}/delta_p"]
            sensed.append("actuator_state")
        adapter = NodeSpec("rig_adapter", "rig_adapter", tuple(args))
    else:  # the rig publishes the suite's sensor topics itself
        ctrl_remaps += ["-r", f"sprung_accel:={ns}/sprung_accel"]
        if needs_actuator:
            ctrl_remaps += ["-r", f"actuator_state:={ns}/actuator_state"]
        metrics_remaps = ["-r", f"sprung_accel:={ns}/sprung_accel",
                          "-r", f"sprung_displacement:={ns}/sprung_displacement"]
        sensed = [f"{ns}/sprung_accel", f"{ns}/sprung_displacement", f"{ns}/air_spring_pressure"]
    file_args = ["--ros-args", "--params-file", str(params)]
    nodes.append(NodeSpec("rms_metrics", "rms_metrics", tuple(
        file_args + overrides("rms_metrics") + ends("rms_metrics")
        + ["-p", "rms_metrics:source:=sprung_topics",
           "-p", f"rms_metrics:summary_path:={run_dir / 'metrics.json'}",
           "-p", "rms_metrics:label:=rig"] + metrics_remaps)))
    nodes.append(NodeSpec("pi_controller", CONTROLLER_EXES[controller], tuple(
        file_args + overrides("pi_controller") + ends("pi_controller") + ctrl_remaps)))
    if record:
        topics = rig_topics + sensed + [f"{ns}/valve_cmd", "suspension_metrics", "/diagnostics"]
        nodes.append(NodeSpec("bag_recorder", "bag_recorder", (
            "--ros-args", "-p", f"output:={run_dir / 'bag'}", "-p", f"topics:={_topic_list(topics)}",
            "-p", f"drain_after:={ns}/valve_cmd",
            "-p", "custom_data:=['label=rig','configuration=integrated','mode=realtime',"
            f"'controller={controller}']")))
    if adapter is not None:  # the writer last: its readers are up when the rig's samples flow
        nodes.append(adapter)
    # rms_metrics ends after the final sample or by its own end conditions; this bound
    # holds even if it cannot (a node wedged in the middleware)
    limit = int(run_seconds + rig.start_timeout + rig.idle_timeout) + 20
    return Graph(tuple(nodes), (EndRule(
        "rms_metrics", float(limit), overdue_fails=True,
        message=f"rms_metrics still running after {limit} s: stopping the rig run"),),
        managed=managed, activation=RIG_ACTIVATION if managed else (),
        first_off=CONTROLLER if managed else "")
