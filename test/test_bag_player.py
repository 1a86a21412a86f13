"""bag_player: recorded payloads, in order, with recorded timing / rate, /clock, remaps."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from pneumatic_suspension_ros.bag import BagReader, BagWriter, QosProfile

HERE = Path(__file__).resolve().parent
SUBSCRIBER = HERE / "bag_helper_subscriber.py"
TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
IMU, POINT = "sensor_msgs/msg/Imu", "geometry_msgs/msg/PointStamped"
T0 = 1_760_000_000_000_000_000
N_ACCEL, N_ROAD = 1000, 500  # 1 s of 1 kHz and 500 Hz


def _stamp(k_ns: int):
    return T["builtin_interfaces/msg/Time"](sec=k_ns // 1_000_000_000,
                                            nanosec=k_ns % 1_000_000_000)


def make_bag(path: Path) -> Path:
    z = np.zeros(9)
    offers = [QosProfile(history="unknown", depth=0)]
    with BagWriter(path) as w:
        w.add_topic("/sprung_accel", IMU, offered_qos_profiles=offers)
        w.add_topic("/road_height", POINT, offered_qos_profiles=offers)
        for k in range(N_ACCEL):
            t = k * 1_000_000
            hdr = T["std_msgs/msg/Header"](stamp=_stamp(t), frame_id="body")
            m = T[IMU](header=hdr,
                       orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                     w=1.0),
                       orientation_covariance=z,
                       angular_velocity=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                       angular_velocity_covariance=z,
                       linear_acceleration=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0,
                                                                          z=float(k)),
                       linear_acceleration_covariance=z)
            w.write("/sprung_accel", bytes(TS.serialize_cdr(m, IMU)), T0 + t)
            if k % 2 == 0:
                p = T[POINT](header=hdr, point=T["geometry_msgs/msg/Point"](x=0.0, y=0.0,
                                                                           z=k * 1e-3))
                w.write("/road_height", bytes(TS.serialize_cdr(p, POINT)), T0 + t + 500)
    return path


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    return make_bag(tmp_path_factory.mktemp("play") / "recorded")


def recorded_payloads(bag: Path, topic: str) -> list[str]:
    return [m.data.hex() for m in BagReader(bag).messages(topics=[topic])]


def subscribe(spawn, out: Path, *specs: str, clock: bool = False, idle: float = 0.0):
    cmd = [sys.executable, SUBSCRIBER, str(out), *specs, "--timeout", "40"]
    if clock:
        cmd.append("--clock")
    if idle:
        cmd += ["--idle", str(idle)]
    proc = spawn(cmd, name=f"subscriber-{out.stem}")
    spawn.wait_for_output(proc, "subscribed", timeout=30)
    return proc


def finish(spawn, proc, out: Path) -> dict:
    assert spawn.exit_code(proc, 45) == 0, spawn.output(proc)
    return json.loads(out.read_text())


def play_at_rate_2_with_clock(spawn, install_exe, bag: Path, tmp_path: Path) -> tuple[dict,
                                                                                     float]:
    """Play the bag at rate 2 with /clock; what the subscriber got and its arrival span."""
    out = tmp_path / "got.json"
    sub = subscribe(spawn, out, f"/sprung_accel:{IMU}:{N_ACCEL}",
                    f"/road_height:{POINT}:{N_ROAD}", clock=True)
    player = spawn([install_exe("bag_player"), bag, "--ros-args", "-p", "rate:=2.0",
                    "-p", "clock:=true", "-p", "clock_frequency:=50.0",
                    "-p", "wait_for_subscribers:=1"], name="player")
    assert spawn.exit_code(player, 40) == 0, spawn.output(player)
    assert f"played {N_ACCEL + N_ROAD} messages" in spawn.output(player)
    # a sample lost to discovery is sent again within 50 ms, not Fast DDS's 3 s
    assert "writers' heartbeat every 50 ms" in spawn.output(player)
    got = finish(spawn, sub, out)
    arrivals = [t for t, _ in got["topics"]["/sprung_accel"]]
    return got, arrivals[-1] - arrivals[0]


@pytest.mark.timeout(60)
def test_plays_recorded_payloads_in_order_with_rate_and_clock(spawn, install_exe, bag,
                                                              tmp_path):
    got, span = play_at_rate_2_with_clock(spawn, install_exe, bag, tmp_path)
    for topic in ("/sprung_accel", "/road_height"):
        assert [hexdata for _, hexdata in got["topics"][topic]] == recorded_payloads(bag, topic)
    # 0.999 s of recorded log time at rate 2 is ~0.5 s: paced, not as fast as it can
    # (how close to 0.5 s is this machine's speed: the realtime test below)
    assert span > 0.3, span

    clock = got["clock"]
    assert len(clock) >= 5
    assert all(b >= a for a, b in zip(clock, clock[1:]))
    end = T0 + (N_ACCEL - 1) * 1_000_000
    assert T0 <= clock[0] and clock[-1] <= end + 200_000_000


@pytest.mark.realtime
@pytest.mark.timeout(60)
def test_rate_2_plays_one_second_in_about_half_a_second(spawn, install_exe, bag, tmp_path):
    _, span = play_at_rate_2_with_clock(spawn, install_exe, bag, tmp_path)
    print(f"1 s of log time at rate 2 arrived over {span:.3f} s")
    assert 0.4 < span < 0.9, span  # rate ignored: 1.0 s or more


class FakeTime:
    """The player's clock, advanced only by its waits: a schedule without machine speed."""

    def __init__(self) -> None:
        self.now = 100.0

    def spin_once(self, timeout_sec: float) -> None:
        assert 0.0 <= timeout_sec <= 0.05, timeout_sec
        self.now += timeout_sec


