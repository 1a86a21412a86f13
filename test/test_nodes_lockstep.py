"""Lockstep: the four nodes as separate processes equal the offline reference loop.

ARCHITECTURE.md's reference loop is model.simulate.run_closed_loop; a
lockstep run of road_profile, plant, pi_controller and rms_metrics must give
the same metrics (in fact bit for bit: same samples, same order, same sums).
"""

from __future__ import annotations

import os

import pytest

from hil_support import probe_fixture, stamp_ns  # noqa: F401
from nodes_support import CONFIG_DIR, describe, paper_config, run_suite, write_params
from pneumatic_suspension_ros.model.simulate import run_closed_loop
from pneumatic_suspension_ros.launch.graph import subscriber_counts

from geometry_msgs.msg import PointStamped  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402

pytestmark = pytest.mark.timeout(150)

#: short runs that still cover every configuration: the whole step case (1 s),
#: and the first second of the random road (four road changes) for integrated;
#: integrated also with one tick of actuation delay (d = 1, CONTRACT.md: tick k
#: applies the answer to sample k-1, so plant and controller overlap)
RUNS = [
    ("case3_step_passive", 1.0, 0),
    ("case3_step_pneumatic", 1.0, 0),
    ("case3_step_integrated", 1.0, 0),
    ("case2_random_integrated", 1.0, 0),
    ("case3_step_integrated", 1.0, 1),
    ("case2_random_integrated", 1.0, 1),
]


@pytest.mark.parametrize(("name", "duration", "delay"), RUNS,
                         ids=[f"{r[0]}-d{r[2]}" for r in RUNS])
def test_lockstep_suite_equals_offline_reference(spawn, install_exe, tmp_path, name, duration,
                                                 delay):
    cfg = paper_config(name, duration=duration, mode="lockstep")
    cfg = cfg.replace(run=cfg.run.replace(actuation_delay_ticks=float(delay)))
    assert cfg.run.delay_ticks == delay
    run = run_suite(spawn, install_exe, tmp_path, cfg, f"{name}_d{delay}")
    assert run.codes == {"plant": 0, "rms_metrics": 0, "pi_controller": 0,
                         "road_profile": 0}, describe(run)
    doc = run.metrics
    assert doc["complete"] and doc["missing"] == 0 and doc["rejected"] == 0, describe(run)
    assert doc["samples"] == cfg.n_steps + 1
    ref = run_closed_loop(cfg, record=False).metrics
    got = doc["metrics"]
    for key in ("sprung_accel_rms", "sprung_accel_max", "sprung_displacement_rms",
                "sprung_displacement_max", "suspension_travel_max", "dynamic_tyre_load_rms",
                "actuator_force_rms", "valve_voltage_rms", "sprung_accel_wk_rms"):
        assert got[key] == ref[key], (key, got[key], ref[key])  # bit for bit
    if cfg.configuration.value == "integrated":
        assert got["valve_voltage_rms"] > 0.0
    else:
        assert got["valve_voltage_rms"] == 0.0
    # the plant's answer wait: every tick had its valve command (integrated)
    st = run.stats
    assert st["samples"] == cfg.n_steps + 1 and st["delay_ticks"] == delay
    assert st["rejected_voltages"] == 0 and st["late_answers"] == 0
    assert st["answers_missing"] == 0
    if cfg.configuration.value == "integrated":  # sample N's answer too, not the last d
        assert st["answers_on_time"] == cfg.n_steps + 1 - delay
    # cpu_wake_latency auto: both loop nodes hold the PM QoS request where it is allowed
    said = ("holding a 0 us PM QoS request on /dev/cpu_dma_latency"
            if os.access("/dev/cpu_dma_latency", os.W_OK) else "/dev/cpu_dma_latency refused")
    for node in ("plant", "pi_controller"):
        assert f"cpu_wake_latency auto: {said}" in run.logs[node], run.logs[node][-800:]


def test_one_tick_of_delay_changes_the_integrated_run():
    """The d = 1 cases above are not the d = 0 run again."""
    cfg = paper_config("case3_step_integrated", duration=1.0, mode="lockstep")
    d0 = run_closed_loop(cfg, record=False).metrics
    d1 = run_closed_loop(cfg.replace(run=cfg.run.replace(actuation_delay_ticks=1.0)),
                         record=False).metrics
    assert d1["sprung_accel_rms"] != pytest.approx(d0["sprung_accel_rms"], rel=1e-6)


