"""Shared node plumbing: parameters from the core, QoS, diagnostics, signals, main.

Why one place: every node must declare its parameters from the same dataclass
metadata the offline runner validates with (so a range is written once), refuse
what the core refuses with the core's message, and exit the same way (0 on
SIGINT/SIGTERM, 1 on a bad parameter or file, 2 on CLI misuse).
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Collection, Iterable, Sequence
from contextlib import ExitStack
from types import FrameType
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.callback_groups import CallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.executors import (
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
    TimeoutException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ..model.config_io import GROUPS, NODE_PARAMETERS, load_suite_config
from ..model.params import FieldSpec, ParameterError, ParamSet, RunParams, param_fields

#: the 1 kHz sample topics (ARCHITECTURE.md): every sample matters in lockstep
QOS_SAMPLES = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    durability=DurabilityPolicy.VOLATILE,
)
#: /clock: only the newest time matters; RELIABLE so the road never misses a tick
QOS_CLOCK = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    durability=DurabilityPolicy.VOLATILE,
)
#: slow status topics (/diagnostics, suspension_metrics)
QOS_STATUS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    durability=DurabilityPolicy.VOLATILE,
)

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2

_ROS_ARGS_HELP = (
    "ROS arguments go after --ros-args: --params-file FILE (config/*.yaml), "
    "-p name:=value, -r from:=to (topics are relative, so remaps work), "
    "--log-level LEVEL")


class NodeParam:
    """A node-level parameter (not part of the model): name, default, range, doc."""

    def __init__(self, name: str, default: Any, doc: str, lo: float = -math.inf,
                 hi: float = math.inf, unit: str = "", read_only: bool = True,
                 choices: tuple[str, ...] = ()) -> None:
        self.name = name
        self.default = default
        self.read_only = read_only
        self.spec = FieldSpec(lo, hi, unit, doc, choices=choices)

    def check(self, value: Any) -> Any:
        d = self.default
        if isinstance(d, bool):
            if not isinstance(value, bool):
                raise ParameterError(f"{self.name}: {value!r} is not true/false")
            return value
        if isinstance(d, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(f"{self.name}: {value!r} is not an integer")
            self.spec.check("", self.name, value)
            return value
        if isinstance(d, str) and not self.spec.choices:
            if not isinstance(value, str):
                raise ParameterError(f"{self.name}: {value!r} is not a string")
            return value
        return self.spec.check("", self.name, value)


def _descriptor(name: str, default: Any, spec: FieldSpec, read_only: bool) -> ParameterDescriptor:
    """ParameterDescriptor carrying the core's doc, unit and range."""
    unit = f" [{spec.unit}]" if spec.unit else ""
    text = f"{spec.doc}{unit}"
    if spec.choices:
        text += f"; one of {', '.join(spec.choices)}"
    elif not isinstance(default, (str, bool)):
        text += f"; range {spec.range_text()}"
    desc = ParameterDescriptor(name=name, description=text, read_only=read_only)
    if isinstance(default, bool) or isinstance(default, str):
        return desc
    if isinstance(default, int):
        if math.isfinite(spec.lo) and math.isfinite(spec.hi):
            desc.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi),
                                               step=1)]
        return desc
    if math.isfinite(spec.lo) or math.isfinite(spec.hi):
        # rclpy checks ranges inclusively; an open lower bound is the core's check
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(spec.lo), to_value=float(spec.hi), step=0.0)]
    return desc


def stamp_of(t_ns: int, msg: Time | None = None) -> Time:
    """builtin_interfaces/Time of t_ns nanoseconds (sim time = k*dt exactly)."""
    msg = Time() if msg is None else msg
    msg.sec, msg.nanosec = divmod(t_ns, 1_000_000_000)
    return msg


