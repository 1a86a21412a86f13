"""A node's /diagnostics: one status a second, from a callback the node owns."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from .qos import QOS_STATUS
from .scheduling import scheduling_values

#: DiagnosticStatus levels as ints (the message holds them as one byte)
OK = int.from_bytes(DiagnosticStatus.OK, "little")
WARN = int.from_bytes(DiagnosticStatus.WARN, "little")
ERROR = int.from_bytes(DiagnosticStatus.ERROR, "little")

#: (level, message, key -> value) of one report
Status = tuple[int, str, dict[str, Any]]


class Diagnostics:
    """A periodic /diagnostics publisher whose status comes from a node callback.

    Runs on the steady clock so it keeps reporting when sim time stalls.
    With `counter` (samples handled so far) the report carries rate_hz.
    Every report ends with the process's scheduling, asked for and got
    (scheduling.GOT: sched_asked, sched_got, sched_why, cpu_affinity,
    cpu_wake_latency), so a run at normal priority says so, and why.
    """

    def __init__(self, node: Node, status: Callable[[], Status],
                 period: float = 1.0, hardware_id: str = "quarter_car",
                 counter: Callable[[], int] | None = None) -> None:
        self.node = node
        self.status = status
        self.counter = counter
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
        values = {**values, **scheduling_values()}
        st.values = [KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
        arr.status = [st]
        self.pub.publish(arr)


def _fmt(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


__all__ = ["ERROR", "OK", "WARN", "Diagnostics", "Status"]
