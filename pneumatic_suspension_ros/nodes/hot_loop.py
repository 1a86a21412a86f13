"""The 1 kHz wait: HotLoop (one reusable rcl wait set), DrainedGroup, GcQuiet."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.executors import (
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
    TimeoutException,
)
from rclpy.node import Node


class DrainedGroup(CallbackGroup):
    """Entities the executor leaves alone: HotLoop or the recorder take their messages."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


_HOT_GROUP = DrainedGroup()


def private_wait_set(context: Any, subscriptions: int) -> Any:
    """rclpy's own rcl wait set for `subscriptions` subscriptions, reused across waits.

    Not public rclpy API: ImportError, AttributeError or TypeError where another
    rclpy lacks it (callers then fall back to the executor).
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    return _rclpy.WaitSet(subscriptions, 0, 0, 0, 0, 0, context.handle)


class HotLoop:
    """Wait on a node's 1 kHz subscriptions with one reusable rcl wait set.

    Why: SingleThreadedExecutor.spin_once rebuilds its wait set (and a timeout
    timer) over every entity of the node on each call, which costs about as
    much as the whole 1 ms tick. Measured with benchmarks/hotloop.py (two
    processes ping-pong raw Imu/JointState through HotLoop, private=True and
    False alternating, 3 s each, on this 2-core VM busy with other work): the
    private wait set makes 3.4x the round trips/s of spin_once in the median
    (5 pairs at load 8.5: 2.6x-6.7x, 1654-3978 against 564-1164 round trips/s,
    RTT p50 0.10-0.14 ms against 0.49-0.62 ms; before, 7 pairs at load 10-11:
    3.7x, 0.5x-11x). Everything else of the node (parameter services,
    diagnostics timers, the use_sim_time /clock subscription) is serviced by
    a regular executor every `service_period` seconds.

    A subscription created with raw=True is taken raw: its callback gets the
    CDR bytes; one given the attribute `with_gid = True` gets (message,
    publisher GID) (nodes/publisher_gid.py: the plant's one commander on the
    valve). Where rclpy's private wait set API is missing (another rclpy),
    or with `private=False`, the executor's spin_once is used instead, and
    that is logged once (`fallback` says why); a `with_gid` callback then
    gets the message alone (sender None), and the log line says so.

    `service_after` (subscriptions): service() runs right after one of
    their samples was dispatched, not before a wait: the loop's nodes name
    the input they answer (the controller sprung_accel, the plant
    valve_voltage), after which the next sample is most of a tick away; a
    service() call costs 0.1-1 ms (the executor rebuilds its wait set over
    every entity) and, run as a sample arrived, it delayed that sample's
    answer (realtime, 15 s: a plant service() overlapped 3.2 % of all
    sample->answer windows and 21-31 % of the top 1 %; with service_after
    0.2 % of all). Without such a sample for one more period (waiting for
    peers, a fail-safe) it runs before the wait again. `clock` (monotonic
    ns) is injected for the tests.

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
                 quiet_gc: bool = True, service_after: Sequence[Any] = (),
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.node = node
        self.subs = list(subscriptions)
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self.service_period_ns = int(service_period * 1e9)
        self._next_service = 0
        self._after = {sub.handle.pointer for sub in service_after}
        self._clock = clock
        self._stack = ExitStack()
        self._ws = None
        self.fallback = "" if private else "private=False"
        self.gc_collections = 0  # young collections run by service()
        if private:
            try:
                for sub in self.subs:
                    self._stack.enter_context(sub.handle)
                self._stack.enter_context(node.context.handle)
                self._ws = private_wait_set(node.context, len(self.subs))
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
            no_gid = [sub.topic_name for sub in self.subs if getattr(sub, "with_gid", False)]
            node.get_logger().info(
                f"HotLoop: rclpy's private wait set is not used ({self.fallback}); "
                "waiting through SingleThreadedExecutor.spin_once (slower)"
                + (f"; no publisher GIDs on {', '.join(no_gid)}" if no_gid else ""))
        self._gc = GcQuiet() if quiet_gc else None

    def spin(self, timeout: float) -> None:
        """Dispatch whatever hot samples arrive within `timeout` s (0: poll)."""
        now = self._clock()
        if now >= self._next_service + (self.service_period_ns if self._after else 0):
            self._service(now)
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
        answered = False
        for pointer, handle, msg_type, raw, callback, gid_take in self._takes:
            if pointer in ready:
                answered = answered or pointer in self._after
                if gid_take is not None:  # callback(message, publisher GID)
                    while (taken := gid_take()) is not None:
                        callback(*taken)
                    continue
                while True:
                    taken = handle.take_message(msg_type, raw)
                    if taken is None:
                        break
                    callback(taken[0])
        if answered and (now := self._clock()) >= self._next_service:
            self._service(now)

    def _service(self, now: int) -> None:
        self._next_service = now + self.service_period_ns
        self.service()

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


__all__ = ["DrainedGroup", "GcQuiet", "HotLoop", "private_wait_set"]
