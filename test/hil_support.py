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

from pneumatic_suspension_ros.launch.graph import CONTROLLER_EXES, CONTROLLERS

rclpy = pytest.importorskip("rclpy")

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
    t: float     # time.monotonic() at receipt
    msg: Any


@dataclass
class Status:
    """One DiagnosticStatus, flattened."""

    t: float
    node: str
    level: int
    message: str
    values: dict[str, str]

    def num(self, key: str) -> float:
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
        self.subscribe(DiagnosticArray, "/diagnostics", QOS_STATUS, self._on_diag)

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile = QOS_SAMPLES) -> Any:
        return self.node.create_publisher(msg_type, topic, qos)

    def subscribe(self, msg_type: type, topic: str, qos: QoSProfile = QOS_SAMPLES,
                  callback: Callable[[Any], None] | None = None) -> list[Received]:
        box = self.inbox.setdefault(topic, [])

        def on_msg(msg: Any) -> None:
            box.append(Received(time.monotonic(), msg))
            if callback is not None:
                callback(msg)

        self.subscriptions[topic] = self.node.create_subscription(msg_type, topic, on_msg, qos)
        return box

    def _on_diag(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            self.diagnostics.append(Status(now, st.name.split(":", 1)[0], level, st.message,
                                           {kv.key: kv.value for kv in st.values}))

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(end - time.monotonic(), 0.0)))

    def spin_until(self, predicate: Callable[[], Any], timeout: float, what: str = "") -> Any:
        end = time.monotonic() + timeout
        while True:
            result = predicate()
            if result:
                return result
            if time.monotonic() > end:
                pytest.fail(f"timed out after {timeout} s waiting for {what or predicate}",
                            pytrace=False)
            self.executor.spin_once(timeout_sec=0.005)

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
