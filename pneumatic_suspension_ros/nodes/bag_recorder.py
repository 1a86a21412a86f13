"""bag_recorder: record topics into a rosbag2 MCAP bag (like `ros2 bag record -s mcap`).

    ros2 run pneumatic_suspension_ros bag_recorder --ros-args -p output:=runs/case1_ipn
    ros2 run pneumatic_suspension_ros bag_recorder --ros-args \
        -p output:=runs/x -p topics:="['sprung_accel', 'valve_voltage']"

Messages are taken serialized (no deserialisation) and stamped with the
middleware's receive time (MCAP log_time); publish_time is the header stamp
for stamped types, else the receive time. The subscriptions are drained by
this node's own loop rather than by executor callbacks: at 5 kHz the
executor's per-message overhead costs several times the CPU of a direct
take (see docs/BAGS.md). Each drain writes, in receive-time order, every
message received before the drain began, so the file is in log-time order.
With `drain_after` (a loop's last message of a tick, valve_voltage) a drain
follows that message, so the recorder works in the loop's idle part of the
tick (bag/pacing.py says why).

A chunk reaches the file every `chunk_size` bytes or `flush_period` seconds,
whichever comes first: a SIGKILLed recorder loses at most that much
(`pneumatic-suspension bag-recover` repairs the rest). SIGINT and SIGTERM
finish the bag cleanly: summary, footer and metadata.yaml.
"""

from __future__ import annotations

import heapq
import itertools
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import SingleThreadedExecutor
from rclpy.subscription import Subscription

from ..bag.cdr import header_stamp_ns
from ..bag.errors import BagError
from ..bag.msgdef import starts_with_header
from ..bag.pacing import DrainPacer
from ..bag.writer import BagWriter
from ..model.params import ParameterError
from .bag_ros import adapted_qos, message_class, qos_from_rclpy
from .hot_loop import DrainedGroup, private_wait_set
from .params import NodeParam
from .process import STOP, run_node
from .suspension_node import ParamNode


@dataclass
class _Recorded:
    name: str
    msgtype: str
    msg_class: type
    subscription: Subscription
    has_header: bool
    count: int = 0
    last_seq: int | None = None
    lost: int = 0
    multi_writer: bool = False