class Sent:
    """A publisher that notes when (on the fake clock) it was handed what."""

    def __init__(self, fake: FakeTime, log: list) -> None:
        self.fake, self.log = fake, log

    def publish(self, msg) -> None:
        self.log.append((self.fake.now, msg))


@pytest.mark.parametrize("rate", [1.0, 2.0, 0.5])
def test_playback_schedule_is_log_time_over_rate(bag, rate, ros_context):
    """In process on a fake clock: message k leaves at start + (t_k - t_0) / rate, exactly,
    and /clock carries the bag time of the moment it is sent, every 1 / clock_frequency."""
    from rclpy.parameter import Parameter

    from pneumatic_suspension_ros.nodes.bag_player import BagPlayer

    node = None
    try:
        node = BagPlayer(str(bag), context=ros_context, parameter_overrides=[
            Parameter("rate", value=rate), Parameter("clock", value=True),
            Parameter("clock_frequency", value=50.0)])
        fake, sent, clocks = FakeTime(), [], []
        node.clock = lambda: fake.now
        node.publishers_by_topic = {t: Sent(fake, sent) for t in node.publishers_by_topic}
        node.clock_pub = Sent(fake, clocks)
        node._play_once(fake, stop=False)
    finally:
        if node is not None:
            node.destroy_node()
    recorded = list(BagReader(bag).messages())
    assert [data for _, data in sent] == [m.data for m in recorded]
    start = 100.0
    for (t, _), m in zip(sent, recorded):
        assert t == pytest.approx(start + (m.log_time - T0) * 1e-9 / rate, abs=1e-9), m.log_time
    bag_ns = [c.clock.sec * 1_000_000_000 + c.clock.nanosec for _, c in clocks]
    for (t, _), ns in zip(clocks, bag_ns):
        assert ns == pytest.approx(T0 + (t - start) * rate * 1e9, abs=1e3)
    gaps = [b[0] - a[0] for a, b in zip(clocks, clocks[1:-1])]  # the last: after the bag
    assert gaps and all(g == pytest.approx(0.02, abs=1e-9) for g in gaps), gaps
    assert bag_ns[-1] >= recorded[-1].log_time - 1000  # float seconds: within 1 us


