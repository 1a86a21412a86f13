"""The node bases: ParamNode (every executable) and SuspensionNode (the loop's nodes).

ParamNode declares NODE_PARAMS through the one schema (nodes/params.py),
refuses unknown overrides, and gives run_node its lifecycle: run() returns
the exit code, finish() asks it to. SuspensionNode adds the core's run
settings and the model groups it owns, validated by the core's dataclasses
before any declaration (so errors carry the core's wording), and the 1 kHz
plumbing: inputs subscribed once their publishers exist, and the hot loop.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable, Collection, Iterable, Sequence
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile

from ..model.config_io import ALL_NODES, GROUPS, NODE_PARAMETERS
from ..model.params import FieldSpec, ParameterError, ParamSet, RunParams, param_fields
from .diagnostics import Diagnostics
from .hot_loop import HotLoop
from .params import NodeParam, check_known, descriptor, override_value
from .stop import EXIT_ERROR, EXIT_OK, STOP
from .qos import QOS_SAMPLES

#: the run settings of a params file's '/**' section (configuration, mode, dt, ...)
RUN_SETTINGS = frozenset(name for name, _, _ in param_fields(RunParams))

#: (message type, topic, callback) of a 1 kHz input subscription
SampleInput = tuple[type, str, Callable[[Any], None]]


def lockstep_reader_qos(n_steps: int) -> QoSProfile:
    """QOS_SAMPLES with a history that holds all n_steps + 1 samples of a lockstep run.

    Why: in lockstep nothing paces the plant by a reader it does not wait an
    answer from (rms_metrics, a recorder): one that was starved and took
    nothing while the plant sent more than its KEEP_LAST depth (1000) lost
    the oldest (sample 0 of a 1 s run: "samples 0..0 never arrived"), though
    the writer had them acknowledged. Memory is taken only for what queues.
    """
    if n_steps < 0:
        raise ValueError(f"n_steps must be >= 0, not {n_steps}")
    return QoSProfile(reliability=QOS_SAMPLES.reliability, history=QOS_SAMPLES.history,
                      depth=max(QOS_SAMPLES.depth, n_steps + 1),
                      durability=QOS_SAMPLES.durability)


def autostart_off(overrides: dict[str, Parameter]) -> bool:
    """The node was started with autostart false (-p or a params file)."""
    given = overrides.get("autostart")
    return given is not None and given.value is False


class ParamNode(Node):
    """A Node whose parameters are NODE_PARAMS, run by process.run_node.

    Subclasses set NAME and NODE_PARAMS, read `self.node_values[...]` (or
    `param(name)`), and override run() (default: spin until finish() or a
    signal) and on_shutdown(). The run settings of a shared params file
    ('/**') are not this node's: they are accepted and left undeclared.
    """

    NAME = "node"
    NODE_PARAMS: tuple[NodeParam, ...] = ()
    #: a second SIGINT raises KeyboardInterrupt (off: the node always ends its own way)
    SECOND_SIGINT_EXITS = True
    #: exceptions of the constructor that run_node reports in one line, exit 1
    START_ERRORS: tuple[type[Exception], ...] = ()
    #: a managed node (nodes/lifecycle.py) started with autostart false keeps a refused
    #: start value for configure to judge, and stays up unconfigured, instead of exiting
    DEFERS_START_ERRORS = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NAME, **kwargs)
        self.exit_code = EXIT_OK
        self.done = False
        self.diagnostics: Diagnostics | None = None
        #: the start value refused (managed, autostart false): configure refuses with it
        self.start_error: str | None = None
        try:
            self._declare_all()
        except ParameterError as exc:
            if not (self.DEFERS_START_ERRORS and autostart_off(
                    getattr(self, "_parameter_overrides", {}))):
                raise
            self.start_error = str(exc)
            self.node_values = {}  # nothing applied: configure refuses with start_error
            if not self.has_parameter("autostart"):
                self.declare_parameter("autostart", False)

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        """Positional/CLI arguments of this executable (none by default)."""

    # -- parameters ----------------------------------------------------------
    def _core_names(self) -> set[str]:
        """Names the core declares for this node (SuspensionNode: run settings, groups)."""
        return set()

    def _ignored_names(self) -> Collection[str]:
        return RUN_SETTINGS

    def _declare_core(self, overrides: dict[str, Parameter]) -> None:
        """Validate and declare the core's fields (none here)."""

    def _declare_all(self) -> None:
        overrides: dict[str, Parameter] = getattr(self, "_parameter_overrides", {})
        known = NODE_PARAMETERS.get(self.NAME, set()) | NODE_PARAMETERS[ALL_NODES]
        for p in self.NODE_PARAMS:
            if p.name not in known:  # config files could not set it: keep them in sync
                self.get_logger().warning(
                    f"{p.name} is missing from config_io.NODE_PARAMETERS[{self.NAME!r}]")
        allowed = self._core_names() | {p.name for p in self.NODE_PARAMS} | {"use_sim_time"}
        check_known(self.NAME, overrides, allowed, self._ignored_names())
        values = {p.name: override_value(overrides, p.name, p.default) for p in self.NODE_PARAMS}
        self._declare_core(overrides)
        self.node_values: dict[str, Any] = {
            p.name: p.check(values[p.name]) for p in self.NODE_PARAMS}
        for p in self.NODE_PARAMS:
            self.declare_parameter(p.name, p.ros_value(self.node_values[p.name]),
                                   p.descriptor())

    def param(self, name: str) -> Any:
        return self.node_values[name]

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

    def on_shutdown(self) -> None:
        """Called once when run() ends (signal, finish() or error); log and save here."""


