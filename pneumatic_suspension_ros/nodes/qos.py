"""QoS profiles of the suite's topics (docs/ARCHITECTURE.md, "Topics").

Why one place: a reader and its writer must agree on reliability and
durability or they never match, so every node and test takes these.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: the 1 kHz sample topics: every sample matters in lockstep; 1000 holds a 1 s stall
QOS_SAMPLES = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    durability=DurabilityPolicy.VOLATILE,
)
#: /clock: only the newest time matters; RELIABLE so the road never misses a tick
QOS_CLOCK = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    durability=DurabilityPolicy.VOLATILE,
)
#: slow status topics (/diagnostics, suspension_metrics)
QOS_STATUS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    durability=DurabilityPolicy.VOLATILE,
)

__all__ = ["QOS_CLOCK", "QOS_SAMPLES", "QOS_STATUS"]