@pytest.mark.timeout(60)
def test_start_offset_and_topic_selection(spawn, install_exe, bag, tmp_path):
    out = tmp_path / "offset.json"
    sub = subscribe(spawn, out, f"/road_height:{POINT}:200", f"/sprung_accel:{IMU}:1",
                    idle=1.5)
    player = spawn([install_exe("bag_player"), "--ros-args", "-p", f"bag:={bag}",
                    "-p", "rate:=4.0", "-p", "start_offset:=0.6",
                    "-p", "topics:=['road_height']", "-p", "wait_for_subscribers:=1"],
                   name="player")
    assert spawn.exit_code(player, 40) == 0, spawn.output(player)
    topics = finish(spawn, sub, out)["topics"]
    assert topics["/sprung_accel"] == []  # not selected
    got = topics["/road_height"]
    # start_offset 0.6 s: only samples with log time >= T0 + 0.6 s
    expected = [m.data.hex() for m in BagReader(bag).messages(
        topics=["/road_height"], start_ns=T0 + 600_000_000)]
    assert [h for _, h in got] == expected and len(expected) == 200


@pytest.mark.timeout(60)
def test_topic_selection_and_remaps(spawn, install_exe, bag, tmp_path):
    out = tmp_path / "remapped.json"
    sub = subscribe(spawn, out, f"/replayed/road:{POINT}:{N_ROAD}",
                    f"/x/accel:{IMU}:{N_ACCEL}", f"/road_height:{POINT}:1", idle=1.5)
    # `remap` parameter for one topic, a plain --ros-args -r rule for the other
    # rate 1: at 5x the Python test subscriber overflowed its reader queue under CI load
    player = spawn([install_exe("bag_player"), bag, "--ros-args", "-p", "rate:=1.0",
                    "-p", "remap:=['/sprung_accel:=/x/accel']",
                    "-r", "road_height:=/replayed/road",
                    "-p", "topics:=['/sprung_accel', 'road_height']",
                    "-p", "wait_for_subscribers:=1"], name="player")
    assert spawn.exit_code(player, 40) == 0, spawn.output(player)
    got = finish(spawn, sub, out)["topics"]
    assert [h for _, h in got["/replayed/road"]] == recorded_payloads(bag, "/road_height")
    assert [h for _, h in got["/x/accel"]] == recorded_payloads(bag, "/sprung_accel")
    assert got["/road_height"] == []  # remapped away: nothing on the recorded name


@pytest.mark.timeout(60)
def test_loop_replays_until_stopped(spawn, install_exe, tmp_path):
    short = tmp_path / "short"
    with BagWriter(short) as w:
        w.add_topic("/road_height", POINT)
        for k in range(50):
            p = T[POINT](header=T["std_msgs/msg/Header"](stamp=_stamp(k * 1_000_000),
                                                         frame_id=""),
                         point=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=float(k)))
            w.write("/road_height", bytes(TS.serialize_cdr(p, POINT)), T0 + k * 1_000_000)
    out = tmp_path / "loop.json"
    sub = subscribe(spawn, out, f"/road_height:{POINT}:160")
    player = spawn([install_exe("bag_player"), short, "--ros-args", "-p", "loop:=true",
                    "-p", "wait_for_subscribers:=1"], name="player")
    got = finish(spawn, sub, out)["topics"]["/road_height"]
    assert player.poll() is None  # still looping
    assert spawn.stop(player) == 0  # SIGINT ends a loop cleanly
    once = recorded_payloads(short, "/road_height")
    assert [h for _, h in got[:150]] == once * 3


@pytest.mark.timeout(30)
def test_bad_bag_exits_1_naming_it(spawn, install_exe, tmp_path):
    missing = tmp_path / "missing_bag"
    player = spawn([install_exe("bag_player"), missing], name="player")
    assert spawn.exit_code(player, 20) == 1
    assert str(missing) in spawn.output(player)