def index_of(stamp: Time, dt_ns: int) -> int:
    """Sample index k of a header stamp k*dt."""
    return (stamp.sec * 1_000_000_000 + stamp.nanosec + dt_ns // 2) // dt_ns


class StopFlag:
    """Set by SIGINT/SIGTERM; loops poll it so that every node ends cleanly.

    rclpy must be initialised with SignalHandlerOptions.NO so that its own
    SIGINT handler does not shut the context down before the node has said
    its last word (the final 0 V, the bag's summary). With `second_sigint_exits`
    a second Ctrl-C raises KeyboardInterrupt: leave now.
    """

    def __init__(self, second_sigint_exits: bool = True) -> None:
        self.signal: int | None = None
        self.second_sigint_exits = second_sigint_exits
        self._previous: dict[int, Any] = {}

    def __bool__(self) -> bool:
        return self.signal is not None

    @property
    def signal_name(self) -> str | None:
        return None if self.signal is None else signal.Signals(self.signal).name

    def handler(self, signum: int, _frame: FrameType | None) -> None:
        if self.signal is not None and signum == signal.SIGINT and self.second_sigint_exits:
            raise KeyboardInterrupt
        self.signal = signum

    def install(self) -> StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self.handler)
        return self

    def restore(self) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous.clear()


STOP = StopFlag()


def sched_priority_param() -> NodeParam:
    return NodeParam("sched_priority", 0,
                     "SCHED_FIFO priority of the process (0: normal scheduling); for realtime "
                     "runs on a loaded machine (needs root or CAP_SYS_NICE)", 0, 99)


#: (message type, topic, callback) of a 1 kHz input subscription
SampleInput = tuple[type, str, Callable[[Any], None]]


