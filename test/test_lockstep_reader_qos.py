"""A lockstep reader's history holds the whole run (nodes/suspension_node.lockstep_reader_qos).

Why: in lockstep the plant is paced only by the answers it waits for; a reader
it does not wait an answer from (rms_metrics, a recorder) that is starved
under load and takes nothing while more than its KEEP_LAST depth is sent
loses the oldest samples, though the writer saw them acknowledged: with depth
1000, sample 0 of a 1 s run ("rms_metrics: samples 0..0 never arrived",
~4 of 15 lockstep runs under load).
"""

from __future__ import annotations

import pytest
from rclpy.duration import Duration

from hil_support import probe_fixture  # noqa: F401
from pneumatic_suspension_ros.nodes.qos import QOS_SAMPLES
from pneumatic_suspension_ros.nodes.suspension_node import lockstep_reader_qos

from sensor_msgs.msg import Imu  # noqa: E402

N_STEPS = 1000  # a 1 s run at 1 kHz: 1001 samples


def _starved_reader_gets(probe, qos, topic: str) -> list[int]:
    """Indices a reader with `qos` holds when all samples were sent before it took any."""
    box = probe.subscribe(Imu, topic, qos)
    pub = probe.publisher(Imu, topic)
    probe.wait_for_subscribers(pub)
    probe.spin_until(lambda: probe.node.count_publishers(topic) >= 1, 20.0, "the writer")
    msg = Imu()
    for k in range(N_STEPS + 1):  # no spin in between: the reader takes nothing
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
        pub.publish(msg)
    assert pub.wait_for_all_acked(Duration(seconds=10.0))  # acknowledged, even when dropped
    probe.spin(1.0)
    return [r.msg.header.stamp.sec * 1000 + r.msg.header.stamp.nanosec // 1_000_000
            for r in box]


def test_a_starved_lockstep_reader_keeps_every_sample_of_the_run(probe):
    got = _starved_reader_gets(probe, lockstep_reader_qos(N_STEPS), "starved_lockstep")
    assert got == list(range(N_STEPS + 1))


def test_the_realtime_depth_alone_loses_sample_0_of_a_1_s_run(probe):
    """The failure the lockstep depth prevents (QOS_SAMPLES: KEEP_LAST 1000)."""
    got = _starved_reader_gets(probe, QOS_SAMPLES, "starved_realtime")
    assert got == list(range(1, N_STEPS + 1))


def test_the_lockstep_depth_never_drops_below_the_realtime_one():
    assert lockstep_reader_qos(10).depth == QOS_SAMPLES.depth
    assert lockstep_reader_qos(60_000).depth == 60_001
    q = lockstep_reader_qos(5000)
    assert (q.reliability, q.durability, q.history) == (
        QOS_SAMPLES.reliability, QOS_SAMPLES.durability, QOS_SAMPLES.history)
    with pytest.raises(ValueError, match="-1"):
        lockstep_reader_qos(-1)


class _Lockstep:
    """The parts of a SuspensionNode that open_sample_inputs reads, recording the order."""

    def __init__(self, mode: str, publishers_appear: bool) -> None:
        self.run_params = type("Run", (), {"mode": mode})()
        self.n_steps = N_STEPS
        self.calls: list[str] = []
        self._appear = publishers_appear

    def resolve_topic_name(self, topic: str) -> str:
        return "/" + topic

    def _wait_for_publishers(self, topics, timeout) -> bool:
        self.calls.append("wait " + ",".join(topics))
        return self._appear

    def create_subscription(self, msg_type, topic, callback, qos, raw=False) -> str:
        self.calls.append("subscribe " + topic)
        return topic


def _open(node: _Lockstep) -> list | None:
    from pneumatic_suspension_ros.nodes.suspension_node import SuspensionNode

    inputs = [(Imu, "sprung_accel", None), (Imu, "actuator_state", None)]
    return SuspensionNode.open_sample_inputs(node, inputs)  # type: ignore[arg-type]


def test_a_lockstep_input_is_subscribed_only_after_its_publisher_was_seen() -> None:
    """The order itself, without DDS: a node that subscribed first and waited after
    would pass any process test whose probe had not yet discovered its reader."""
    node = _Lockstep("lockstep", publishers_appear=True)
    assert _open(node) == ["sprung_accel", "actuator_state"]
    assert node.calls == ["wait /sprung_accel,/actuator_state",
                          "subscribe sprung_accel", "subscribe actuator_state"]


def test_a_lockstep_input_whose_publisher_never_came_is_not_subscribed() -> None:
    node = _Lockstep("lockstep", publishers_appear=False)
    assert _open(node) is None
    assert node.calls == ["wait /sprung_accel,/actuator_state"]


def test_a_realtime_input_is_subscribed_at_once() -> None:
    node = _Lockstep("realtime", publishers_appear=False)
    assert _open(node) == ["sprung_accel", "actuator_state"]
    assert node.calls == ["subscribe sprung_accel", "subscribe actuator_state"]
