"""A listener of /diagnostics in a process that runs no node: the suite's status line, the soak.

Why /diagnostics: every node already reports its counters there once a
second (nodes/diagnostics.py), so watching a run costs the loop nothing but
one more reader of a 1 Hz topic; the line's text is progress.suite_status.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TextIO

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from ..progress import StatusLine, suite_status
from .qos import QOS_STATUS


class DiagnosticsListener:
    """The newest /diagnostics status of every node, from a thread of this process.

    Its own rclpy context, with no signal handlers: the process keeps its own
    (the launcher's stop on SIGINT, a benchmark's Ctrl-C).
    """

    def __init__(self, name: str) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context,
                                      start_parameter_services=False)
        self.latest: dict[str, dict[str, Any]] = {}
        self.lock = threading.Lock()
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on, QOS_STATUS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, name=f"{name}_spin", daemon=True)
        self.thread.start()

    def _on(self, msg: Any) -> None:
        with self.lock:
            for st in msg.status:
                node = st.name.split(":", 1)[0]
                values = {kv.key: kv.value for kv in st.values}
                self.latest[node] = {"level": st.level[0] if isinstance(st.level, bytes)
                                     else int(st.level), "message": st.message,
                                     "values": values, "t": time.monotonic()}

    def _spin(self) -> None:
        while not self._stop:
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # context shut down under us
                return

    def get(self, node: str) -> dict[str, Any]:
        with self.lock:
            return dict(self.latest.get(node, {}))

    def values(self, node: str) -> dict[str, Any] | None:
        return self.get(node).get("values")

    def close(self) -> None:
        self._stop = True
        self.thread.join(2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@contextmanager
def suite_status_line(duration: float, stream: TextIO) -> Iterator[StatusLine]:
    """While the block runs, one line on `stream` with the run's state, about once a second."""
    listener = DiagnosticsListener("run_suite_status")
    line = StatusLine(lambda: suite_status(duration, listener.values("plant"),
                                           listener.values("rms_metrics")),
                      stream=stream, enabled=True)
    done = threading.Event()

    def refresh() -> None:
        while not done.wait(0.2):
            line.poll()

    thread = threading.Thread(target=refresh, name="run_suite_status", daemon=True)
    thread.start()
    try:
        yield line
    finally:
        done.set()
        thread.join(2.0)
        line.close()
        listener.close()


__all__ = ["DiagnosticsListener", "suite_status_line"]