class SuspensionNode(Node):
    """A Node whose parameters are the core's dataclass fields plus NODE_PARAMS.

    Subclasses set NAME, GROUPS (core groups they own, e.g. ("controller",))
    and NODE_PARAMS, then read `self.run_params`, `self.groups[...]` and
    `self.node_values[...]`, all validated by the core before any declaration.
    """

    NAME = "node"
    GROUPS: tuple[str, ...] = ()
    NODE_PARAMS: tuple[NodeParam, ...] = ()
    #: core groups whose values may change while running (the rest are read_only)
    MUTABLE_GROUPS: tuple[str, ...] = ()

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NAME, **kwargs)
        self.exit_code = EXIT_OK
        self.done = False
        self._declare_all()
        if self.run_params.mode == "lockstep" and self.USE_SIM_TIME_IN_LOCKSTEP:
            self._use_sim_time()
        self.diagnostics: Diagnostics | None = None

    USE_SIM_TIME_IN_LOCKSTEP = True

    # -- parameters ----------------------------------------------------------
    def _core_fields(self) -> Iterable[tuple[str, str, Any, FieldSpec, bool]]:
        """(ros name, group, default, spec, read_only) of every core field."""
        for name, default, spec in param_fields(RunParams):
            yield name, "", default, spec, True
        for group in self.GROUPS:
            cls = GROUPS[group][1]
            for name, default, spec in param_fields(cls):
                yield f"{group}.{name}", group, default, spec, group not in self.MUTABLE_GROUPS

    def _declare_all(self) -> None:
        overrides: dict[str, Parameter] = getattr(self, "_parameter_overrides", {})
        known_nodes = NODE_PARAMETERS.get(self.NAME, set()) | NODE_PARAMETERS["/**"]
        node_params = {p.name: p for p in self.NODE_PARAMS}
        for p in self.NODE_PARAMS:
            if p.name not in known_nodes:  # config files could not set it: keep them in sync
                self.get_logger().warning(
                    f"{p.name} is missing from config_io.NODE_PARAMETERS[{self.NAME!r}]")
        core = {name: (group, default, spec, ro)
                for name, group, default, spec, ro in self._core_fields()}
        allowed = set(core) | set(node_params) | {"use_sim_time"}
        for name in sorted(overrides):
            if name not in allowed and not name.startswith("qos_overrides."):
                raise ParameterError(f"{self.NAME}.{name}: unknown parameter")
        values: dict[str, Any] = {}
        for name, (_, default, _, _) in core.items():
            values[name] = self._override_value(overrides, name, default)
        for name, p in node_params.items():
            values[name] = self._override_value(overrides, name, p.default)
        # validate with the core before declaring, so errors carry its wording
        self.run_params = RunParams.from_mapping(
            {n: values[n] for n, (g, *_) in core.items() if g == ""})
        self.groups: dict[str, ParamSet] = {}
        for group in self.GROUPS:
            cls = GROUPS[group][1]
            prefix = group + "."
            self.groups[group] = cls.from_mapping(
                {n[len(prefix):]: values[n] for n in core if n.startswith(prefix)})
        self.node_values: dict[str, Any] = {
            name: p.check(values[name]) for name, p in node_params.items()}
        for name, (_, default, spec, ro) in core.items():
            self.declare_parameter(name, self._typed(default, values[name]),
                                   _descriptor(name, default, spec, ro))
        for name, p in node_params.items():
            self.declare_parameter(name, self.node_values[name],
                                   _descriptor(name, p.default, p.spec, p.read_only))

    def _override_value(self, overrides: dict[str, Parameter], name: str, default: Any) -> Any:
        """The override's Python value; an integer for a double is promoted (YAML `2`)."""
        if name not in overrides:
            return default
        value = overrides[name].value
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, value)
        return value

    @staticmethod
    def _typed(default: Any, value: Any) -> Any:
        return float(value) if isinstance(default, float) else value

    def _use_sim_time(self) -> None:
        if not self.get_parameter("use_sim_time").value:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])

    def param(self, name: str) -> Any:
        return self.node_values[name]

    # -- time -----------------------------------------------------------------
    @property
    def dt_ns(self) -> int:
        return int(round(self.run_params.dt * 1e9))

    @property
    def n_steps(self) -> int:
        return int(round(self.run_params.duration / self.run_params.dt))

    # -- lifecycle --------------------------------------------------------------
    def finish(self, code: int = EXIT_OK) -> None:
        """Ask run() to return `code` after the current callback."""
        self.exit_code = code
        self.done = True

    def run(self) -> int:
        """Default loop: spin until finished or signalled."""
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)
        try:
            while not self.done and not STOP and rclpy.ok(context=self.context):
                executor.spin_once(timeout_sec=0.1)
        finally:
            executor.remove_node(self)
        self.on_shutdown()
        return self.exit_code

    def open_sample_inputs(self, inputs: Sequence[SampleInput],
                           timeout: float | None = None,
                           raw: Collection[str] = ()) -> list[Any] | None:
        """Subscribe the 1 kHz inputs; in lockstep only once each topic has a publisher.

        Why: a publisher that matched our reader before our reader matched it
        sends samples we drop; they come back only by a reliability repair,
        after the writer may have pushed them out of its KEEP_LAST history (a
        passive lockstep plant lost sample 0 that way on CI). A reader created
        after its writer was discovered is matched at creation, so the writer,
        which waits for its subscriber count, can only send to a listening
        reader. None when stopped, or (after an ERROR) when `timeout` ran out.
        Topics named in `raw` are subscribed raw: the callback gets the CDR
        bytes (decode them with pneumatic_suspension_ros.wire).
        """
        if self.run_params.mode == "lockstep":
            topics = [self.resolve_topic_name(topic) for _, topic, _ in inputs]
            if not self._wait_for_publishers(topics, timeout):
                return None
        return [self.create_subscription(msg_type, topic, callback, QOS_SAMPLES,
                                         raw=topic in raw)
                for msg_type, topic, callback in inputs]

    def _wait_for_publishers(self, topics: Sequence[str], timeout: float | None) -> bool:
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)  # parameters and /diagnostics keep being served
        deadline = math.inf if timeout is None else time.monotonic() + timeout
        logged: list[str] = []
        try:
            while not self.done and not STOP:
                missing = [t for t in topics if self.count_publishers(t) < 1]
                if not missing:
                    return True
                if missing != logged:
                    self.get_logger().info("lockstep: waiting for a publisher on "
                                           + ", ".join(missing) + " before subscribing")
                    logged = missing
                if time.monotonic() > deadline:
                    self.get_logger().error(f"no publisher on {', '.join(missing)} "
                                            f"within {timeout:g} s")
                    self.finish(EXIT_ERROR)
                    return False
                executor.spin_once(timeout_sec=0.02)
        finally:
            executor.remove_node(self)
            executor.shutdown()
        return False

    def spin_hot_until_done(self, subscriptions: Sequence[Any] | None,
                            service_period: float = 0.02,
                            poll: float | Callable[[], float] = 0.05,
                            between: Callable[[], None] | None = None) -> int:
        """run() for a node that reacts to 1 kHz samples: HotLoop until finished.

        `between` runs after every wake-up (at least every `poll` seconds; a
        callable `poll` is asked before each wait, so a watchdog can wake at
        its own deadline).
        """
        if subscriptions is None:  # stopped (or gave up) while waiting for its inputs
            self.on_shutdown()
            return self.exit_code
        hot = HotLoop(self, subscriptions, service_period=service_period)
        try:
            while not self.done and not STOP:
                hot.spin(poll() if callable(poll) else poll)
                if between is not None:
                    between()
        finally:
            hot.close()
        self.on_shutdown()
        return self.exit_code

    def on_shutdown(self) -> None:
        """Called once when run() ends (signal, finish() or error); log and save here."""


