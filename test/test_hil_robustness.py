"""Plant and road robustness, and every node's 1 Hz health report.

- the lockstep plant refuses non-finite and impossible valve voltages and road
  heights, counts them, and holds the last good value: its samples equal an
  offline QuarterCarPlant run with that hold, bit for bit;
- a diverging model stops the plant with an ERROR diagnostic and a clear log
  line, and the recorder still closes its bag;
- road_profile refuses an implausible /clock jump and holds the last good time;
- every node publishes a DiagnosticArray on /diagnostics with its values (the
  ~1 Hz rate and the controller's ~1 kHz are the `realtime` test).
"""

from __future__ import annotations

import math

import pytest

from conftest import REPO_ROOT
from hil_support import ERROR, MS, WARN, set_stamp, stamp_ns
from hil_support import probe_fixture  # noqa: F401
from pneumatic_suspension_ros.bag import BagReader, Decoder
from pneumatic_suspension_ros.model.params import RunParams, SuiteConfig
from pneumatic_suspension_ros.model.simulate import build_plant

from geometry_msgs.msg import PointStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402

pytestmark = pytest.mark.timeout(90)

N = 400  # samples 0..N of a 0.4 s lockstep run
BAD_ROAD = {3: math.nan, 6: 1e3, 10: math.inf, 11: -math.inf}
BAD_VALVE = {5: math.nan, 7: math.inf, 9: 1e6, 12: -math.inf, 13: -2000.0}


def road_height(k: int) -> float:
    return BAD_ROAD.get(k, 0.02 * math.sin(k / 7.0))


def valve(k: int) -> float:
    return BAD_VALVE.get(k, 2.0 * math.sin(k / 13.0))


def reference_accels() -> list[float]:
    """The plant with the hold-last-good rule, offline."""
    cfg = SuiteConfig(run=RunParams(configuration="integrated", duration=N * 1e-3))
    plant = build_plant(cfg)
    h_last = u_last = 0.0
    out = []
    for k in range(N + 1):
        h = road_height(k)
        h = h if math.isfinite(h) and abs(h) <= 2.0 else h_last
        h_last = h
        out.append(plant.sample(h).sprung_accel)
        u = valve(k)
        u = u if math.isfinite(u) and abs(u) <= 1000.0 else u_last
        u_last = u
        if k < N:
            plant.step(u, h)
    return out


