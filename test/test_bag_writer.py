"""BagWriter/BagReader: what we write is a rosbag2 (v9, MCAP) bag that independent readers accept.

The independent readers are rosbags (AnyReader and rosbags.rosbag2.Reader) and the
`mcap` library; decoding is rosbags' deserialize_cdr (mcap_ros2 is not installed).
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosHistory, QosReliability
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore

from pneumatic_suspension_ros.bag import (
    BagExistsError,
    BagFormatError,
    BagReader,
    BagWriter,
    Decoder,
    QosProfile,
    parse_qos,
)
from pneumatic_suspension_ros.bag.cdr import header_stamp_ns
from pneumatic_suspension_ros.bag.msgdef import SEPARATOR, message_definition, type_hash

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
T0 = 1_760_000_000_000_000_000
IMU, POINT, JOINTS = "sensor_msgs/msg/Imu", "geometry_msgs/msg/PointStamped", \
    "sensor_msgs/msg/JointState"
RELIABLE_1000 = QosProfile(history="keep_last", depth=1000)
DISCOVERED = QosProfile(history="unknown", depth=0, reliability="best_effort")


def stamp(k: int):
    return T["builtin_interfaces/msg/Time"](sec=k // 1000, nanosec=(k % 1000) * 1_000_000)


def imu(k: int) -> bytes:
    z = np.zeros(9)
    m = T[IMU](header=T["std_msgs/msg/Header"](stamp=stamp(k), frame_id="body"),
               orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
               orientation_covariance=z,
               angular_velocity=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
               angular_velocity_covariance=z,
               linear_acceleration=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.5 * k),
               linear_acceleration_covariance=z)
    return bytes(TS.serialize_cdr(m, IMU))


def point(k: int) -> bytes:
    m = T[POINT](header=T["std_msgs/msg/Header"](stamp=stamp(k), frame_id="road"),
                 point=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=-1e-3 * k))
    return bytes(TS.serialize_cdr(m, POINT))


def joints(k: int) -> bytes:
    m = T[JOINTS](header=T["std_msgs/msg/Header"](stamp=stamp(k), frame_id=""),
                  name=["servo_valve"], position=np.zeros(0), velocity=np.zeros(0),
                  effort=np.array([float(k)]))
    return bytes(TS.serialize_cdr(m, JOINTS))


N = {"/sprung_accel": 1500, "/road_height": 1200, "/valve_voltage": 700}


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("w") / "run1"
    with BagWriter(path, chunk_size=64 * 1024, custom_data={"case": "step"}) as w:
        w.add_topic("/sprung_accel", IMU, offered_qos_profiles=[RELIABLE_1000])
        w.add_topic("/road_height", POINT, offered_qos_profiles=[DISCOVERED, RELIABLE_1000])
        w.add_topic("/valve_voltage", JOINTS)
        for k in range(max(N.values())):
            t = T0 + k * 1_000_000
            if k < N["/sprung_accel"]:
                w.write("/sprung_accel", imu(k), t, publish_time=k * 1_000_000)
            if k < N["/road_height"]:
                w.write("/road_height", point(k), t + 1000)
            if k < N["/valve_voltage"]:
                w.write("/valve_voltage", joints(k), t + 2000)
        assert w.chunks_flushed >= 3  # 64 KiB chunks: the data spans several
    return path


def test_metadata_yaml_is_rosbag2_v9(bag):
    doc = yaml.safe_load((bag / "metadata.yaml").read_text())
    info = doc["rosbag2_bagfile_information"]
    # the keys and their order as rosbag2_storage encodes BagMetadata
    assert list(info) == ["version", "storage_identifier", "duration", "starting_time",
                          "message_count", "topics_with_message_count", "compression_format",
                          "compression_mode", "relative_file_paths", "files", "custom_data",
                          "ros_distro"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["run1_0.mcap"]
    assert info["message_count"] == sum(N.values())
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] == (N["/sprung_accel"] - 1) * 1_000_000
    assert info["custom_data"] == {"case": "step"}
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {k: v["message_count"] for k, v in topics.items()} == N
    accel = topics["/sprung_accel"]["topic_metadata"]
    assert list(accel) == ["name", "type", "serialization_format", "offered_qos_profiles",
                           "type_description_hash"]
    assert accel["type"] == IMU and accel["serialization_format"] == "cdr"
    assert accel["type_description_hash"] == TS.hash_rihs01(IMU)
    # v9: a YAML list with policy names, not the <= v8 string of integers
    (qos,) = accel["offered_qos_profiles"]
    assert qos["history"] == "keep_last" and qos["depth"] == 1000
    assert qos["reliability"] == "reliable" and qos["durability"] == "volatile"
    assert qos["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert info["files"] == [{"path": "run1_0.mcap",
                              "starting_time": info["starting_time"],
                              "duration": info["duration"],
                              "message_count": info["message_count"]}]


def test_mcap_file_is_what_rosbag2_storage_mcap_writes(bag):
    with (bag / "run1_0.mcap").open("rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        records = list(reader.iter_metadata())
    assert header.profile == "ros2"
    assert summary is not None and summary.statistics.message_count == sum(N.values())
    assert len(summary.chunk_indexes) >= 3
    counts = {summary.channels[c].topic: n
              for c, n in summary.statistics.channel_message_counts.items()}
    assert counts == N
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        assert ch.message_encoding == "cdr"
        assert schema.encoding == "ros2msg"
        encoding, text = message_definition(schema.name)
        assert schema.data.decode() == text
        assert ch.metadata["topic_type_hash"] == TS.hash_rihs01(schema.name)
        assert isinstance(yaml.safe_load(ch.metadata["offered_qos_profiles"]), list)
    imu_schema = next(s for s in summary.schemas.values() if s.name == IMU).data.decode()
    # full definition with dependencies, each once, rosbag2's delimiter
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Quaternion",
                "geometry_msgs/Vector3"):
        assert imu_schema.count(SEPARATOR + f"MSG: {dep}\n") == 1
    # like rosbag2: the catalogue once on open (so a crashed file has it) and once on close
    opened, closed = [yaml.safe_load(r.metadata["serialized_metadata"])
                      for r in records if r.name == "rosbag2"]
    assert opened["version"] == 9 and opened["message_count"] == 0
    assert opened["custom_data"] == {"case": "step"}
    assert closed["version"] == 9 and closed["message_count"] == sum(N.values())


def test_rosbags_readers_decode_same_values(bag):
    with AnyReader([bag], default_typestore=TS) as reader:
        by_topic: dict[str, list] = {}
        for conn, t, raw in reader.messages():
            by_topic.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
        conns = {c.topic: c for c in reader.connections}
    assert {k: len(v) for k, v in by_topic.items()} == N
    assert [m.linear_acceleration.z for _, m in by_topic["/sprung_accel"]] == \
        [0.5 * k for k in range(N["/sprung_accel"])]
    assert [m.point.z for _, m in by_topic["/road_height"]] == \
        [-1e-3 * k for k in range(N["/road_height"])]
    assert [m.effort[0] for _, m in by_topic["/valve_voltage"]] == \
        [float(k) for k in range(N["/valve_voltage"])]
    assert [t for t, _ in by_topic["/sprung_accel"]] == \
        [T0 + k * 1_000_000 for k in range(N["/sprung_accel"])]
    qos = conns["/road_height"].ext.offered_qos_profiles
    assert [q.history for q in qos] == [QosHistory.UNKNOWN, QosHistory.KEEP_LAST]
    assert qos[0].reliability == QosReliability.BEST_EFFORT
    assert qos[1].durability == QosDurability.VOLATILE
    assert conns["/sprung_accel"].digest == TS.hash_rihs01(IMU)

    with Rosbag2Reader(bag) as r2:
        assert r2.message_count == sum(N.values())
        assert r2.ros_distro == "jazzy"
        assert {c.topic: c.msgcount for c in r2.connections} == N
        assert r2.start_time == T0


def test_mcap_library_and_own_reader_agree(bag):
    with (bag / "run1_0.mcap").open("rb") as f:
        raw = [(ch.topic, m.log_time, m.publish_time, m.data)
               for _s, ch, m in make_reader(f).iter_messages(log_time_order=True)]
    ours = BagReader(bag)
    mine = [(m.topic, m.log_time, m.publish_time, m.data) for m in ours.messages()]
    assert mine == raw
    assert [t for _, t, _, _ in mine] == sorted(t for _, t, _, _ in mine)
    assert ours.topic_counts() == N and ours.message_count == sum(N.values())
    # publish_time: given (header stamp) or, by default, the log time
    accel = [(lt, pt) for topic, lt, pt, _ in mine if topic == "/sprung_accel"]
    assert accel[7] == (T0 + 7_000_000, 7_000_000)
    road = [(lt, pt) for topic, lt, pt, _ in mine if topic == "/road_height"]
    assert road[7][0] == road[7][1]
    dec = Decoder(ours)
    m = next(ours.messages(topics=["/road_height"], start_ns=T0 + 10_000_000))
    assert dec.decode(m.data, m.msgtype).point.z == pytest.approx(-1e-2)


def test_writer_refuses_existing_bag(bag):
    with pytest.raises(BagExistsError) as err:
        BagWriter(bag).open()
    assert str(bag) in str(err.value)


def test_flush_period_closes_a_partial_chunk(tmp_path):
    w = BagWriter(tmp_path / "b", chunk_size=1 << 20, flush_period=0.05).open()
    w.add_topic("/road_height", POINT)
    w.write("/road_height", point(1), T0)
    size_before = (tmp_path / "b" / "b_0.mcap").stat().st_size
    assert not w.maybe_flush(now=w._pending_since + 0.01)
    assert w.maybe_flush(now=w._pending_since + 0.06)
    assert (tmp_path / "b" / "b_0.mcap").stat().st_size > size_before
    w.close()
    assert BagReader(tmp_path / "b").message_count == 1


def test_reads_bags_of_another_writer_v8_and_v9(tmp_path):
    """rosbags' Writer stands in for a second implementation, incl. <= v8 QoS strings."""
    from rosbags.interfaces import Qos, QosLiveliness, QosTime

    inf = QosTime(9223372036, 854775807)
    qos = Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, QosDurability.VOLATILE, inf, inf,
              QosLiveliness.AUTOMATIC, inf, False)
    for version in (8, 9):
        path = tmp_path / f"v{version}"
        with RosbagsWriter(path, version=version, storage_plugin=StoragePlugin.MCAP) as w:
            conn = w.add_connection("/road_height", POINT, typestore=TS,
                                    offered_qos_profiles=[qos])
            for k in range(50):
                w.write(conn, T0 + k * 1000, point(k))
        r = BagReader(path)
        assert r.metadata.version == version
        (offer,) = r.topics["/road_height"].offered_qos_profiles
        assert (offer.history, offer.reliability, offer.durability) == \
            ("unknown", "reliable", "volatile")
        values = [TS.deserialize_cdr(m.data, m.msgtype).point.z for m in r.messages()]
        assert values == [-1e-3 * k for k in range(50)]


