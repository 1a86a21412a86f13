"""One commander on the valve: which publisher of valve commands is obeyed.

Why: a second publisher on `valve_voltage` (a stray node, a replayed bag, a
second controller started by mistake) would otherwise drive the actuator
with the same authority as the controller, its commands interleaved with
the controller's by arrival. The actuator must take one publisher's
commands, refuse the others' and say so loudly.

The rule (docs/HIL.md):

- A sender is a publisher GID (bytes, as DDS identifies the writer of each
  message); its name ("namespace/node") comes from the ROS graph when the
  node can resolve it.
- With `commander_node` empty, the first publisher heard becomes the
  commander. With a name ("pi_controller", or fully qualified
  "/ns/pi_controller"), only a publisher of that node may become it; until
  one speaks, every command is refused.
- Commands from any other publisher are refused and counted per sender; the
  report is ERROR, naming the intruder, while refusals keep coming.
- When the commander's publisher has left the graph (its node stopped or
  restarted), the next publisher heard may take over: a restarted
  controller has a new GID.
- A command without a GID (an rclpy that cannot give it) is obeyed: there
  is nothing to tell senders apart by, and the report says so.

Plain Python: the node hands over GIDs, times and graph snapshots.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

#: an intruder counts as active in a report this long after its last refusal
ACTIVE_NS = 2_000_000_000
#: the graph must have had this long to list a new commander before its absence counts
GRACE_NS = 1_000_000_000
#: an intruder's first log line waits this long for the graph to name it (else: its GID)
NAME_WAIT_NS = 1_000_000_000

NameOf = Callable[[bytes], "str | None"]


def gid_hex(gid: bytes) -> str:
    """A GID as `ros2 topic info -v` prints it (dot-separated hex bytes)."""
    return ".".join(f"{b:02x}" for b in gid)


def name_matches(name: str | None, wanted: str) -> bool:
    """`name` ("/ns/node") is the node `wanted` (a bare name matches in any namespace)."""
    if name is None:
        return False
    if wanted.startswith("/"):
        return name == wanted
    return name.rsplit("/", 1)[-1] == wanted


@dataclass
class Sender:
    """One publisher heard on the command topic."""

    gid: bytes
    name: str | None = None
    commands: int = 0       # obeyed (the commander) or refused (an intruder)
    first_ns: int = 0
    last_ns: int = 0
    reported: int = 0       # commands counted in the last report

    def label(self) -> str:
        """The name when the graph resolved it, else the GID in hex."""
        return self.name if self.name else f"GID {gid_hex(self.gid)}"


class CommanderRule:
    """Decides, per command, whether its publisher is the one commander."""

    def __init__(self, commander_node: str = "", name_of: NameOf | None = None) -> None:
        if commander_node and (commander_node.endswith("/") or " " in commander_node):
            raise ValueError(f"commander_node: {commander_node!r} is not a node name")
        self.commander_node = commander_node
        self.name_of: NameOf = name_of if name_of is not None else (lambda _gid: None)
        self.commander: Sender | None = None
        self.claimed_ns = 0
        self.intruders: dict[bytes, Sender] = {}
        self.refused = 0
        self.without_gid = 0
        self.handovers = 0
        self._new: list[Sender] = []  # intruders heard for the first time, not yet logged

    def offer(self, gid: bytes | None, now_ns: int) -> bool:
        """Obey this command? (False: refused and counted.)"""
        c = self.commander
        if c is not None and gid == c.gid:  # the hot path: the commander again
            c.commands += 1
            c.last_ns = now_ns
            return True
        if gid is None:
            self.without_gid += 1
            return True
        if c is None and self._may_command(gid):
            self.commander = Sender(gid, self._resolve(gid), 1, now_ns, now_ns)
            self.claimed_ns = now_ns
            self.intruders.pop(gid, None)
            return True
        self._refuse(gid, now_ns)
        return False

    def _may_command(self, gid: bytes) -> bool:
        if not self.commander_node:
            return True
        return name_matches(self._resolve(gid), self.commander_node)

    def _resolve(self, gid: bytes) -> str | None:
        known = self.intruders.get(gid)
        if known is not None and known.name:
            return known.name
        return self.name_of(gid)

    def _refuse(self, gid: bytes, now_ns: int) -> None:
        self.refused += 1
        s = self.intruders.get(gid)
        if s is None:
            s = self.intruders[gid] = Sender(gid, self.name_of(gid), 0, now_ns)
            self._new.append(s)
        elif s.name is None:
            s.name = self.name_of(gid)
        s.commands += 1
        s.last_ns = now_ns

    def graph(self, names: Mapping[bytes, str], now_ns: int) -> bool:
        """A snapshot of the topic's publishers (GID -> name): names the senders; True
        when the commander has left it and its place is free again."""
        for s in self.intruders.values():
            if s.gid in names:
                s.name = names[s.gid]
        c = self.commander
        if c is None:
            return False
        if c.gid in names:
            c.name = names[c.gid]
            return False
        if now_ns - self.claimed_ns < GRACE_NS:
            return False  # the graph may not list it yet
        self.commander = None
        self.handovers += 1
        return True

    def newly_heard(self, now_ns: int) -> list[Sender]:
        """Intruders heard for the first time, for one log line each: once the graph
        names them, or NAME_WAIT_NS after they were first heard (then by GID)."""
        due = [s for s in self._new if s.name or now_ns - s.first_ns >= NAME_WAIT_NS]
        if due:
            self._new = [s for s in self._new if s not in due]
        return due

    def active_intruders(self, now_ns: int) -> list[Sender]:
        """Intruders refused since the last report or within the last ACTIVE_NS, most
        refused first."""
        active = [s for s in self.intruders.values()
                  if s.commands > s.reported or now_ns - s.last_ns <= ACTIVE_NS]
        return sorted(active, key=lambda s: -s.commands)

    def report(self, now_ns: int) -> tuple[bool, str | None]:
        """(error, text): error while intruders' commands are being refused (new ones
        since the last report, or one within ACTIVE_NS); text names them."""
        active = self.active_intruders(now_ns)
        for s in self.intruders.values():
            s.reported = s.commands
        if not active:
            return False, None
        who = ", ".join(f"{s.label()} ({s.commands} refused)" for s in active)
        mine = self.commander.label() if self.commander else "none yet"
        return True, (f"a second publisher on the valve: refused {who}; "
                      f"commander {mine}")

    def values(self) -> dict[str, object]:
        """The /diagnostics values."""
        c = self.commander
        out: dict[str, object] = {
            "commander": c.label() if c else "",
            "commander_commands": c.commands if c else 0,
            "commander_refused": self.refused,
            "commander_intruders": len(self.intruders),
            "commander_handovers": self.handovers,
        }
        if self.intruders:
            top = max(self.intruders.values(), key=lambda s: s.commands)
            out["commander_intruder"] = top.label()
        if self.without_gid:
            out["commands_without_gid"] = self.without_gid
        return out


#: the topics that command an actuator, by their last name component (the
#: controller's output, and the rig's input it is remapped to): a player or
#: a stray node must not drive them beside a controller (bag_player refuses)
COMMAND_TOPICS = frozenset({"valve_voltage", "valve_cmd"})


def is_command_topic(topic: str) -> bool:
    """`topic` ("/ns/valve_voltage", "valve_voltage") commands an actuator."""
    return topic.rstrip("/").rsplit("/", 1)[-1] in COMMAND_TOPICS