def test_plant_refuses_bad_inputs_holds_last_good_and_counts(spawn, install_exe,
                                                             probe) -> None:
    road_pub = probe.publisher(PointStamped, "road_height")
    valve_pub = probe.publisher(JointState, "valve_voltage")
    answer = JointState()
    answer.name = ["servo_valve"]
    answer.effort = [0.0]

    def on_accel(msg: Imu) -> None:  # play the controller: answer every sample at once
        k = (stamp_ns(msg.header.stamp) + MS // 2) // MS
        answer.header.stamp = msg.header.stamp
        answer.effort[0] = valve(k)
        valve_pub.publish(answer)

    accels = probe.subscribe(Imu, "sprung_accel", callback=on_accel)
    plant = spawn([install_exe("plant"), "--ros-args", "-p", "configuration:=integrated",
                   "-p", f"duration:={N * 1e-3}", "-p", "mode:=lockstep",
                   "-p", "wait_state_subscribers:=0"], name="plant")
    probe.wait_for_subscribers(road_pub)
    probe.wait_for_subscribers(valve_pub)
    msg = PointStamped()
    for k in range(N + 1):
        set_stamp(msg, k * MS)
        msg.point.z = road_height(k)
        road_pub.publish(msg)
    probe.spin_until(lambda: len(accels) >= N + 1, 30.0, "every plant sample")
    probe.spin_until(lambda: plant.poll() is not None, 15.0, "the plant to finish")
    assert plant.returncode == 0, spawn.output(plant)[-2000:]
    got = [r.msg.linear_acceleration.z for r in accels]
    assert got == reference_accels()
    st = probe.wait_status("plant", lambda s: "valve_rejected" in s.values, 5.0)
    st = probe.statuses("plant")[-1]
    assert st.num("valve_rejected_non_finite") == 3
    assert st.num("valve_rejected_out_of_range") == 2
    assert st.num("road_rejected_non_finite") == 3
    assert st.num("road_rejected_out_of_range") == 1
    log = spawn.output(plant)
    assert "refused" in log and "holding" in log


def test_diverging_plant_stops_with_error_and_the_bag_closes(spawn, install_exe, probe,
                                                              tmp_path) -> None:
    # a bellows of 0.1 l under a 0.3 m road step: the volume collapses at ~5 cm travel
    common = ["--ros-args", "-p", "configuration:=pneumatic", "-p", "duration:=1.0",
              "-p", "mode:=lockstep"]
    bag = tmp_path / "bag"
    recorder = spawn([install_exe("bag_recorder"), "--ros-args", "-p", f"output:={bag}",
                      "-p", "topics:=['sprung_accel', '/diagnostics']"], name="recorder")
    spawn([install_exe("road_profile"), *common, "-p", "road.profile:=step",
           "-p", "road.amplitude:=0.3", "-p", "road.start_time:=0.05"], name="road")
    probe.subscribe(Imu, "sprung_accel")
    # the plant starts when the recorder (it subscribes once the topic exists) and the
    # probe both listen to sprung_accel
    plant = spawn([install_exe("plant"), *common, "-p", "air_spring.Vb0:=0.0001",
                   "-p", "wait_state_subscribers:=0", "-p", "wait_accel_subscribers:=2"],
                  name="plant")
    probe.spin_until(lambda: plant.poll() is not None, 30.0, "the plant to stop")
    assert plant.returncode == 1
    log = spawn.output(plant)
    assert "plant diverged at sample" in log and "bellows volume collapsed" in log
    err = probe.wait_status("plant", lambda s: s.level == ERROR, 5.0, what="plant ERROR")
    assert "diverged" in err.message
    assert spawn.stop(recorder) == 0
    reader = BagReader(bag)
    counts = reader.topic_counts()
    assert counts.get("/sprung_accel", 0) > 50, counts
    decoder = Decoder(reader)
    levels = [st.level for m in reader.messages(["/diagnostics"])
              for st in decoder.decode(m.data, m.msgtype).status
              if st.name.startswith("plant")]
    assert ERROR in levels, "the plant's ERROR is not in the bag"


def test_road_profile_refuses_an_implausible_clock_jump(spawn, install_exe, probe) -> None:
    clock_pub = probe.publisher(Clock, "/clock")
    heights = probe.subscribe(PointStamped, "road_height")
    road = spawn([install_exe("road_profile"), "--ros-args", "-p", "duration:=10.0",
                  "-p", "mode:=lockstep", "-p", "lookahead:=0.01",
                  "-p", "max_clock_jump:=1.0"], name="road")
    probe.wait_for_subscribers(clock_pub)
    probe.spin_until(lambda: len(heights) >= 11, 10.0, "the lookahead samples")
    c = Clock()

    def publish_clock(t_ms: int) -> None:
        c.clock.sec, c.clock.nanosec = divmod(t_ms * MS, 1_000_000_000)
        clock_pub.publish(c)

    def last_height() -> int:
        return max(stamp_ns(r.msg.header.stamp) for r in heights)

    for t_ms in (10, 20):  # each taken: the samples run 10 ms (the lookahead) ahead
        publish_clock(t_ms)
        probe.spin_until(lambda t_ms=t_ms: last_height() >= (t_ms + 10) * MS, 10.0,
                         f"the road samples up to {t_ms + 10} ms")
    publish_clock(500_000)  # 500 s: a foreign /clock, refused
    st = probe.wait_status("road_profile", lambda s: s.values.get("clock_rejected") == "1",
                           5.0, what="the refused /clock counted")
    assert st.level == WARN
    publish_clock(30)
    probe.spin_until(lambda: last_height() >= 40 * MS, 10.0, "the road samples up to 40 ms")
    assert last_height() == 40 * MS, last_height()  # the clock held at 30 ms, not 500 s
    assert road.poll() is None


#: per node, the values its report must carry
HEALTH_KEYS = {"plant": ["rate_hz", "overruns"],
               "pi_controller": ["rate_hz", "rejected", "input_age_ms", "saturated_samples"],
               "road_profile": ["rate_hz"], "rms_metrics": ["rate_hz", "missing_samples"],
               "rig_adapter": ["accel_age_ms"], "bag_recorder": []}


def start_rig_loop(spawn, install_exe, probe, tmp_path) -> float:
    """The realtime loop of config/rig_default.yaml with a recorder and a rig adapter.

    Returns the probe's receive time of the plant's first "running" report.
    """
    cfg = REPO_ROOT / "config" / "rig_default.yaml"
    common = ["--ros-args", "--params-file", str(cfg), "-p", "mode:=realtime",
              "-p", "duration:=30.0"]
    spawn([install_exe("bag_recorder"), "--ros-args", "-p", f"output:={tmp_path / 'bag'}",
           "-p", "topics:=['suspension_metrics']"], name="recorder")
    spawn([install_exe("rig_adapter"), "--ros-args", "-r", "rig/imu:=unused_imu"],
          name="rig_adapter")
    for name in ("pi_controller", "rms_metrics", "road_profile"):
        spawn([install_exe(name), *common], name=name)
    spawn([install_exe("plant"), *common], name="plant")
    probe.spin_until(lambda: probe.statuses("plant") and probe.statuses("plant")[-1]
                     .message == "running", 30.0, "the loop running")
    return probe.statuses("plant")[-1].t


def test_every_node_reports_health(spawn, install_exe, probe, tmp_path) -> None:
    t0 = start_rig_loop(spawn, install_exe, probe, tmp_path)
    # three reports of each node after the loop started: the report timer keeps firing
    probe.spin_until(lambda: all(len(probe.statuses(node, since=t0)) >= 3
                                 for node in HEALTH_KEYS), 30.0,
                     "three reports from each of " + ", ".join(HEALTH_KEYS))
    for node, keys in HEALTH_KEYS.items():
        last = probe.statuses(node, since=t0)[-1]
        for key in keys:
            assert key in last.values, (node, key, sorted(last.values))
    # the loop is running: the controller's answer count grew from report to report
    answered = [s.num("answered") for s in probe.statuses("pi_controller", since=t0)]
    assert answered[-1] > answered[0] > 0, answered
    assert probe.statuses("rig_adapter")[-1].level == WARN  # nothing on its inputs


@pytest.mark.realtime
def test_every_node_reports_health_at_about_1_hz(spawn, install_exe, probe, tmp_path) -> None:
    t0 = start_rig_loop(spawn, install_exe, probe, tmp_path)
    probe.spin(4.5)
    for node in HEALTH_KEYS:
        got = probe.statuses(node, since=t0)
        assert 3 <= len(got) <= 7, f"{node}: {len(got)} reports in 4.5 s"
    # the median report: one second of a loaded 2-core machine can stall (seen: 0 Hz once)
    rates = sorted(s.num("rate_hz") for s in probe.statuses("pi_controller", since=t0)
                   if math.isfinite(s.num("rate_hz")))
    print(f"pi_controller rate_hz reports: {rates}")
    assert rates and 500 < rates[len(rates) // 2] < 1500, rates


def test_metrics_rejects_bytes_that_are_not_a_joint_state(spawn, install_exe, probe) -> None:
    """rms_metrics reads suspension_state raw: a sample that does not decode is rejected,
    counted on /diagnostics and logged once naming the topic; good samples still count."""
    from rclpy.serialization import serialize_message

    from pneumatic_suspension_ros.model.plant import PlantSample

    metrics = spawn([install_exe("rms_metrics"), "--ros-args", "-p", "mode:=realtime",
                     "-p", "duration:=1.0", "-p", "exit_on_complete:=false"],
                    name="rms_metrics")
    pub = probe.publisher(JointState, "suspension_state")
    probe.wait_for_subscribers(pub)
    probe.wait_status("rms_metrics", lambda s: True, 20.0)  # up and reporting
    good = JointState()
    good.name = list(PlantSample.field_names())
    for k in range(3):
        good.position = [k * 1e-3] + [0.5] * (len(good.name) - 1)
        set_stamp(good, k * MS)
        pub.publish(serialize_message(good))
        pub.publish(b"\x00\x01\x00\x00" + bytes(5))  # CDR, but cut inside the header
    st = probe.wait_status("rms_metrics", lambda s: s.values.get("undecodable_samples") == "3",
                           20.0, what="the three undecodable samples counted")
    assert st.num("samples") == 3 and st.num("rejected_samples") == 3, st.values
    assert st.level == WARN
    spawn.stop(metrics)
    log = spawn.output(metrics)
    assert log.count("suspension_state: undecodable sample rejected (sensor_msgs/JointState:") \
        == 1, log[-2000:]
