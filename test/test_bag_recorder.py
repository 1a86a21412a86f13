"""bag_recorder against a live 1 kHz publisher: every message, in order, finalized on signals.

Each test runs the installed executable (install_exe) in its own process group on
its own ROS_DOMAIN_ID (the spawn and ros_env fixtures of conftest.py).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from pneumatic_suspension_ros.bag import BagReader
from pneumatic_suspension_ros.bag.recover import recover_bag

HERE = Path(__file__).resolve().parent
PUBLISHER = HERE / "bag_helper_publisher.py"
TS = get_typestore(Stores.ROS2_JAZZY)
SUITE = ("/sprung_accel", "/road_height", "/suspension_state")


def value_of(topic: str, msg) -> float:
    if topic == "/sprung_accel":
        return msg.linear_acceleration.z
    if topic == "/road_height":
        return msg.point.z
    assert list(msg.name) == ["k", "twice_k"] and msg.position[1] == 2 * msg.position[0]
    return msg.position[0]


def start_recorder(spawn, install_exe, bag: Path, *params: str):
    cmd = [install_exe("bag_recorder"), "--ros-args", "-p", f"output:={bag}", *params]
    rec = spawn(cmd, name="recorder")
    spawn.wait_for_output(rec, "recording to", timeout=30)
    return rec


def run_publisher(spawn, duration: float, progress: Path | None = None, wait: bool = True):
    cmd = [sys.executable, PUBLISHER, "--duration", str(duration)]
    if progress is not None:
        cmd += ["--progress", str(progress)]
    pub = spawn(cmd, name="publisher")
    if not wait:
        return pub
    assert pub.wait(timeout=60) == 0, spawn.output(pub)
    return json.loads(spawn.output(pub).strip().splitlines()[-1])["published"]


def check_bag(bag: Path, published: dict[str, int]) -> None:
    """Counts, order, values and stamps, through both rosbags and the mcap library."""
    meta = BagReader(bag).metadata
    for topic, n in published.items():
        assert meta.topic_message_counts[topic] == n, topic
    files = list(bag.glob("*.mcap"))
    assert len(files) == 1
    with files[0].open("rb") as f:
        reader = make_reader(f)
        stats = reader.get_summary().statistics
        assert stats.message_count == meta.message_count
        per_topic: dict[str, list] = {}
        for schema, channel, msg in reader.iter_messages(topics=list(published)):
            per_topic.setdefault(channel.topic, []).append(
                (msg.log_time, msg.publish_time, TS.deserialize_cdr(msg.data, schema.name)))
    with AnyReader([bag], default_typestore=TS) as ar:
        conns = [c for c in ar.connections if c.topic in published]
        via_rosbags: dict[str, list] = {}
        for conn, t, raw in ar.messages(connections=conns):
            via_rosbags.setdefault(conn.topic, []).append(
                (t, value_of(conn.topic, ar.deserialize(raw, conn.msgtype))))
    for topic, n in published.items():
        rows = per_topic[topic]
        assert [value_of(topic, m) for _, _, m in rows] == [float(k) for k in range(n)]
        log_times = [lt for lt, _, _ in rows]
        assert all(b > a for a, b in zip(log_times, log_times[1:])), "log time not monotonic"
        # publish_time = header stamp k * 1 ms for these stamped types
        assert [pt for _, pt, _ in rows] == [k * 1_000_000 for k in range(n)]
        assert via_rosbags[topic] == [(lt, float(k)) for k, lt in enumerate(log_times)]


@pytest.mark.timeout(60)
def test_records_every_message_and_finishes_on_sigint(spawn, install_exe, tmp_path):
    bag = tmp_path / "run"
    rec = start_recorder(spawn, install_exe, bag, "-p",
                         "topics:=['sprung_accel', 'road_height', '/suspension_state']")
    published = run_publisher(spawn, duration=2.0)
    assert published == dict.fromkeys(SUITE, 2000)
    time.sleep(0.3)
    assert spawn.stop(rec) == 0  # SIGINT first
    assert "SIGINT: finishing the bag" in spawn.output(rec)
    check_bag(bag, published)
    # offered QoS and type hash as the publisher's endpoint reported them
    topic = BagReader(bag).topics["/sprung_accel"]
    (offer,) = topic.offered_qos_profiles
    assert (offer.reliability, offer.durability) == ("reliable", "volatile")
    assert topic.type_description_hash == TS.hash_rihs01("sensor_msgs/msg/Imu")


@pytest.mark.timeout(60)
def test_all_topics_and_sigterm(spawn, install_exe, tmp_path):
    bag = tmp_path / "all"
    rec = start_recorder(spawn, install_exe, bag, "-p", "diagnostics_period:=0.2",
                         "-p", "custom_data:=['case=step', 'configuration=integrated']")
    published = run_publisher(spawn, duration=1.0)
    time.sleep(0.5)
    os.killpg(rec.pid, signal.SIGTERM)
    assert rec.wait(timeout=20) == 0
    assert "SIGTERM: finishing the bag" in spawn.output(rec)
    check_bag(bag, published)
    reader = BagReader(bag)
    assert reader.metadata.custom_data == {"case": "step", "configuration": "integrated"}
    # its own /diagnostics went into the bag too: messages written, per-topic counts
    statuses = [TS.deserialize_cdr(m.data, m.msgtype).status[0]
                for m in reader.messages(topics=["/diagnostics"])]
    ours = [s for s in statuses if s.name == "bag_recorder: bag"]
    assert ours, "no recorder diagnostics recorded"
    values = {kv.key: kv.value for kv in ours[-1].values}
    assert int(values["messages_written"]) > 0
    assert "count /sprung_accel" in values and values["output"] == str(bag)


@pytest.mark.timeout(90)
def test_sigkill_then_recover_gives_a_prefix(spawn, install_exe, tmp_path):
    bag = tmp_path / "killed"
    progress = tmp_path / "progress.txt"
    rec = start_recorder(spawn, install_exe, bag, "-p", "flush_period:=0.25",
                         "-p", "topics:=['sprung_accel', 'road_height', 'suspension_state']")
    pub = run_publisher(spawn, duration=4.0, progress=progress, wait=False)
    deadline = time.monotonic() + 40
    while not (progress.exists() and int(progress.read_text() or 0) >= 2000):
        assert time.monotonic() < deadline, "publisher made no progress"
        assert pub.poll() is None, spawn.output(pub)
        time.sleep(0.01)
    published_before_kill = int(progress.read_text())
    os.killpg(rec.pid, signal.SIGKILL)
    assert rec.wait(timeout=10) == -signal.SIGKILL
    assert pub.wait(timeout=30) == 0
    assert not (bag / "metadata.yaml").exists()

    result = recover_bag(bag)

    assert not result.files[0].was_complete
    assert (bag / "killed_0.mcap.orig").exists()
    reader = BagReader(bag)
    counts = reader.topic_counts()
    for topic in SUITE:
        values = [value_of(topic, TS.deserialize_cdr(m.data, m.msgtype))
                  for m in reader.messages(topics=[topic])]
        # exactly the first n messages, none missing in between, none invented
        assert values == [float(k) for k in range(len(values))]
        assert counts[topic] == len(values)
        # flush_period 0.25 s: what was published > ~0.25 s (+ drain latency) before
        # the kill is on disk; allow 0.6 s (600 samples) for a loaded machine
        print(f"{topic}: recovered {len(values)}, {published_before_kill} published "
              "before the kill")
        assert len(values) >= published_before_kill - 600, (topic, len(values),
                                                            published_before_kill)
    assert reader.metadata.message_count == sum(counts[t] for t in SUITE)


@pytest.mark.timeout(30)
def test_refuses_existing_output(spawn, install_exe, tmp_path):
    bag = tmp_path / "exists"
    bag.mkdir()
    rec = spawn([install_exe("bag_recorder"), "--ros-args", "-p", f"output:={bag}"],
                name="recorder")
    assert rec.wait(timeout=20) == 1
    out = spawn.output(rec)
    assert str(bag) in out and "already exists" in out
    assert list(bag.iterdir()) == []
