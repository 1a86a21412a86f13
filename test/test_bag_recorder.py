"""bag_recorder against a live 1 kHz publisher: every message, in order, finalized on signals.

Each test runs the installed executable (install_exe) in its own process group on
its own ROS_DOMAIN_ID (the spawn and ros_env fixtures of conftest.py).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from conftest import exited, wait_until
from pneumatic_suspension_ros.bag import BagReader
from pneumatic_suspension_ros.bag.errors import BagFormatError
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
    """Publish for `duration` s; with wait, until the recorder acknowledged every sample."""
    cmd = [sys.executable, PUBLISHER, "--duration", str(duration)]
    if progress is not None:
        cmd += ["--progress", str(progress)]
    if not wait:  # the recorder may be killed meanwhile: acknowledgements never come
        cmd += ["--ack-timeout", "0"]
    pub = spawn(cmd, name="publisher")
    if not wait:
        return pub
    assert spawn.exit_code(pub, 60) == 0, spawn.output(pub)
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
    # the publisher exits once the recorder acknowledged every sample (reliable QoS):
    # all of them are in its queue, and its SIGINT finish drains the queue
    published = run_publisher(spawn, duration=2.0)
    assert published == dict.fromkeys(SUITE, 2000)
    assert spawn.stop(rec) == 0  # SIGINT first
    assert "SIGINT: finishing the bag" in spawn.output(rec)
    check_bag(bag, published)
    # offered QoS and type hash as the publisher's endpoint reported them
    topic = BagReader(bag).topics["/sprung_accel"]
    (offer,) = topic.offered_qos_profiles
    assert (offer.reliability, offer.durability) == ("reliable", "volatile")
    assert topic.type_description_hash == TS.hash_rihs01("sensor_msgs/msg/Imu")


@pytest.mark.timeout(60)
def test_drain_after_a_topic_records_every_message_and_drains_on_it(spawn, install_exe,
                                                                     tmp_path):
    bag = tmp_path / "after"
    rec = start_recorder(spawn, install_exe, bag, "-p", "diagnostics_period:=0.2",
                         "-p", "topics:=['sprung_accel', 'road_height', '/suspension_state', "
                         "'/diagnostics']", "-p", "drain_after:=suspension_state")
    published = run_publisher(spawn, duration=2.0)
    assert spawn.stop(rec) == 0
    out = spawn.output(rec)
    assert "draining right after each /suspension_state message, at most every 0.005 s" in out
    check_bag(bag, published)
    reader = BagReader(bag)
    statuses = [TS.deserialize_cdr(m.data, m.msgtype).status[0]
                for m in reader.messages(topics=["/diagnostics"])]
    values = {kv.key: kv.value for kv in statuses[-1].values}
    received = [m.log_time for m in reader.messages(topics=["/suspension_state"])]
    flow_s = (received[-1] - received[0]) * 1e-9  # ~2 s; longer when the publisher lags
    # drains end >= 5 ms apart: at most flow_s / 5 ms + 1 came on the trigger (a drain
    # per message would be 2000); a wait that never saw the trigger would count none
    on_trigger = int(values["drains_on_trigger"])
    assert 100 <= on_trigger <= flow_s / 0.005 + 1, (values, flow_s)


@pytest.mark.timeout(30)
def test_drain_after_a_topic_not_recorded_is_refused(spawn, install_exe, tmp_path):
    bag = tmp_path / "refused"
    rec = spawn([install_exe("bag_recorder"), "--ros-args", "-p", f"output:={bag}",
                 "-p", "topics:=['sprung_accel']", "-p", "drain_after:=valve_voltage"],
                name="recorder")
    assert spawn.exit_code(rec, 20) == 1
    out = spawn.output(rec)
    assert "drain_after: /valve_voltage is not among the recorded topics ['/sprung_accel']" \
        in out, out
    assert not bag.exists()


@pytest.mark.timeout(60)
def test_all_topics_and_sigterm(spawn, install_exe, tmp_path):
    bag = tmp_path / "all"
    rec = start_recorder(spawn, install_exe, bag, "-p", "diagnostics_period:=0.2",
                         "-p", "custom_data:=['case=step', 'configuration=integrated']")
    published = run_publisher(spawn, duration=1.0)  # every sample acknowledged
    os.killpg(rec.pid, signal.SIGTERM)
    assert spawn.exit_code(rec, 20) == 0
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


def on_disk(bag: Path, scratch: Path) -> dict[str, int]:
    """Messages per topic in the complete chunks the recorder has written so far.

    Recovers a copy of the live file (the writer only appends, so the copy is a
    prefix of what the file will hold).
    """
    (live,) = bag.glob("*.mcap")
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir()
    (scratch / live.name).write_bytes(live.read_bytes())
    try:
        return recover_bag(scratch).files[0].topic_counts
    except BagFormatError:  # not even a whole header on disk yet
        return {}


def record_then_sigkill(spawn, install_exe, tmp_path) -> tuple[dict, dict[str, int], int]:
    """Record 4 s of a 1 kHz publisher, SIGKILL the recorder mid-run, recover the bag.

    Returns the recovered values per topic, what was on disk just before the kill
    and how many samples had been published by then. Checks the recovery is an
    exact prefix of what was published and keeps all that was on disk.
    """
    bag = tmp_path / "killed"
    progress = tmp_path / "progress.txt"
    rec = start_recorder(spawn, install_exe, bag, "-p", "flush_period:=0.25",
                         "-p", "topics:=['sprung_accel', 'road_height', 'suspension_state']")
    pub = run_publisher(spawn, duration=4.0, progress=progress, wait=False)
    alive = exited(pub, lambda: spawn.output(pub))
    wait_until(lambda: progress.exists() and int(progress.read_text() or 0) >= 2000, 40,
               "2000 samples published", abort=alive)
    # the recorder flushes while it records (flush_period 0.25 s)
    wait_until(lambda: min(on_disk(bag, tmp_path / "snap").get(t, 0) for t in SUITE) >= 500,
               20, "500 samples of every topic flushed to the live bag file")
    before = on_disk(bag, tmp_path / "snap")
    published_before_kill = int(progress.read_text())
    os.killpg(rec.pid, signal.SIGKILL)
    assert spawn.exit_code(rec, 10) == -signal.SIGKILL
    assert spawn.exit_code(pub, 30) == 0
    assert not (bag / "metadata.yaml").exists()

    result = recover_bag(bag)

    assert not result.files[0].was_complete
    assert (bag / "killed_0.mcap.orig").exists()
    reader = BagReader(bag)
    counts = reader.topic_counts()
    recovered = {}
    for topic in SUITE:
        values = [value_of(topic, TS.deserialize_cdr(m.data, m.msgtype))
                  for m in reader.messages(topics=[topic])]
        # exactly the first n messages, none missing in between, none invented
        assert values == [float(k) for k in range(len(values))]
        assert counts[topic] == len(values)
        # nothing that reached the file before the kill is lost
        assert len(values) >= before[topic], (topic, len(values), before[topic])
        print(f"{topic}: recovered {len(values)}, {before[topic]} on disk and "
              f"{published_before_kill} published before the kill")
        recovered[topic] = values
    assert reader.metadata.message_count == sum(counts[t] for t in SUITE)
    return recovered, before, published_before_kill


@pytest.mark.timeout(90)
def test_sigkill_then_recover_gives_a_prefix(spawn, install_exe, tmp_path):
    record_then_sigkill(spawn, install_exe, tmp_path)


@pytest.mark.realtime
@pytest.mark.timeout(90)
def test_sigkill_loses_at_most_0_6_s_of_samples(spawn, install_exe, tmp_path):
    recovered, _, published_before_kill = record_then_sigkill(spawn, install_exe, tmp_path)
    for topic, values in recovered.items():
        # flush_period 0.25 s: what was published > ~0.25 s (+ drain latency) before
        # the kill is on disk; allow 0.6 s (600 samples)
        assert len(values) >= published_before_kill - 600, (topic, len(values),
                                                            published_before_kill)


@pytest.mark.timeout(30)
def test_refuses_existing_output(spawn, install_exe, tmp_path):
    bag = tmp_path / "exists"
    bag.mkdir()
    rec = spawn([install_exe("bag_recorder"), "--ros-args", "-p", f"output:={bag}"],
                name="recorder")
    assert spawn.exit_code(rec, 20) == 1
    out = spawn.output(rec)
    assert str(bag) in out and "already exists" in out
    assert list(bag.iterdir()) == []