class Diagnostics:
    """A 1 Hz /diagnostics publisher whose status comes from a node callback.

    Runs on the steady clock so it keeps reporting when sim time stalls.
    """

    def __init__(self, node: Node, status: Callable[[], tuple[int, str, dict[str, Any]]],
                 period: float = 1.0, hardware_id: str = "quarter_car",
                 counter: Callable[[], int] | None = None) -> None:
        self.node = node
        self.status = status
        self.counter = counter  # samples handled so far: reported as rate_hz
        self._last = (time.monotonic(), counter() if counter else 0)
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", QOS_STATUS)
        self.name = f"{node.get_name()}: {node.get_name()}"
        self.hardware_id = hardware_id
        self.timer = node.create_timer(period, self.publish,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self) -> None:
        level, message, values = self.status()
        if self.counter is not None:
            now, count = time.monotonic(), self.counter()
            t0, c0 = self._last
            if now > t0:
                values = {"rate_hz": (count - c0) / (now - t0), **values}
            self._last = (now, count)
        self.publish_status(level, message, values)

    def publish_status(self, level: int, message: str, values: dict[str, Any]) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        st = DiagnosticStatus(level=bytes([level]), name=self.name, message=message,
                              hardware_id=self.hardware_id)
        st.values = [KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
        arr.status = [st]
        self.pub.publish(arr)


OK = int.from_bytes(DiagnosticStatus.OK, "little")
WARN = int.from_bytes(DiagnosticStatus.WARN, "little")
ERROR = int.from_bytes(DiagnosticStatus.ERROR, "little")


def _fmt(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


class DrainedGroup(CallbackGroup):
    """Entities the executor leaves alone: HotLoop or the recorder take their messages."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


_HOT_GROUP = DrainedGroup()


class HotLoop:
    """Wait on a node's 1 kHz subscriptions with one reusable rcl wait set.

    Why: SingleThreadedExecutor.spin_once rebuilds its wait set (and a timeout
    timer) over every entity of the node on each call, which costs about as
    much as the whole 1 ms tick. Measured (scripts/bench_hotloop.py: two
    processes ping-pong Imu/JointState bytes through HotLoop, private=True and
    False alternating, 3 s each, 7 pairs on this 2-core machine at load 10-11
    from other work): the private wait set made 490-12261 round trips/s, the
    spin_once path 286-1671; pairwise 3.7x faster in the median (0.5x to 11x),
    RTT p50 0.06-0.55 ms against 0.43-2.1 ms. Everything else of the node (parameter
    services, diagnostics timers, the use_sim_time /clock subscription) is
    serviced by a regular executor every `service_period` seconds.

    A subscription created with raw=True is taken raw: its callback gets the
    CDR bytes; one given the attribute `with_gid = True` gets (message,
    publisher GID) (nodes/publisher_gid.py: the plant's one commander on the
    valve). Where rclpy's private wait set API is missing (another rclpy),
    or with `private=False`, the executor's spin_once is used instead, and
    that is logged once (`fallback` says why).

    The garbage collector is kept out of the tick (`quiet_gc`, on by
    default): at start everything alive is collected and frozen (gc.freeze),
    then automatic collection is off while the loop runs; a young-generation
    collection runs from service() only when allocations pile up
    (GC_YOUNG_LIMIT, an escape hatch for long realtime runs), and close()
    collects fully and restores the collector (between runs).
    """

    #: gen-0 allocations after which service() collects the young generation
    GC_YOUNG_LIMIT = 100_000

    def __init__(self, node: Node, subscriptions: Sequence[Any],
                 service_period: float = 0.02, private: bool = True,
                 quiet_gc: bool = True) -> None:
        self.node = node
        self.subs = list(subscriptions)
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self.service_period_ns = int(service_period * 1e9)
        self._next_service = 0
        self._stack = ExitStack()
        self._ws = None
        self.fallback = "" if private else "private=False"
        self.gc_collections = 0  # young collections run by service()
        if private:
            try:
                from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
                for sub in self.subs:
                    self._stack.enter_context(sub.handle)
                self._stack.enter_context(node.context.handle)
                self._ws = _rclpy.WaitSet(len(self.subs), 0, 0, 0, 0, 0, node.context.handle)
                self._takes = [(sub.handle.pointer, sub.handle, sub.msg_type,
                                bool(getattr(sub, "raw", False)), sub.callback,
                                self._gid_taker(sub))
                               for sub in self.subs]
                for sub in self.subs:  # the executor must never take a hot sample itself
                    sub.callback_group = _HOT_GROUP
            except (ImportError, AttributeError, TypeError) as exc:  # another rclpy
                self._stack.close()
                self._ws = None
                self.fallback = f"{type(exc).__name__}: {exc}"
        if self._ws is None:
            node.get_logger().info(
                f"HotLoop: rclpy's private wait set is not used ({self.fallback}); "
                "waiting through SingleThreadedExecutor.spin_once (slower)")
        self._gc = GcQuiet() if quiet_gc else None

    def spin(self, timeout: float) -> None:
        """Dispatch whatever hot samples arrive within `timeout` s (0: poll)."""
        now = time.monotonic_ns()
        if now >= self._next_service:
            self._next_service = now + self.service_period_ns
            self.service()
            timeout = 0.0  # the caller's condition may hold now: let it look first
        ws = self._ws
        if ws is None:
            self.executor.spin_once(timeout_sec=timeout)
            return
        ws.clear_entities()
        for sub in self.subs:
            ws.add_subscription(sub.handle)
        ws.wait(int(timeout * 1e9))
        ready = ws.get_ready_entities("subscription")
        if not ready:
            return
        for pointer, handle, msg_type, raw, callback, gid_take in self._takes:
            if pointer in ready:
                if gid_take is not None:  # callback(message, publisher GID)
                    while (taken := gid_take()) is not None:
                        callback(*taken)
                    continue
                while True:
                    taken = handle.take_message(msg_type, raw)
                    if taken is None:
                        break
                    callback(taken[0])

    def _gid_taker(self, sub: Any) -> Callable[[], tuple[Any, bytes] | None] | None:
        """For a subscription marked `with_gid` (its callback takes (msg, gid)): the
        take that gives the publisher's GID; None (logged) where it cannot be had,
        and the callback gets the message alone."""
        if not getattr(sub, "with_gid", False):
            return None
        from .publisher_gid import GidTaker
        try:
            taker = GidTaker(sub)
        except (OSError, RuntimeError, AttributeError) as exc:
            self.node.get_logger().warning(
                f"HotLoop: no publisher GIDs on {sub.topic_name} ({exc}): "
                "every publisher's messages are taken")
            return None
        self._stack.callback(taker.close)
        return taker.take

    def service(self, budget: int = 8) -> None:
        """Run up to `budget` ready non-hot callbacks (services, timers, /clock)."""
        if self._gc is not None and gc.get_count()[0] > self.GC_YOUNG_LIMIT:
            # every 10th time generation 1 too: cycles that outlived one young collection
            self.gc_collections += 1
            gc.collect(1 if self.gc_collections % 10 == 0 else 0)
        for _ in range(budget):
            try:
                handler, _entity, _node = self.executor.wait_for_ready_callbacks(timeout_sec=0.0)
            except (TimeoutException, ShutdownException, ExternalShutdownException):
                return
            handler()
            handler.result()  # re-raise what the callback raised

    def close(self) -> None:
        self._ws = None
        self._stack.close()
        self.executor.remove_node(self.node)
        if self._gc is not None:
            self._gc.close()
            self._gc = None


class GcQuiet:
    """The garbage collector off for a run: collect + freeze now, restore on close().

    Why: a generation-2 collection of a node's heap takes milliseconds, longer
    than a tick, and it comes at a moment set by allocation counts, not by
    the loop. Objects alive at start-up (modules, messages, the model) are
    frozen out of every later collection; what the run allocates is freed by
    reference counting (the loop builds no cycles per tick). Nested uses
    (a node with two hot loops in turn) restore only at the outermost close.
    """

    _depth = 0
    _was_enabled = True

    def __init__(self) -> None:
        if GcQuiet._depth == 0:
            GcQuiet._was_enabled = gc.isenabled()
            gc.collect()
            gc.freeze()
            gc.disable()
        GcQuiet._depth += 1
        self._open = True

    def close(self) -> None:
        """Between runs: unfreeze, collect everything, collector back as it was."""
        if not self._open:
            return
        self._open = False
        GcQuiet._depth -= 1
        if GcQuiet._depth == 0:
            gc.unfreeze()
            gc.collect()
            if GcQuiet._was_enabled:
                gc.enable()


# -- CPU affinity ---------------------------------------------------------------
#: which of the allowed CPUs each loop role takes (index into the sorted allowed set)
AFFINITY_ROLES = {"plant": 0, "controller": 1}


def cpu_affinity_param() -> NodeParam:
    return NodeParam("cpu_affinity", "auto",
                     "pin every thread of the process to one CPU (plant and controller on "
                     "different ones): auto = on in realtime when the machine has >= 2 "
                     "CPUs, off in lockstep", choices=("auto", "on", "off"))


def affinity_cpu(role: str, setting: str, mode: str,
                 allowed: Collection[int] | None = None) -> int | None:
    """The CPU `role` is pinned to under `setting` in `mode`, or None (not pinned).

    Why roles and not numbers: plant and controller must land on different
    CPUs so that the one answering does not wait for the other to be
    descheduled; on one CPU pinning cannot help and is skipped.
    """
    if role not in AFFINITY_ROLES:
        raise ValueError(f"cpu_affinity role {role!r}: expected one of "
                         f"{', '.join(AFFINITY_ROLES)}")
    if setting not in ("auto", "on", "off"):
        raise ValueError(f"cpu_affinity {setting!r}: expected auto, on or off")
    cpus = sorted(os.sched_getaffinity(0) if allowed is None else allowed)
    if setting == "off" or len(cpus) < 2 or (setting == "auto" and mode != "realtime"):
        return None
    return cpus[AFFINITY_ROLES[role] % len(cpus)]


def pin_process(role: str, setting: str, mode: str, logger: Any) -> int | None:
    """Pin every thread of this process (the middleware's too) to affinity_cpu(); the CPU.

    Why every thread: the DDS receive thread that wakes the node's wait set
    should run on the node's CPU, next to the data it hands over.
    """
    cpu = affinity_cpu(role, setting, mode)
    if cpu is None:
        return None
    try:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setaffinity(int(tid), {cpu})
    except (OSError, AttributeError) as exc:
        logger.warning(f"cpu_affinity {setting}: pinning {role} to CPU {cpu} refused ({exc}); "
                       "running unpinned")
        return None
    logger.info(f"cpu_affinity {setting}: {role} pinned to CPU {cpu}")
    return cpu


# -- main ---------------------------------------------------------------------
def set_realtime_priority(priority: int, logger: Any) -> bool:
    """SCHED_FIFO at `priority` for every thread of this process (0: leave as is).

    Why every thread: the middleware's receive threads wake the node's wait
    set, so they must not queue behind other processes either. Measured here
    with two busy neighbours: realtime overruns 4-34 -> 0 in 3 s.
    """
    if priority <= 0:
        return False
    try:
        param = os.sched_param(priority)
        for tid in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, param)
    except (OSError, AttributeError) as exc:
        logger.warning(f"sched_priority {priority}: SCHED_FIFO refused ({exc}); "
                       "running at normal priority")
        return False
    logger.info(f"running SCHED_FIFO at priority {priority}")
    return True


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(non-ROS args, ROS args) the way rcl splits them (--ros-args ... [--])."""
    plain: list[str] = []
    ros: list[str] = []
    inside = False
    for arg in argv:
        if arg == "--ros-args":
            inside = True
        elif inside and arg == "--":
            inside = False
        elif inside:
            ros.append(arg)
        else:
            plain.append(arg)
    return plain, ros


def params_files(ros_args: Sequence[str]) -> list[str]:
    files = []
    for i, arg in enumerate(ros_args):
        if arg == "--params-file" and i + 1 < len(ros_args):
            files.append(ros_args[i + 1])
    return files


def _error(prog: str, message: str) -> None:
    # before (or instead of) a node, the only honest channel is stderr, one line
    sys.stderr.write(f"{prog}: error: {message}\n")
    sys.stderr.flush()


def run_node(node_cls: type[SuspensionNode], argv: Sequence[str] | None = None) -> int:
    """Parse the CLI, validate the params files with the core, run the node.

    Returns the exit code: 0 done or signalled, 1 bad parameter/file/runtime
    error, 2 CLI misuse (unknown argument).
    """
    argv = list(sys.argv if argv is None else argv)
    prog = node_cls.NAME
    plain, ros = split_ros_args(argv)
    parser = argparse.ArgumentParser(
        prog=prog, description=(node_cls.__doc__ or "").strip().splitlines()[0],
        epilog=_ROS_ARGS_HELP)
    parser.parse_args(plain[1:])  # --help exits 0, anything unknown exits 2
    for path in params_files(ros):
        try:
            load_suite_config(path)
        except ParameterError as exc:
            _error(prog, str(exc))
            return EXIT_ERROR
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl's argument errors (unknown ROS args, bad remap)
        _error(prog, f"invalid ROS arguments: {str(exc).splitlines()[0]}")
        return EXIT_USAGE
    STOP.install()
    node: SuspensionNode | None = None
    try:
        try:
            node = node_cls()
        except ParameterError as exc:
            _error(prog, str(exc))
            return EXIT_ERROR
        except Exception as exc:  # rclpy's own parameter exceptions
            if type(exc).__name__.startswith(("InvalidParameter", "ParameterException")):
                _error(prog, str(exc).splitlines()[0])
                return EXIT_ERROR
            raise
        if "sched_priority" in node.node_values:
            set_realtime_priority(node.node_values["sched_priority"], node.get_logger())
        try:
            return node.run()
        except KeyboardInterrupt:
            return EXIT_OK
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        STOP.restore()


def node_param_names(node_cls: type[SuspensionNode]) -> list[str]:
    return [p.name for p in node_cls.NODE_PARAMS]


__all__ = [
    "Diagnostics", "ERROR", "EXIT_ERROR", "EXIT_OK", "EXIT_USAGE", "GcQuiet", "HotLoop",
    "NodeParam", "OK", "affinity_cpu", "cpu_affinity_param", "pin_process",
    "ParameterType", "QOS_CLOCK", "QOS_SAMPLES", "QOS_STATUS", "STOP", "SampleInput", "StopFlag",
    "SuspensionNode",
    "WARN", "index_of", "run_node", "stamp_of",
]