class SuspensionNode(ParamNode):
    """A ParamNode whose parameters are also the core's dataclass fields.

    Subclasses set GROUPS (core groups they own, e.g. ("controller",)),
    then read `self.run_params` and `self.groups[...]`, validated by the core.
    In lockstep the node follows /clock (use_sim_time) unless
    USE_SIM_TIME_IN_LOCKSTEP is off (the plant, which publishes it).
    """

    GROUPS: tuple[str, ...] = ()
    #: core groups whose values may change while running (the rest are read_only)
    MUTABLE_GROUPS: tuple[str, ...] = ()
    USE_SIM_TIME_IN_LOCKSTEP = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if self.start_error is None and self.run_params.mode == "lockstep" \
                and self.USE_SIM_TIME_IN_LOCKSTEP:
            self._use_sim_time()

    # -- parameters ----------------------------------------------------------
    def _core_fields(self) -> Iterable[tuple[str, str, Any, FieldSpec, bool]]:
        """(ros name, group, default, spec, read_only) of every core field."""
        for name, default, spec in param_fields(RunParams):
            yield name, "", default, spec, True
        for group in self.GROUPS:
            cls = GROUPS[group][1]
            for name, default, spec in param_fields(cls):
                yield f"{group}.{name}", group, default, spec, group not in self.MUTABLE_GROUPS

    def _core_names(self) -> set[str]:
        return {name for name, *_ in self._core_fields()}

    def _ignored_names(self) -> Collection[str]:
        return ()

    def _declare_core(self, overrides: dict[str, Parameter]) -> None:
        core = {name: (group, default, spec, ro)
                for name, group, default, spec, ro in self._core_fields()}
        values = {name: override_value(overrides, name, default)
                  for name, (_, default, _, _) in core.items()}
        # validate with the core before declaring, so errors carry its wording
        self.run_params = RunParams.from_mapping(
            {n: values[n] for n, (g, *_) in core.items() if g == ""})
        self.groups: dict[str, ParamSet] = {}
        for group in self.GROUPS:
            cls = GROUPS[group][1]
            prefix = group + "."
            self.groups[group] = cls.from_mapping(
                {n[len(prefix):]: values[n] for n in core if n.startswith(prefix)})
        for name, (_, default, spec, ro) in core.items():
            value = float(values[name]) if isinstance(default, float) else values[name]
            self.declare_parameter(name, value, descriptor(name, default, spec, ro))

    def _use_sim_time(self) -> None:
        if not self.get_parameter("use_sim_time").value:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])

    # -- time -----------------------------------------------------------------
    @property
    def dt_ns(self) -> int:
        return int(round(self.run_params.dt * 1e9))

    @property
    def n_steps(self) -> int:
        return int(round(self.run_params.duration / self.run_params.dt))

    # -- 1 kHz inputs -----------------------------------------------------------
    def open_sample_inputs(self, inputs: Sequence[SampleInput],
                           timeout: float | None = None,
                           raw: Collection[str] = (),
                           waited: Collection[str] | None = None,
                           whole_run: Collection[str] = ()) -> list[Any] | None:
        """Subscribe the 1 kHz inputs; in lockstep only once each topic has a publisher.

        Why: a publisher that matched our reader before our reader matched it
        sends samples we drop; they come back only by a reliability repair,
        after the writer may have pushed them out of its KEEP_LAST history (a
        passive lockstep plant lost sample 0 that way on CI). A reader created
        after its writer was discovered is matched at creation, so the writer,
        which waits for its subscriber count, can only send to a listening
        reader. None when stopped, or (after an ERROR) when `timeout` ran out.
        Topics named in `raw` are subscribed raw: the callback gets the CDR
        bytes (decode them with pneumatic_suspension_ros.wire). In lockstep
        the reader's history holds the whole run (lockstep_reader_qos).
        With `waited` (topic names), only those are waited for and get that
        history; the others are heard, not relied on (the passive plant's
        valve_voltage: counted, never obeyed), and subscribed with them.
        Topics in `whole_run` get that history in realtime too: an input whose
        first sample must not be lost to a start-up that took longer than its
        KEEP_LAST depth (the plant's road_height: beside a busy process the
        plant's first take came 1.1-2.5 s after its reader existed, while
        road_profile, its sample 0 acknowledged, had sent 1 152-2 546 more).
        """
        wait_for = [t for _, t, _ in inputs if waited is None or t in waited]
        qos = {t: lockstep_reader_qos(self.n_steps) if t in whole_run else QOS_SAMPLES
               for _, t, _ in inputs}
        if self.run_params.mode == "lockstep":
            topics = [self.resolve_topic_name(topic) for topic in wait_for]
            if not self._wait_for_publishers(topics, timeout):
                return None
            qos.update(dict.fromkeys(wait_for, lockstep_reader_qos(self.n_steps)))
        return [self.create_subscription(msg_type, topic, callback, qos[topic],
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
                            between: Callable[[], None] | None = None,
                            batch_period: float = 0.0,
                            service_after: Sequence[Any] = ()) -> int:
        """run() for a node that reacts to 1 kHz samples: HotLoop until finished.

        `between` runs after every wake-up (at least every `poll` seconds; a
        callable `poll` is asked before each wait, so a watchdog can wake at
        its own deadline). A node with no deadline per sample (rms_metrics)
        gives a `batch_period`: after each wake-up it sleeps that long, so
        the samples meanwhile queue in its reader and are taken together,
        one wake-up per period instead of one per sample. `service_after`:
        the inputs after whose samples HotLoop services the rest of the node
        (HotLoop's docstring).
        """
        if subscriptions is None:  # stopped (or gave up) while waiting for its inputs
            self.on_shutdown()
            return self.exit_code
        hot = HotLoop(self, subscriptions, service_period=service_period,
                      service_after=service_after)
        try:
            while not self.done and not STOP:
                hot.spin(poll() if callable(poll) else poll)
                if between is not None:
                    between()
                if batch_period > 0.0:
                    time.sleep(batch_period)
        finally:
            hot.close()
        self.on_shutdown()
        return self.exit_code


__all__ = ["RUN_SETTINGS", "ParamNode", "SampleInput", "SuspensionNode", "lockstep_reader_qos"]