def test_lockstep_metrics_from_sprung_topics_only(spawn, install_exe, tmp_path):
    """A rig with only an accelerometer and a displacement sensor: source sprung_topics."""
    cfg = paper_config("case3_step_integrated", duration=1.0, mode="lockstep")
    run = run_suite(spawn, install_exe, tmp_path, cfg, "sprung_topics", extra={
        "rms_metrics": ["-p", "source:=sprung_topics"],
        # the metrics node listens to sprung_accel beside the controller, and to
        # sprung_displacement: the plant waits for it on both (launch.graph.subscriber_counts)
        "plant": [arg for name, n in subscriber_counts(
            "integrated", False, False, "sprung_topics")["plant"].items()
            for arg in ("-p", f"{name}:={n}")],
    })
    assert run.codes["plant"] == 0 and run.codes["rms_metrics"] == 0, describe(run)
    doc = run.metrics
    assert doc["complete"] and doc["missing"] == 0 and doc["samples"] == cfg.n_steps + 1
    ref = run_closed_loop(cfg, record=False).metrics
    got = doc["metrics"]
    assert "suspension_travel_max" not in got  # not measured by such a rig
    for key in ("sprung_accel_rms", "sprung_accel_max", "sprung_displacement_rms",
                "sprung_displacement_max", "sprung_accel_wk_rms"):
        assert got[key] == ref[key], (key, got[key], ref[key])  # bit for bit


def test_plant_divergence_is_an_error_with_exit_1(spawn, install_exe, tmp_path):
    """A collapsed bellows (tiny Vb0, big step): ERROR log line, non-zero exit."""
    cfg = paper_config("case3_step_pneumatic", duration=1.0, mode="lockstep")
    cfg = cfg.replace(air_spring=cfg.air_spring.replace(Vb0=1e-4),
                      road=cfg.road.replace(amplitude=0.3))
    run = run_suite(spawn, install_exe, tmp_path, cfg, "diverge")
    assert run.codes["plant"] == 1, describe(run)
    assert "plant diverged at sample" in run.logs["plant"]
    assert "bellows volume collapsed" in run.logs["plant"]
    assert "Traceback" not in run.logs["plant"]



@pytest.mark.parametrize(("exe", "config", "topic", "msg_type"), [
    ("rms_metrics", "case3_step_integrated", "suspension_state", JointState),
    ("pi_controller", "case3_step_integrated", "sprung_accel", Imu),
    ("plant", "case3_step_passive", "road_height", PointStamped),
])
def test_lockstep_inputs_are_subscribed_only_once_their_publisher_exists(
        spawn, install_exe, probe, exe, config, topic, msg_type):
    """Each node, waiting for its input's publisher, subscribes once one exists.

    Why: a writer that matched our reader before our reader matched it sent
    samples that were dropped; a passive plant lost sample 0 that way on CI
    (docs/NODES.md, lockstep).
    """
    node = spawn([install_exe(exe), "--ros-args", "--params-file",
                  str(CONFIG_DIR / f"{config}.yaml")], name=exe)
    spawn.wait_for_output(node, f"lockstep: waiting for a publisher on /{topic}", 30.0)
    # not subscribed before: test_lockstep_reader_qos checks the order itself (a probe
    # that saw no reader yet proves nothing: discovery may simply not have come)
    probe.publisher(msg_type, topic)
    probe.spin_until(lambda: probe.node.count_subscribers(topic) >= 1, 20.0,
                     f"{exe} subscribing {topic} once a publisher exists")
    assert spawn.stop(node) == 0, spawn.output(node)


def test_plant_publishes_actuator_state_with_each_sample(spawn, install_exe, probe, tmp_path):
    """actuator_state k (CONTRACT.md): travel z2-z1, its rate, the actuator force; stamp t_k.

    The probe plays rms_metrics and a law that needs actuator_state: the plant
    waits for its subscription on both (wait_actuator_subscribers) and sends it
    every sample, equal to the offline core's.
    """
    cfg = paper_config("case3_step_integrated", duration=0.3, mode="lockstep")
    cfg = cfg.replace(road=cfg.road.replace(start_time=0.01))
    params = str(write_params(cfg, tmp_path / "actuator_state.yaml"))
    actuator = probe.subscribe(JointState, "actuator_state")
    accel = probe.subscribe(Imu, "sprung_accel")
    for exe in ("pi_controller", "road_profile"):
        spawn([install_exe(exe), "--ros-args", "--params-file", params], name=exe)
    plant = spawn([install_exe("plant"), "--ros-args", "--params-file", params,
                   "-p", "wait_state_subscribers:=0", "-p", "wait_accel_subscribers:=2",
                   "-p", "wait_actuator_subscribers:=1"], name="plant")
    n = cfg.n_steps + 1
    probe.spin_until(lambda: plant.poll() is not None and len(actuator) >= n, 60.0,
                     "the plant to finish and every actuator_state sample")
    assert plant.returncode == 0, spawn.output(plant)[-2000:]
    assert len(actuator) == n and len(accel) == n
    ref = run_closed_loop(cfg).series
    for k, (a, s) in enumerate(zip(actuator, accel)):
        m = a.msg
        assert list(m.name) == ["suspension_actuator"] and m.header.frame_id == "sprung_mass"
        assert stamp_ns(m.header.stamp) == stamp_ns(s.msg.header.stamp) == k * 1_000_000
        assert list(m.position) == [ref["suspension_travel"][k]], k
        assert list(m.velocity) == [ref["unsprung_velocity"][k] - ref["sprung_velocity"][k]], k
        assert list(m.effort) == [ref["actuator_force"][k]], k
    assert max(abs(a.msg.effort[0]) for a in actuator) > 0.0  # the integrated actuator pushes
