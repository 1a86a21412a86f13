"""Helpers of the hardware-in-the-loop tests (test_hil_*.py); not a test module.

`probe` is an rclpy node inside the test process, on the test's own
ROS_DOMAIN_ID (from the `ros_env` fixture) and context, so a test can play
the rig: publish crafted samples to a node under test and record what it
answers, each message with its monotonic receive time.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest

from conftest import import_rclpy  # noqa: E402

from pneumatic_suspension_ros.launch.graph import CONTROLLER_EXES, CONTROLLERS  # noqa: E402
from pneumatic_suspension_ros.nodes.lifecycle_client import RESEND_AFTER_S  # noqa: E402

rclpy = import_rclpy()

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

#: the suite's 1 kHz QoS (docs/ARCHITECTURE.md)
QOS_SAMPLES = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         depth=1000, durability=DurabilityPolicy.VOLATILE)
QOS_STATUS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                        depth=100, durability=DurabilityPolicy.VOLATILE)
MS = 1_000_000

OK, WARN, ERROR = 0, 1, 2

__all__ = ["CONTROLLER_EXES", "CONTROLLERS"]  # for the modules that take controller_fixture


def stamp_ns(stamp: Any) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def set_stamp(msg: Any, t_ns: int) -> Any:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    return msg


@dataclass
class Received:
    """One message as the probe got it.

    `t` is when the test's callback ran, behind the probe's Python executor;
    `received_ns` is when the middleware put the sample into the probe's
    reader (system clock, rmw's message info): what a reader on the wire saw,
    whatever the executor's lag. `stamp` is header.stamp in ns, read once at
    receipt so that a wait's predicate does not decode every message again.
    """

    t: float     # time.monotonic() at receipt
    msg: Any
    received_ns: int = 0
    source_ns: int = 0   # the writer's publish time (system clock)
    stamp: int | None = None


@dataclass
class Status:
    """One DiagnosticStatus, flattened."""

    t: float
    node: str
    level: int
    message: str
    values: dict[str, str]

    def num(self, key: str, missing: float | None = None) -> float:
        """`key`'s value; `missing` where the status has no such key (a managed node's
        report while unconfigured has no counts), else KeyError."""
        if missing is not None and key not in self.values:
            return missing
        return float(self.values[key])


class Probe:
    """An in-process rclpy node on the test's domain: publish, record, wait."""

    def __init__(self, env: dict[str, str]) -> None:
        for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION", "ROS_STATIC_PEERS"):
            if key in env:
                os.environ[key] = env[key]
            else:
                os.environ.pop(key, None)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("hil_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.inbox: dict[str, list[Received]] = {}
        self.subscriptions: dict[str, Any] = {}
        self.diagnostics: list[Status] = []
        self._takers: list[tuple[Any, Callable[[Any, dict[str, int]], None]]] = []
        self.subscribe(DiagnosticArray, "/diagnostics", QOS_STATUS, self._on_diag)

    def realtime_receive(self, priority: int) -> bool:
        """The probe's middleware receive threads at SCHED_FIFO `priority`, as a rig's
        valve driver would run; False where not permitted (no CAP_SYS_NICE).

        Why: a message's receive time (Received.received_ns) is stamped by these
        threads; at normal priority beside a busy process they woke 5-15 ms late,
        which is the probe's own scheduling, not the writer's. Only these: the
        test's Python thread stays at normal priority.
        """
        tids = []
        for task in os.listdir("/proc/self/task"):
            try:
                with open(f"/proc/self/task/{task}/comm") as comm:
                    name = comm.read().strip()
            except OSError:
                continue
            if name.startswith(("dds.udp", "dds.shm")) and not name.startswith("dds.shm.wdog"):
                tids.append(int(task))
        try:
            for tid in tids:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except PermissionError:
            return False
        return bool(tids)

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile = QOS_SAMPLES) -> Any:
        return self.node.create_publisher(msg_type, topic, qos)

    def subscribe(self, msg_type: type, topic: str, qos: QoSProfile = QOS_SAMPLES,
                  callback: Callable[[Any], None] | None = None) -> list[Received]:
        box = self.inbox.setdefault(topic, [])

        def on_msg(msg: Any, info: dict[str, int]) -> None:
            header = getattr(msg, "header", None)
            box.append(Received(time.monotonic(), msg, info.get("received_timestamp", 0),
                                info.get("source_timestamp", 0),
                                None if header is None else stamp_ns(header.stamp)))
            if callback is not None:
                callback(msg)

        sub = self.node.create_subscription(msg_type, topic, on_msg, qos)
        self.subscriptions[topic] = sub
        self._takers.append((sub, on_msg))
        return box

    def unsubscribe(self, topic: str) -> None:
        """Destroy the probe's reader of `topic` (and stop taking from it)."""
        sub = self.subscriptions.pop(topic)
        self._takers = [(s, f) for s, f in self._takers if s is not sub]
        self.node.destroy_subscription(sub)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            self.diagnostics.append(Status(now, st.name.split(":", 1)[0], level, st.message,
                                           {kv.key: kv.value for kv in st.values}))

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._spin_ready(min(0.01, max(end - time.monotonic(), 0.0)))

    def _spin_ready(self, timeout: float, budget: float = 0.05) -> None:
        """Wait up to `timeout` for work, then take every message that is ready (for up
        to `budget` s) before the caller looks again.

        Why: one spin_once runs one callback, rebuilding the wait set each time,
        and a wait's predicate ran between every two: beside a busy process the
        probe took a few hundred of the loop's 2 000 messages a second, its
        readers' queues stayed full, and the controller's fail-safe 0 V, queued
        in order behind them, reached the test 4-13 s after the plant's kill
        (the test waited 5 s). The messages are taken straight from the readers,
        as rclpy's executor takes them.
        """
        self.executor.spin_once(timeout_sec=timeout)
        end = time.monotonic() + budget
        more = True
        while more and time.monotonic() < end:
            more = False
            for sub, on_msg in self._takers:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is not None:
                    on_msg(*taken)
                    more = True

    def spin_until(self, predicate: Callable[[], Any], timeout: float, what: str = "") -> Any:
        end = time.monotonic() + timeout
        while True:
            result = predicate()
            if result:
                return result
            if time.monotonic() > end:
                pytest.fail(f"timed out after {timeout} s waiting for {what or predicate}",
                            pytrace=False)
            self._spin_ready(0.005)

    def call(self, client: Any, request: Any, timeout: float, what: str) -> Any:
        """A service's answer, the request sent again while none comes (after 1 s, then 2 s,
        ...: nodes/lifecycle_client.RESEND_AFTER_S): rmw_fastrtps drops a response whose
        client reader has not matched the service's writer within 100 ms, as a client just
        created beside a busy process may not have. For requests that may be repeated."""
        self.spin_until(client.service_is_ready, timeout, f"{what}: the service")
        end, wait = time.monotonic() + timeout, RESEND_AFTER_S
        while True:
            future = client.call_async(request)
            resend_at = min(time.monotonic() + wait, end)
            while not future.done() and time.monotonic() < resend_at:
                self._spin_ready(0.005)
            if future.done():
                return future.result()
            client.remove_pending_request(future)
            if time.monotonic() >= end:
                pytest.fail(f"timed out after {timeout} s waiting for {what}", pytrace=False)
            wait *= 2

    def wait_for_subscribers(self, pub: Any, count: int = 1, timeout: float = 20.0) -> None:
        self.spin_until(lambda: pub.get_subscription_count() >= count, timeout,
                        f"{count} subscriber(s) of {pub.topic_name}")

    def wait_for_publishers(self, topic: str, count: int = 1, timeout: float = 20.0) -> None:
        self.spin_until(lambda: self.node.count_publishers(topic) >= count, timeout,
                        f"{count} publisher(s) of {topic}")

    def wait_for_matched_publishers(self, topic: str, count: int = 1,
                                    timeout: float = 20.0) -> None:
        """Until the probe's subscription of topic has matched count publishers.

        A publisher in the graph (wait_for_publishers) is not yet one that
        delivers to this subscription: a sample it sends before the match is lost.
        """
        sub = self.subscriptions[topic]
        self.spin_until(lambda: sub.get_publisher_count() >= count, timeout,
                        f"{count} publisher(s) of {topic} matched by the probe")

    def statuses(self, node: str, since: float = -math.inf) -> list[Status]:
        return [s for s in self.diagnostics if s.node == node and s.t >= since]

    def wait_status(self, node: str, predicate: Callable[[Status], bool], timeout: float,
                    since: float = -math.inf, what: str = "") -> Status:
        def found() -> Status | None:
            for s in self.statuses(node, since):
                if predicate(s):
                    return s
            return None
        return self.spin_until(found, timeout, what or f"a {node} diagnostic")

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def prime_answers(probe: Probe, send: Callable[[int], None], answers: list[Received],
                  timeout: float = 20.0, stamp_of: Callable[[int], int] = lambda k: k * MS
                  ) -> int:
    """Send samples 0, 1, ... (`send(k)`, stamped `stamp_of(k)`) until their answers
    reach the probe; the count.

    Why: the probe's reader can match the controller's writer
    (wait_for_matched_publishers) before that writer has matched the reader, and
    an answer published in between is lost (VOLATILE): a test expecting every
    answer waited 10 s for it (once in ~10 runs). Waits for the answer to the
    last sample sent, then clears `answers`; the test goes on from the count.
    """
    end = time.monotonic() + timeout
    k = 0
    while not answers:
        if time.monotonic() > end:
            pytest.fail(f"no answer to {k} priming samples in {timeout} s", pytrace=False)
        send(k)
        k += 1
        probe.spin(0.01)
    last = stamp_of(k - 1)
    probe.spin_until(lambda: any(stamp_ns(r.msg.header.stamp) == last for r in answers),
                     timeout, f"the answer to priming sample {k - 1}")
    answers.clear()
    return k


@pytest.fixture(name="controller", params=CONTROLLERS)
def controller_fixture(request) -> str:
    """python or ecu: which implementation runs as pi_controller (docs/ECU.md); its
    executable is CONTROLLER_EXES[controller]. Import controller_fixture into a test
    module to run its tests against both."""
    return request.param


@pytest.fixture(name="probe")
def probe_fixture(ros_env):
    """A Probe on the test's domain; import probe_fixture into a test module to use it."""
    p = Probe(ros_env)
    try:
        yield p
    finally:
        p.close()


def node_cmd(install_exe: Callable[[str], Any], name: str, *params: str,
             args: tuple[str, ...] = ()) -> list[str]:
    """[exe, --ros-args, -p a:=b, ...] with extra ROS args (remaps) after the parameters."""
    cmd = [str(install_exe(name)), "--ros-args"]
    for p in params:
        cmd += ["-p", p]
    return cmd + list(args)
