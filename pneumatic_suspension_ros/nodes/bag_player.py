"""bag_player: replay a rosbag2 MCAP bag with its recorded timing (like `ros2 bag play`).

    ros2 run pneumatic_suspension_ros bag_player runs/case1_ipn
    ros2 run pneumatic_suspension_ros bag_player --ros-args -p bag:=runs/case1_ipn \
        -p rate:=2.0 -p clock:=true -p "topics:=['/sprung_accel']" \
        -p "remap:=['/sprung_accel:=/replayed/sprung_accel']"

Plays bags of our bag_recorder and of `ros2 bag record -s mcap`. Messages go
out in log-time (receive-time) order, spaced by their log-time differences
divided by `rate`, as the recorded CDR bytes (Publisher.publish(bytes), no
deserialisation). Each topic is offered with its recorded reliability and
durability and KEEP_LAST `queue_depth`. With `clock` the node publishes
/clock (bag time) at `clock_frequency`, as `ros2 bag play --clock` does, so
nodes with use_sim_time follow the replay. The process exits with status 0
once the bag (or, with `loop`, a stop signal) ends.

Command topics (loop.commander.COMMAND_TOPICS: valve_voltage, valve_cmd) are
not played while another node publishes them (a controller driving the
valve): the player checks the graph before it plays (up to
`command_check_time`, discovery) and again while it plays, and exits 1 with an
error naming the topic and the publisher, unless `allow_command_topics`.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from ..bag.errors import BagError
from ..bag.reader import BagReader
from ..loop.commander import gid_hex, is_command_topic
from ..model.params import ParameterError
from .bag_ros import message_class, offer_qos
from .dds_transport import use_heartbeat_profile
from .params import NodeParam
from .process import EXIT_ERROR, EXIT_OK, STOP, StopFlag, run_node
from .publisher_gid import RMW_GID_STORAGE_SIZE, UNKNOWN_NODE
from .suspension_node import ParamNode


def parse_remaps(rules: Sequence[str]) -> dict[str, str]:
    """["old:=new", ...] -> {"/old": "new"}; the old side is matched as recorded (absolute)."""
    out: dict[str, str] = {}
    for rule in rules:
        old, sep, new = rule.partition(":=")
        if not sep or not old.strip() or not new.strip():
            raise ParameterError(f"remap: rule {rule!r} is not of the form old:=new")
        old = old.strip()
        out[old if old.startswith("/") else "/" + old] = new.strip()
    return out


#: while playing a command topic, how often the graph is asked for another publisher
COMMAND_RECHECK_S = 0.5


class BagPlayer(ParamNode):
    """Publishes one bag's messages on their topics with their recorded spacing."""

    NAME = "bag_player"
    #: a second Ctrl-C must not cut the tail off a reliable reader: every signal stops cleanly
    SECOND_SIGINT_EXITS = False
    START_ERRORS = (BagError,)
    NODE_PARAMS = (
        NodeParam("bag", "", "bag directory (or .mcap file) to play (or the first argument)"),
        NodeParam("rate", 1.0, "playback speed factor (2.0: twice as fast)", 1e-3, 1e4),
        NodeParam("topics", (), "recorded topics to play; empty: all"),
        NodeParam("remap", (), "'old:=new' rules applied to recorded topic names"),
        NodeParam("start_offset", 0.0, "time into the bag to start from", 0.0, 1e9, "s"),
        NodeParam("loop", False, "replay again from the start until stopped"),
        NodeParam("clock", False, "publish /clock with the bag time (use_sim_time followers)"),
        NodeParam("clock_frequency", 40.0, "/clock publish rate (ros2 bag play --clock "
                  "default: 40)", 0.1, 1e4, "Hz"),
        NodeParam("delay", 0.0, "time to wait before playing (discovery)", 0.0, 3600.0, "s"),
        NodeParam("wait_for_subscribers", 0, "before playing, wait until every topic has "
                  "this many subscribers", 0, 1000),
        NodeParam("wait_timeout", 10.0, "give up waiting for subscribers after this long "
                  "and play anyway", 0.0, 3600.0, "s"),
        NodeParam("queue_depth", 1000, "publisher KEEP_LAST depth", 1, 1_000_000),
        NodeParam("allow_command_topics", False,
                  "play command topics (valve_voltage, valve_cmd) even while another node "
                  "publishes them (a controller): two commanders on an actuator"),
        NodeParam("command_check_time", 2.0, "before playing a command topic, look this "
                  "long for another publisher of it (discovery)", 0.0, 60.0, "s"),
    )

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", nargs="?", default=None,
                            help="bag directory or .mcap file (else -p bag:=...)")

    def __init__(self, bag: str | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        p = self.node_values
        path = bag or p["bag"]
        if not path:
            raise ParameterError("bag: no bag given: pass it as the first argument or "
                                 "-p bag:=<dir>")
        self.reader = BagReader(path)
        self.rate: float = p["rate"]
        self.loop: bool = p["loop"]
        self.delay: float = p["delay"]
        self.clock_period = 1.0 / p["clock_frequency"] if p["clock"] else None
        self.wait_for_subscribers: int = p["wait_for_subscribers"]
        self.wait_timeout: float = p["wait_timeout"]
        remaps = parse_remaps(p["remap"])
        wanted = {t if t.startswith("/") else "/" + t for t in p["topics"]}
        unknown = sorted(wanted - set(self.reader.topics))
        if unknown:
            self.get_logger().warning(f"not in the bag, ignored: {', '.join(unknown)}")
        self.topics = [name for name in self.reader.topics if not wanted or name in wanted]
        self.start_ns = self.reader.start_ns + int(round(p["start_offset"] * 1e9))
        self.publishers_by_topic: dict[str, Publisher] = {}
        self.allow_commands: bool = p["allow_command_topics"]
        self.command_check_s: float = p["command_check_time"]
        self.command_topics: dict[str, str] = {}  # recorded name -> published name
        for name in self.topics:
            meta = self.reader.topics[name]
            try:
                cls = message_class(meta.type)
            except (LookupError, ValueError) as exc:
                self.get_logger().warning(f"skipping {name}: {exc}")
                continue
            out_name = remaps.get(name, name)
            if is_command_topic(out_name):
                self.command_topics[name] = self.resolve_topic_name(out_name)
            self.publishers_by_topic[name] = self.create_publisher(
                cls, out_name, offer_qos(meta.offered_qos_profiles, p["queue_depth"]))
        self.clock_pub = None
        if self.clock_period is not None:
            # reliable depth 1: matches both best-effort (rclpy TimeSource) and reliable readers
            self.clock_pub = self.create_publisher(
                Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self.played = 0
        self.refused: str | None = None
        #: the pacing's clock (s), injected by tests
        self.clock: Callable[[], float] = time.monotonic
        self.get_logger().info(
            f"playing {self.reader.path}: {len(self.publishers_by_topic)} topics, "
            f"rate {self.rate:g}" + (f", /clock at {p['clock_frequency']:g} Hz"
                                    if self.clock_pub else "")
            + (f"; writers' heartbeat every 50 ms ({_HEARTBEAT_PROFILE})"
               if _HEARTBEAT_PROFILE else ""))

    # -- command topics ------------------------------------------------------------
    def command_conflict(self, name_unknown: bool = True) -> str | None:
        """The error when another node publishes a command topic this bag would play
        (with `name_unknown` False: None while that node's name is not known yet)."""
        if self.allow_commands:
            return None
        me = f"{self.get_namespace().rstrip('/')}/{self.get_name()}"
        for recorded, topic in self.command_topics.items():
            others = [f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                      if i.node_name != UNKNOWN_NODE else f"a node not named yet (GID "
                      f"{gid_hex(bytes(i.endpoint_gid)[:RMW_GID_STORAGE_SIZE])})"
                      for i in self.get_publishers_info_by_topic(topic)]
            if me in others:
                others.remove(me)  # our own publisher (once: another bag_player counts)
            if others and not name_unknown and any("not named yet" in o for o in others):
                return None  # discovery will name it: ask again
            if others:
                return (f"refusing to play {recorded} on {topic}: {', '.join(sorted(others))} "
                        f"publish{'es' if len(others) == 1 else ''} it (a controller "
                        "commanding the actuator); a second commander would drive it too. "
                        "Stop it, leave the topic out (-p topics:=[...]) or remap it, or pass "
                        "-p allow_command_topics:=true")
        return None

    def _check_commands(self, executor: SingleThreadedExecutor, stop: StopFlag) -> str | None:
        """Look for another publisher of a command topic for up to command_check_time."""
        if not self.command_topics or self.allow_commands:
            return None
        end = time.monotonic() + self.command_check_s
        while not stop:
            last = time.monotonic() >= end
            conflict = self.command_conflict(name_unknown=last)
            if conflict is not None or last:
                return conflict
            executor.spin_once(timeout_sec=0.05)
        return None

    # -- playback ------------------------------------------------------------------
    def run(self) -> int:
        """Play (until a signal when looping); 1 when a command topic had another publisher."""
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)
        t0 = time.monotonic()
        try:
            played = self.play(executor, STOP)
        finally:
            executor.remove_node(self)
        if self.refused is not None:
            self.get_logger().error(self.refused
                                    + (f" (stopped after {played} messages)" if played else ""))
            return EXIT_ERROR
        self.get_logger().info(f"played {played} messages in {time.monotonic() - t0:.2f} s"
                               + (f" (stopped by {STOP.signal_name})" if STOP else ""))
        return EXIT_OK

    def _wait(self, executor: SingleThreadedExecutor, stop: StopFlag, seconds: float) -> None:
        end = time.monotonic() + seconds
        while not stop and (left := end - time.monotonic()) > 0:
            executor.spin_once(timeout_sec=min(left, 0.05))

    def _wait_for_subscribers(self, executor: SingleThreadedExecutor, stop: StopFlag) -> None:
        if self.wait_for_subscribers <= 0:
            return
        end = time.monotonic() + self.wait_timeout
        while not stop and time.monotonic() < end:
            if all(pub.get_subscription_count() >= self.wait_for_subscribers
                   for pub in self.publishers_by_topic.values()):
                return
            executor.spin_once(timeout_sec=0.02)
        missing = [t for t, pub in self.publishers_by_topic.items()
                   if pub.get_subscription_count() < self.wait_for_subscribers]
        if missing:
            self.get_logger().warning(f"playing without enough subscribers on {missing}")

    def _publish_clock(self, bag_ns: int) -> None:
        assert self.clock_pub is not None
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(max(bag_ns, 0), 1_000_000_000)
        self.clock_pub.publish(msg)

    def play(self, executor: SingleThreadedExecutor, stop: StopFlag) -> int:
        """Play once (or until stopped when looping); returns the messages published.

        Sets `refused` (and plays nothing more) when a command topic has
        another publisher."""
        self.refused = self._check_commands(executor, stop)
        if self.refused is not None:
            return self.played
        self._wait_for_subscribers(executor, stop)
        self._wait(executor, stop, self.delay)
        while not stop and self.refused is None:
            self._play_once(executor, stop)
            if not self.loop:
                break
        for pub in self.publishers_by_topic.values():
            # reliable readers get the tail of the bag before the publisher goes away
            pub.wait_for_all_acked(Duration(seconds=2.0))
        return self.played

    def _play_once(self, executor: SingleThreadedExecutor, stop: StopFlag) -> None:
        scale = 1.0 / self.rate
        bag_start = self.start_ns
        wall_start = self.clock()
        next_clock = wall_start
        pubs = self.publishers_by_topic
        check_commands = bool(self.command_topics) and not self.allow_commands
        next_check = wall_start + COMMAND_RECHECK_S

        def bag_now(now: float) -> int:
            return bag_start + int((now - wall_start) * self.rate * 1e9)

        if self.clock_pub is not None:
            self._publish_clock(bag_start)
            next_clock += self.clock_period
        for msg in self.reader.messages(topics=list(pubs), start_ns=bag_start):
            due = wall_start + (msg.log_time - bag_start) * 1e-9 * scale
            while True:
                now = self.clock()
                if self.clock_pub is not None and now >= next_clock:
                    self._publish_clock(bag_now(now))
                    next_clock = max(next_clock + self.clock_period, now)
                if now >= due or stop:
                    break
                wake = due if self.clock_pub is None else min(due, next_clock)
                executor.spin_once(timeout_sec=max(0.0, min(wake - now, 0.05)))
            if stop:
                return
            if check_commands and now >= next_check:  # a controller started meanwhile?
                next_check = now + COMMAND_RECHECK_S
                self.refused = self.command_conflict()
                if self.refused is not None:
                    return
            pubs[msg.topic].publish(msg.data)
            self.played += 1
        if self.clock_pub is not None:
            self._publish_clock(bag_now(self.clock()))


#: the Fast DDS profile main() loaded (dds_transport.use_heartbeat_profile), logged
_HEARTBEAT_PROFILE: str | None = None


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point `bag_player [BAG] [--ros-args ...]`: 0 when the bag was played out."""
    global _HEARTBEAT_PROFILE
    # a sample a reader dropped while discovery matched it one way only is sent again at
    # the writer's next heartbeat, and the final ack wait (2 s) needs one too: Fast DDS's
    # default period, 3 s, left a replayed plant stalled at sample 261 once
    _HEARTBEAT_PROFILE = use_heartbeat_profile()  # before rclpy.init
    raise SystemExit(run_node(BagPlayer, argv))


if __name__ == "__main__":
    main()
