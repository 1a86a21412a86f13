"""rms_metrics: paper eq. 22 (max, RMS) and extras over every sample (model.metrics).

Feeds RunningMetrics exactly the plant's samples in order, so the summary of
a lockstep run equals the offline one bit for bit. Writes the JSON summary
when the final sample arrived or on shutdown. In realtime, `start_timeout`
and `idle_timeout` end the run on this node's steady clock when the samples
never come, stop, or outlast the duration (loop/run_end.py; rig mode).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from array import array
from pathlib import Path

from geometry_msgs.msg import PointStamped
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import Imu, JointState

from ..model.metrics import TRACKED, RunningMetrics, format_table
from ..wire import decode_imu, decode_point_stamped
from ..wire_state import JointStatePositions
from .diagnostics import OK, WARN, Diagnostics
from .params import NodeParam
from .process import EXIT_ERROR, run_node
from .qos import QOS_STATUS
from .stamps import index_of_parts
from .suspension_node import SampleInput, SuspensionNode
from .rig_end import end_params, make_run_end

SOURCES = ("suspension_state", "sprung_topics")
#: what sprung_topics (a rig with only an accelerometer and a displacement sensor) measures
SPRUNG_ONLY = {"t", "sprung_accel", "sprung_displacement"}


class RmsMetricsNode(SuspensionNode):
    """Run metrics: max and RMS of the plant's samples, JSON summary at the end."""

    NAME = "rms_metrics"
    NODE_PARAMS = (
        NodeParam("source", "suspension_state",
                  "suspension_state (every PlantSample field) or sprung_topics "
                  "(sprung_accel + sprung_displacement only)", choices=SOURCES),
        NodeParam("summary_path", "", "write the JSON summary here ('' : do not write)"),
        NodeParam("label", "", "run label in the summary table ('' : configuration name)"),
        NodeParam("publish_period", 1.0, "suspension_metrics period", 0.01, 3600.0, "s"),
        NodeParam("exit_on_complete", True, "exit 0 after the final sample (k = N)"),
        NodeParam("take_period", 0.005, "take the queued samples every this long (0: each "
                  "on arrival; the reader's history holds what comes meanwhile)", 0.0, 0.1,
                  "s"),
        *end_params(),
    )

    def __init__(self) -> None:
        super().__init__()
        self.metrics = RunningMetrics(self.run_params.dt)
        self.N = self.n_steps
        self.next_k = 0
        self.missing = 0
        self.rejected = 0
        self.complete = False
        self.written = False
        self.source = self.param("source")
        self.label = self.param("label") or self.run_params.configuration
        self.undecodable = 0  # samples whose bytes were not the message (also rejected)
        self._state = JointStatePositions()
        self._dt_ns = self.dt_ns  # once: the property rounds on every call
        self._pending_accel: dict[int, float] = {}
        self._pending_disp: dict[int, float] = {}
        self.inputs: list[SampleInput] = (
            [(JointState, "suspension_state", self._on_state)]
            if self.source == "suspension_state" else
            [(Imu, "sprung_accel", self._on_accel),
             (PointStamped, "sprung_displacement", self._on_disp)])
        self.pub = self.create_publisher(JointState, "suspension_metrics", QOS_STATUS)
        self.diagnostics = Diagnostics(self, self._status,
                                       counter=lambda: self.metrics.count)
        self.create_timer(self.param("publish_period"), self._publish_summary,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.run_end = make_run_end(self)
        self.get_logger().info(f"expecting {self.N + 1} samples from {self.source}")

    # -- samples ------------------------------------------------------------
    def _accept(self, k: int) -> bool:
        """In-order check: a repeat is rejected, a gap is counted (and logged once)."""
        if k < self.next_k or k > self.N:
            self.rejected += 1
            return False
        if k > self.next_k:
            if not self.missing:
                self.get_logger().warning(f"samples {self.next_k}..{k - 1} never arrived")
            self.missing += k - self.next_k
        self.next_k = k + 1
        return True

    def _undecodable(self, topic: str, exc: ValueError) -> None:
        """Bytes that are not the message: rejected, logged once."""
        if not self.undecodable:
            self.get_logger().warning(f"{topic}: undecodable sample rejected ({exc})")
        self.undecodable += 1
        self.rejected += 1

    def _on_state(self, data: bytes) -> None:
        """A suspension_state sample (CDR: stamp, names and positions read)."""
        self.run_end.sample(time.monotonic_ns())
        try:
            sec, nanosec, names, values = self._state.decode(data)
        except ValueError as exc:
            self._undecodable("suspension_state", exc)
            return
        k = index_of_parts(sec, nanosec, self._dt_ns)
        if not self._accept(k):
            return
        self.metrics.update(dict(zip(names, values)))
        self._check_complete(k)

    def _on_accel(self, data: bytes) -> None:
        """A sprung_accel sample (CDR: stamp and linear_acceleration.z read)."""
        self._on_sprung(data, decode_imu, self._pending_accel, "sprung_accel")

    def _on_disp(self, data: bytes) -> None:
        """A sprung_displacement sample (CDR: stamp and point.z read)."""
        self._on_sprung(data, decode_point_stamped, self._pending_disp, "sprung_displacement")

    def _on_sprung(self, data: bytes, decode: Callable[[bytes], tuple[int, int, float]],
                   pending: dict[int, float], topic: str) -> None:
        """One sample of the sprung_topics pair: kept until its partner came (_pair)."""
        self.run_end.sample(time.monotonic_ns())
        try:
            sec, nanosec, value = decode(data)
        except ValueError as exc:
            self._undecodable(topic, exc)
            return
        pending[index_of_parts(sec, nanosec, self._dt_ns)] = value
        self._pair()

    def _pair(self) -> None:
        """Feed samples whose accel and displacement have both arrived, in index order.

        Each topic arrives in order, so a sample of one topic older than the
        other's oldest pending one will never find its partner: it is dropped
        and counted (keeping it blocked every later sample: a run that lost
        one displacement never completed). The gap is counted as missing when
        the next pair is accepted.
        """
        acc, disp = self._pending_accel, self._pending_disp
        while acc and disp:
            k = min(acc)
            if k not in disp:
                kd = min(disp)
                if kd < k:
                    disp.pop(kd)  # its accel never came
                else:
                    acc.pop(k)  # its displacement never came
                continue
            a, z = acc.pop(k), disp.pop(k)
            if self._accept(k):
                sample = dict.fromkeys(TRACKED.values(), 0.0)
                sample.update(t=k * self.run_params.dt, sprung_accel=a, sprung_displacement=z)
                self.metrics.update(sample)
                self._check_complete(k)

    def _check_complete(self, k: int) -> None:
        if k == self.N and not self.complete:
            self.complete = True
            self.write_summary()
            if self.param("exit_on_complete"):
                self.finish()

    # -- outputs ------------------------------------------------------------
    def summary(self) -> dict[str, float]:
        s = self.metrics.summary()
        if self.source == "sprung_topics":  # only what the rig measures
            s = {k: v for k, v in s.items() if k.startswith(("sprung_", "samples", "duration"))}
        return s

    def _publish_summary(self) -> None:
        s = self.summary()
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = list(s)
        msg.position = array("d", s.values())
        self.pub.publish(msg)

    def write_summary(self) -> None:
        """Final (or partial, on shutdown) summary: published once more, logged, JSON."""
        self._publish_summary()  # so a recorded bag ends with the final values
        s = self.summary()
        doc = {
            "label": self.label,
            "configuration": self.run_params.configuration,
            "mode": self.run_params.mode,
            "duration": self.run_params.duration,
            "dt": self.run_params.dt,
            "source": self.source,
            "complete": self.complete,
            "samples_expected": self.N + 1,
            "samples": self.metrics.count,
            "missing": self.missing,
            "rejected": self.rejected,
            "metrics": s,
        }
        self.get_logger().info(
            f"{'final' if self.complete else 'partial'} metrics "
            f"({self.metrics.count}/{self.N + 1} samples, missing {self.missing}):\n"
            + format_table({self.label: s}))
        path = self.param("summary_path")
        if path:
            try:
                Path(path).parent.mkdir(parents=True, exist_ok=True)
                Path(path).write_text(json.dumps(doc, indent=2, allow_nan=True) + "\n")
                self.get_logger().info(f"summary written to {path}")
            except OSError as exc:
                self.get_logger().error(f"summary_path {path!r}: cannot write: {exc.strerror}")
        self.written = True

    def _status(self) -> tuple[int, str, dict[str, object]]:
        s = self.metrics.summary()
        level = WARN if (self.missing or self.rejected) else OK
        values: dict[str, object] = {
            "samples": self.metrics.count, "samples_expected": self.N + 1,
            "missing_samples": self.missing, "rejected_samples": self.rejected}
        if self.undecodable:
            values["undecodable_samples"] = self.undecodable
        for key in ("sprung_accel_rms", "sprung_accel_max", "sprung_displacement_rms_mm"):
            values[key] = s.get(key, math.nan)
        return level, "complete" if self.complete else "collecting", values

    def _check_end(self) -> None:
        """Realtime: give up on samples that do not come (the rig stopped, or never ran)."""
        now = time.monotonic_ns()
        reason = self.run_end.check(now)
        if reason is None:
            return
        self.get_logger().error(
            f"ending before the final sample: {self.run_end.describe(reason, now)}; "
            f"{self.metrics.count}/{self.N + 1} samples")
        self.finish(EXIT_ERROR)

    def run(self) -> int:
        raw = [topic for _, topic, _ in self.inputs]  # decoded by wire / wire_state
        return self.spin_hot_until_done(self.open_sample_inputs(self.inputs, raw=raw),
                                        service_period=0.05,
                                        between=self._check_end if self.run_end.enabled
                                        else None,
                                        batch_period=self.param("take_period"))

    def on_shutdown(self) -> None:
        if not self.written:
            self.write_summary()


def main(argv: list[str] | None = None) -> None:
    raise SystemExit(run_node(RmsMetricsNode, argv))


if __name__ == "__main__":
    main()