def test_bad_inputs_name_the_path(tmp_path):
    with pytest.raises(BagFormatError, match="no such bag"):
        BagReader(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagFormatError, match="no .mcap"):
        BagReader(tmp_path / "empty")
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk_0.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(BagFormatError) as err:
        BagReader(junk)
    assert "junk_0.mcap" in str(err.value)


def test_qos_parsing_both_forms():
    v8 = ("- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n"
          "    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n"
          "    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n"
          "    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false")
    (a,) = parse_qos(v8)
    (b,) = parse_qos([QosProfile(history="unknown", depth=0).to_dict()])
    assert a == b == QosProfile(history="unknown", depth=0)
    assert parse_qos("") == [] and parse_qos([]) == []


def test_header_stamp_and_type_helpers():
    assert header_stamp_ns(imu(1234)) == 1_234_000_000
    assert header_stamp_ns(b"\x00\x01") is None
    assert type_hash("no_such_pkg/msg/Nothing") == ""
    assert message_definition("no_such_pkg/msg/Nothing") == ("ros2msg", "")


def test_split_bag_files_are_merged_in_time_order(tmp_path):
    """A split recording (two files in relative_file_paths) reads as one time-ordered stream."""
    from pneumatic_suspension_ros.bag import read_metadata, write_metadata

    parts = []
    for i in range(2):
        with BagWriter(tmp_path / f"part{i}") as w:
            w.add_topic("/road_height", POINT)
            for k in range(i, 40, 2):  # interleaved log times across the two files
                w.write("/road_height", point(k), T0 + k)
        parts.append(tmp_path / f"part{i}")
    bag = tmp_path / "split"
    bag.mkdir()
    meta = read_metadata(parts[0])
    for i, part in enumerate(parts):
        (part / f"part{i}_0.mcap").rename(bag / f"split_{i}.mcap")
    meta.relative_file_paths = ["split_0.mcap", "split_1.mcap"]
    write_metadata(bag, meta)
    r = BagReader(bag)
    assert [m.log_time for m in r.messages()] == [T0 + k for k in range(40)]
    assert r.topic_counts() == {"/road_height": 40}


def test_bag_report_and_recover_do_not_import_rclpy():
    """They must run where no ROS is installed."""
    import subprocess
    import sys

    code = ("import sys, pneumatic_suspension_ros.bag, pneumatic_suspension_ros.bag.recover, "
            "pneumatic_suspension_ros.report; assert 'rclpy' not in sys.modules, 'rclpy'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