class BagRecorder(ParamNode):
    """Subscribes (serialized) to the selected topics and writes them to one bag."""

    NAME = "bag_recorder"
    #: a second Ctrl-C must not abandon the bag: every signal finishes it
    SECOND_SIGINT_EXITS = False
    START_ERRORS = (BagError, OSError)
    NODE_PARAMS = (
        NodeParam("output", "", "bag directory to create; refused if it exists "
                  "(default rosbag2_<date>-<time> in the cwd)"),
        NodeParam("topics", (), "topics to record (relative names resolve in this node's "
                  "namespace); empty: every topic in the graph, discovered periodically"),
        NodeParam("exclude", (), "topics never recorded when recording all"),
        NodeParam("exclude_regex", "", "regular expression of topics never recorded"),
        NodeParam("include_hidden", False,
                  "also record hidden topics (a name part starting with '_')"),
        NodeParam("discovery_period", 0.25, "time between graph scans for new topics",
                  0.01, 60.0, "s"),
        NodeParam("queue_depth", 1000, "subscription KEEP_LAST depth (1000 holds a 1 kHz "
                  "topic through a 1 s stall)", 1, 1_000_000),
        NodeParam("chunk_size", 1024 * 1024, "MCAP chunk size: at most this much is lost "
                  "on SIGKILL", 4096, 1 << 30, "bytes"),
        NodeParam("flush_period", 1.0, "time after which a partial chunk is written anyway "
                  "(bounds loss on SIGKILL in time)", 0.01, 3600.0, "s"),
        NodeParam("compression", "none", "MCAP chunk compression",
                  choices=("none", "zstd", "lz4")),
        NodeParam("custom_data", (), "'key=value' pairs stored in metadata.yaml custom_data "
                  "(the report reads label, case, configuration)"),
        NodeParam("poll_period", 0.005, "time between drains of the subscriptions",
                  0.0005, 0.5, "s"),
        NodeParam("drain_after", "", "drain right after a message on this recorded topic "
                  "(a loop's last message of its tick), at most every poll_period (2 x "
                  "poll_period without one); empty: every poll_period"),
        NodeParam("diagnostics_period", 1.0, "time between /diagnostics messages",
                  0.05, 3600.0, "s"),
    )

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        p = self.node_values
        self.poll_period: float = p["poll_period"]
        self.queue_depth: int = p["queue_depth"]
        self.include_hidden: bool = p["include_hidden"]
        self.exclude = {self._resolve(t) for t in p["exclude"]}
        try:
            self.exclude_regex = re.compile(p["exclude_regex"]) if p["exclude_regex"] else None
        except re.error as exc:
            raise ParameterError(f"exclude_regex: {p['exclude_regex']!r} is not a regular "
                                 f"expression ({exc})") from None
        self.requested = [self._resolve(t) for t in p["topics"]]
        self.drain_after = self._resolve(p["drain_after"]) if p["drain_after"] else ""
        if self.drain_after and self.requested and self.drain_after not in self.requested:
            raise ParameterError(f"drain_after: {self.drain_after} is not among the recorded "
                                 f"topics {self.requested}")
        output = p["output"] or datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        custom = {}
        for item in p["custom_data"]:
            key, sep, value = item.partition("=")
            if not sep or not key.strip():
                raise ParameterError(f"custom_data: entry {item!r} is not key=value")
            custom[key.strip()] = value.strip()
        self.writer = BagWriter(Path(output).expanduser(), chunk_size=p["chunk_size"],
                                flush_period=p["flush_period"], compression=p["compression"],
                                custom_data=custom)
        self.writer.open()  # raises BagExistsError before anything is subscribed
        self._recorded: dict[str, _Recorded] = {}
        self._skipped: dict[str, str] = {}
        self._heap: list[tuple[int, int, _Recorded, bytes, int]] = []
        self._tiebreak = itertools.count()
        self._group = DrainedGroup()
        self.drains = 0             # drain() calls
        self.drains_on_trigger = 0  # of them right after a drain_after message
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(p["discovery_period"], self.discover)
        self.create_timer(p["diagnostics_period"], self.publish_diagnostics)
        self.get_logger().info(
            f"recording to {self.writer.path} "
            + (f"topics {self.requested}" if self.requested else "(all topics)"))
        self.discover()

    def _resolve(self, topic: str) -> str:
        return self.resolve_topic_name(topic)

    # -- discovery -----------------------------------------------------------------
    def _wanted(self, name: str) -> bool:
        if self.requested:
            return name in self.requested
        if name in self.exclude or (self.exclude_regex and self.exclude_regex.search(name)):
            return False
        hidden = any(part.startswith("_") for part in name.split("/") if part)
        return self.include_hidden or not hidden

    def discover(self) -> None:
        """Subscribe to selected topics that now have a publisher (and a single type)."""
        for name, types in self.get_topic_names_and_types():
            if name in self._recorded or name in self._skipped or not self._wanted(name):
                continue
            if len(types) != 1:
                self._skip(name, f"has several types {types}")
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue  # only subscribers so far: nothing to record, no QoS to match
            self._subscribe(name, types[0], publishers)

    def _skip(self, name: str, why: str) -> None:
        self._skipped[name] = why
        self.get_logger().warning(f"not recording {name}: {why}")

    def _subscribe(self, name: str, msgtype: str, publishers: Sequence[Any]) -> None:
        try:
            cls = message_class(msgtype)
        except (LookupError, ValueError) as exc:
            self._skip(name, str(exc))
            return
        offers = [qos_from_rclpy(info.qos_profile) for info in publishers]
        digest = ""
        for info in publishers:
            h = info.topic_type_hash
            if getattr(h, "version", 0) > 0:
                digest = str(h)
                break
        self.writer.add_topic(name, msgtype, offered_qos_profiles=offers,
                              type_description_hash=digest or None)
        sub = self.create_subscription(cls, name, _never_called,
                                       adapted_qos(offers, self.queue_depth), raw=True,
                                       callback_group=self._group)
        self._recorded[name] = _Recorded(name, msgtype, cls, sub, starts_with_header(msgtype))
        self.get_logger().info(f"subscribed to {name} [{msgtype}]")

    # -- recording -----------------------------------------------------------------
    def drain(self, *, final: bool = False) -> int:
        """Take every queued message; write those received before this drain began."""
        horizon = time.time_ns()
        heap = self._heap
        self.drains += 1
        for rec in self._recorded.values():
            self._take(rec)
        written = 0
        writer = self.writer
        while heap and (final or heap[0][0] < horizon):
            received, _, rec, data, seq = heapq.heappop(heap)
            stamp = header_stamp_ns(data) if rec.has_header else None
            writer.write(rec.name, data, received, received if stamp is None else stamp,
                         sequence=seq)
            rec.count += 1
            self._track_sequence(rec, seq)
            written += 1
        writer.maybe_flush()
        return written

    def _take(self, rec: _Recorded) -> None:
        """Queue every message `rec`'s subscription holds, by receive time."""
        heap, tiebreak = self._heap, self._tiebreak
        sub = rec.subscription
        with sub.handle:
            take = sub.handle.take_message
            while True:
                taken = take(rec.msg_class, True)
                if taken is None:
                    break
                data, info = taken
                received = info.get("received_timestamp") or time.time_ns()
                seq = info.get("publication_sequence_number") or 0
                heapq.heappush(heap, (received, next(tiebreak), rec, data, seq))

    @staticmethod
    def _track_sequence(rec: _Recorded, seq: int) -> None:
        """Estimate losses from gaps in the writer's sequence numbers (single writer only)."""
        if not seq or rec.multi_writer:
            return
        if rec.last_seq is not None:
            if seq > rec.last_seq + 1:
                rec.lost += seq - rec.last_seq - 1
            elif seq <= rec.last_seq:
                rec.multi_writer = True  # interleaved writers: gaps mean nothing
                rec.lost = 0
        rec.last_seq = seq

    def close_bag(self) -> None:
        """Write everything still queued, then the summary and metadata.yaml."""
        if self.writer.closed:
            return
        self.drain(final=True)
        meta = self.writer.close()
        self.get_logger().info(
            f"bag {self.writer.path} closed: {meta.message_count} messages, "
            f"{len(meta.topics)} topics, {self.writer.bytes_written} bytes")

    def run(self) -> int:
        """Drain every `poll_period` (or after `drain_after`'s messages) until a signal; the
        bag is finished however run() ends."""
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)
        pacer = DrainPacer(self.poll_period)
        trigger_wait = self._trigger_wait() if self.drain_after else None
        try:
            while not self.done and not STOP and rclpy.ok(context=self.context):
                if trigger_wait is None or (
                        trigger := self._recorded.get(self.drain_after)) is None:
                    executor.spin_once(timeout_sec=self.poll_period)
                    self.drain()
                    continue
                rest = pacer.rest()
                if rest > 0:
                    time.sleep(rest)
                self._take(trigger)  # what it holds now came before: wait for the next one
                if trigger_wait(trigger.subscription, pacer.period):
                    self.drains_on_trigger += 1
                self.drain()
                pacer.drained()
                if pacer.service_due():
                    executor.spin_once(timeout_sec=0.0)
            if STOP.signal_name:
                self.get_logger().info(f"{STOP.signal_name}: finishing the bag")
        finally:
            executor.remove_node(self)
            self.close_bag()
        return self.exit_code

    def _trigger_wait(self) -> Callable[[Subscription, float], bool] | None:
        """A wait for one subscription's next message (rclpy's own wait set, reused; True:
        it came), or None where this rclpy has no such API (then drains are periodic)."""
        try:
            ws = private_wait_set(self.context, 1)
        except (ImportError, AttributeError, TypeError) as exc:
            self.get_logger().info(f"drain_after {self.drain_after}: no private wait set "
                                   f"({type(exc).__name__}: {exc}); draining every "
                                   f"{self.poll_period:g} s")
            return None

        def wait(sub: Subscription, timeout: float) -> bool:
            with self.context.handle, sub.handle:
                ws.clear_entities()
                ws.add_subscription(sub.handle)
                ws.wait(int(timeout * 1e9))
                return bool(ws.get_ready_entities("subscription"))

        self.get_logger().info(f"draining right after each {self.drain_after} message, at "
                               f"most every {self.poll_period:g} s")
        return wait

    # -- diagnostics ---------------------------------------------------------------
    def status(self) -> DiagnosticStatus:
        w = self.writer
        lost = sum(r.lost for r in self._recorded.values())
        pending = [t for t in self.requested if t not in self._recorded]
        level = DiagnosticStatus.OK
        message = f"recording {len(self._recorded)} topics"
        if lost:
            level, message = DiagnosticStatus.WARN, f"{message}; {lost} messages lost (est.)"
        if pending:
            level = DiagnosticStatus.WARN
            message = f"{message}; waiting for {', '.join(pending)}"
        values = [
            KeyValue(key="output", value=str(w.path)),
            KeyValue(key="messages_written", value=str(w.message_count)),
            KeyValue(key="bytes_written", value=str(w.bytes_written)),
            KeyValue(key="chunks_flushed", value=str(w.chunks_flushed)),
            KeyValue(key="queued", value=str(len(self._heap))),
            KeyValue(key="lost_estimate", value=str(lost)),
            KeyValue(key="drains", value=str(self.drains)),
            KeyValue(key="drains_on_trigger", value=str(self.drains_on_trigger)),
        ]
        for name, rec in sorted(self._recorded.items()):
            values.append(KeyValue(key=f"count {name}", value=str(rec.count)))
            if rec.lost:
                values.append(KeyValue(key=f"lost {name}", value=str(rec.lost)))
        return DiagnosticStatus(level=level, name=f"{self.get_name()}: bag", message=message,
                                hardware_id=str(w.path), values=values)

    def publish_diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self.status()]
        self._diag_pub.publish(msg)


def _never_called(_msg: Any) -> None:  # pragma: no cover - DrainedGroup keeps executors away
    raise AssertionError("recorder subscriptions are drained, not spun")


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point `bag_recorder`: 0 after a clean finish, 1 on a bad parameter or output."""
    raise SystemExit(run_node(BagRecorder, argv))


if __name__ == "__main__":
    main()
