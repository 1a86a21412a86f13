"""QoS profiles as rosbag2 stores them (metadata v9 / MCAP channel metadata).

rosbag2 >= 0.26 (Jazzy) writes policies as lower-case names ("reliable",
"keep_last", ...) and durations as {sec, nsec}; older bags (metadata <= 8) used
the rmw enum integers. We read both and write the Jazzy form, so `ros2 bag
play` on a Jazzy machine restores the recorded reliability and durability.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import yaml

#: RMW_DURATION_INFINITE (INT64_MAX ns) split the way rmw_time_t stores it
INFINITE: tuple[int, int] = (9223372036, 854775807)

# rmw enum values, for reading metadata <= v8 and rclpy's integer policies
HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
               4: "best_available"}
DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
              4: "best_available"}
LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
              5: "best_available"}


def _policy(value: Any, table: Mapping[int, str]) -> str:
    if isinstance(value, bool):
        raise TypeError(f"not a QoS policy: {value!r}")
    if isinstance(value, int):
        return table.get(value, "unknown")
    text = str(value).strip().lower()
    return text if text in table.values() else "unknown"


def _duration(value: Any) -> tuple[int, int]:
    if isinstance(value, Mapping):
        return int(value.get("sec", 0)), int(value.get("nsec", 0))
    if isinstance(value, Sequence) and len(value) == 2:
        return int(value[0]), int(value[1])
    return INFINITE


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile; the field order is rosbag2's YAML order."""

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline: tuple[int, int] = INFINITE
    lifespan: tuple[int, int] = INFINITE
    liveliness: str = "automatic"
    liveliness_lease_duration: tuple[int, int] = INFINITE
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The v9 mapping, exactly the keys and order rosbag2 writes."""
        return {
            "history": self.history,
            "depth": int(self.depth),
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": {"sec": self.deadline[0], "nsec": self.deadline[1]},
            "lifespan": {"sec": self.lifespan[0], "nsec": self.lifespan[1]},
            "liveliness": self.liveliness,
            "liveliness_lease_duration": {"sec": self.liveliness_lease_duration[0],
                                          "nsec": self.liveliness_lease_duration[1]},
            "avoid_ros_namespace_conventions": bool(self.avoid_ros_namespace_conventions),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> QosProfile:
        """Accepts v9 names and v4-v8 integers."""
        return cls(
            history=_policy(d.get("history", 3), HISTORY),
            depth=int(d.get("depth", 0)),
            reliability=_policy(d.get("reliability", 3), RELIABILITY),
            durability=_policy(d.get("durability", 3), DURABILITY),
            deadline=_duration(d.get("deadline")),
            lifespan=_duration(d.get("lifespan")),
            liveliness=_policy(d.get("liveliness", 4), LIVELINESS),
            liveliness_lease_duration=_duration(d.get("liveliness_lease_duration")),
            avoid_ros_namespace_conventions=bool(d.get("avoid_ros_namespace_conventions",
                                                       False)),
        )


def qos_to_list(profiles: Sequence[QosProfile]) -> list[dict[str, Any]]:
    return [p.to_dict() for p in profiles]


def dump_qos_string(profiles: Sequence[QosProfile]) -> str:
    """The string rosbag2's MCAP plugin puts in channel metadata (YAML::Dump form)."""
    if not profiles:
        return "[]"
    return yaml.safe_dump(qos_to_list(profiles), sort_keys=False,
                          default_flow_style=False).rstrip("\n")


def parse_qos(value: str | Sequence[Mapping[str, Any]] | None) -> list[QosProfile]:
    """Parse metadata.yaml (v9 list or <= v8 YAML string) or MCAP channel metadata."""
    if value is None or value == "":
        return []
    if isinstance(value, str):
        loaded = yaml.safe_load(value)
        if loaded is None:
            return []
        if not isinstance(loaded, list):
            raise TypeError(f"offered_qos_profiles is not a list: {value!r}")
        value = loaded
    return [QosProfile.from_dict(item) for item in value]
