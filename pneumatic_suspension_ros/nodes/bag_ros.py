"""rclpy glue shared by bag_recorder and bag_player (the bag/ core has no rclpy).

Why these exist: the PyPI wheels have no rosidl_runtime_py, so message classes
come from importlib; and QoS has to be converted between rclpy and rosbag2's
stored form. (Their parameters are NodeParams of the one schema, nodes/params.py;
their start-up and signals are process.run_node's.)
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from ..bag.qos import DURABILITY, HISTORY, INFINITE, LIVELINESS, RELIABILITY, QosProfile

_INFINITE_NS = INFINITE[0] * 1_000_000_000 + INFINITE[1]


def message_class(typename: str) -> type:
    """The Python class of a ROS 2 type name ("sensor_msgs/msg/Imu")."""
    try:
        from rosidl_runtime_py.utilities import get_message  # type: ignore[import-not-found]
    except ImportError:
        get_message = None
    if get_message is not None:
        return get_message(typename)
    parts = typename.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or parts[1] != "msg":
        raise ValueError(f"not a message type name: {typename!r}")
    try:
        module = importlib.import_module(f"{parts[0]}.msg")
        return getattr(module, parts[2])
    except (ImportError, AttributeError) as exc:
        raise LookupError(f"message type {typename} is not installed ({exc})") from None


def _ns(duration: Duration) -> tuple[int, int]:
    ns = int(duration.nanoseconds)
    if ns >= _INFINITE_NS:
        return INFINITE
    return ns // 1_000_000_000, ns % 1_000_000_000


def qos_from_rclpy(profile: QoSProfile) -> QosProfile:
    """An endpoint's QoS as rosbag2 stores it (history/depth as discovered: often unknown/0)."""
    return QosProfile(
        history=HISTORY.get(int(profile.history), "unknown"),
        depth=int(profile.depth),
        reliability=RELIABILITY.get(int(profile.reliability), "unknown"),
        durability=DURABILITY.get(int(profile.durability), "unknown"),
        deadline=_ns(profile.deadline),
        lifespan=_ns(profile.lifespan),
        liveliness=LIVELINESS.get(int(profile.liveliness), "unknown"),
        liveliness_lease_duration=_ns(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def _duration(t: tuple[int, int]) -> Duration:
    if tuple(t) == INFINITE:
        return Duration(nanoseconds=_INFINITE_NS)
    return Duration(seconds=t[0], nanoseconds=t[1])


def adapted_qos(offers: Sequence[QosProfile], depth: int) -> QoSProfile:
    """The profile that talks to every offer (rosbag2's adapt_request_to_offers).

    RELIABLE only if every offer is reliable, TRANSIENT_LOCAL only if every offer
    is; history is ours: KEEP_LAST `depth` (1000 keeps a 1 kHz topic whole
    through a one-second stall).
    """
    reliable = bool(offers) and all(o.reliability == "reliable" for o in offers)
    latched = bool(offers) and all(o.durability == "transient_local" for o in offers)
    if not offers:
        reliable = True
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def offer_qos(recorded: Sequence[QosProfile], depth: int) -> QoSProfile:
    """What a player offers for a recorded topic (rosbag2's adapt_offer_to_recorded_offers).

    Recorded reliability, durability, deadline, liveliness when all recorded
    offers agree on them; history is KEEP_LAST `depth`; the default
    (reliable, volatile) otherwise.
    """
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
    if not recorded:
        return profile
    first = recorded[0]
    same = all((o.reliability, o.durability, o.deadline, o.liveliness,
                o.liveliness_lease_duration) ==
               (first.reliability, first.durability, first.deadline, first.liveliness,
                first.liveliness_lease_duration) for o in recorded)
    if not same:
        return profile
    rel = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
    dur = {"volatile": DurabilityPolicy.VOLATILE,
           "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}
    live = {"automatic": LivelinessPolicy.AUTOMATIC,
            "manual_by_topic": LivelinessPolicy.MANUAL_BY_TOPIC}
    profile.reliability = rel.get(first.reliability, ReliabilityPolicy.RELIABLE)
    profile.durability = dur.get(first.durability, DurabilityPolicy.VOLATILE)
    if first.liveliness in live:
        profile.liveliness = live[first.liveliness]
        profile.liveliness_lease_duration = _duration(first.liveliness_lease_duration)
    profile.deadline = _duration(first.deadline)
    return profile


__all__ = ["adapted_qos", "message_class", "offer_qos", "qos_from_rclpy"]
