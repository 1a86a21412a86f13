"""pi_controller: one answer per sample with its stamp; gains change while running.

Runtime changes go through the node's set_parameters service (what
`ros2 param set` calls) and are validated by the core: an out-of-range gain
is refused with the core's reason and the running gains stay.
"""

from __future__ import annotations

import math

import pytest

from hil_support import MS, prime_answers, set_stamp, stamp_ns
from hil_support import probe_fixture  # noqa: F401
from pneumatic_suspension_ros.model import ControllerParams, PIDController

from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402

pytestmark = pytest.mark.timeout(60)


def _set(probe, client, name: str, value: float):
    req = SetParameters.Request()
    req.parameters = [ParameterMsg(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=value))]
    return probe.call(client, req, 10.0, f"set {name}").results[0]


@pytest.mark.parametrize("exe", ["pi_controller", "ecu_controller"])
def test_answers_each_sample_and_changes_gains_in_flight(spawn, install_exe, probe, exe):
    # stale_ticks: the samples come in bursts around the service calls; a stale gap
    # would (rightly) reset the integrator (test_hil_controller_faults.py covers that)
    ctrl = spawn([install_exe(exe), "--ros-args", "-p", "mode:=realtime",
                  "-p", "controller.kp:=0.5", "-p", "controller.Ti:=0.2",
                  "-p", "stale_ticks:=100000"], name="pi_controller")
    pub = probe.publisher(Imu, "sprung_accel")
    answers = probe.subscribe(JointState, "valve_voltage")
    client = probe.node.create_client(SetParameters, "/pi_controller/set_parameters")
    probe.spin_until(lambda: client.service_is_ready(), 20.0, "the parameter service")
    probe.wait_for_subscribers(pub)
    probe.wait_for_matched_publishers("valve_voltage")  # the answers' direction

    ref = PIDController(ControllerParams(kp=0.5, Ti=0.2), 1e-3)
    msg = Imu()
    expected = []

    def publish(k: int, a: float) -> None:
        set_stamp(msg, k * MS)
        msg.linear_acceleration.z = a
        pub.publish(msg)

    def send(k: int, a: float) -> None:
        publish(k, a)
        expected.append((k * MS, ref.update(a)))

    # samples at rest (a PI at rest stays there, the reference is fed them too) until
    # the controller's writer has matched our reader; the test's samples follow them
    k0 = prime_answers(probe, lambda k: send(k, 0.0), answers)
    del expected[:]
    for k in range(k0, k0 + 20):
        send(k, math.sin(k / 3.0))
    probe.spin_until(lambda: len(answers) >= 20, 10.0, "20 answers")

    bad = _set(probe, client, "controller.kp", -1.0)  # refused by the descriptor's range
    assert not bad.successful
    assert "controller.kp" in bad.reason and "out of range" in bad.reason, bad.reason
    bad = _set(probe, client, "controller.Ti", 0.0)  # the core's open bound (0, inf]
    assert not bad.successful
    assert "controller.Ti: 0.0 is outside (0, inf] s" in bad.reason, bad.reason
    good = _set(probe, client, "controller.kp", 2.0)
    assert good.successful, good.reason
    ref.params = ref.params.replace(kp=2.0)  # the integral carries over (bumpless)

    for k in range(k0 + 20, k0 + 40):
        send(k, math.sin(k / 3.0))
    publish(k0 + 39, 5.0)  # a repeat of stamp 39: never answered twice, never used
    # one writer, reliable, in order: once the answer to 40 is in, an answer to the
    # repeat before it would be in too
    send(k0 + 40, math.sin((k0 + 40) / 3.0))
    probe.spin_until(
        lambda: any(stamp_ns(r.msg.header.stamp) == (k0 + 40) * MS for r in answers),
        10.0, "the answer to sample 40")
    got = [(stamp_ns(r.msg.header.stamp), r.msg.effort[0]) for r in answers]
    assert [r.msg.name for r in answers[:1]] == [["servo_valve"]]
    assert got == expected
    st = probe.wait_status("pi_controller", lambda s: s.num("answered") >= k0 + 41,
                           timeout=5.0)
    assert st.num("kp") == 2.0 and st.num("rejected_samples") == 1 and "rate_hz" in st.values
    assert spawn.stop(ctrl) == 0


def test_ride_height_law_in_lockstep_equals_the_offline_core(spawn, install_exe, tmp_path):
    """controller.law pi_ride_height reads actuator_state: paired by stamp with sprung_accel.

    The plant waits for the controller's actuator_state reader; every answer
    needs both samples of its stamp, so the run equals run_closed_loop to 1e-9.
    """
    from nodes_support import describe, paper_config, run_suite
    from pneumatic_suspension_ros.model.simulate import run_closed_loop

    cfg = paper_config("case2_random_integrated", duration=0.5, mode="lockstep")
    cfg = cfg.replace(controller=cfg.controller.replace(law="pi_ride_height", height_gain=10.0,
                                                        height_Ti=10.0))
    run = run_suite(spawn, install_exe, tmp_path, cfg, "ride_height",
                    extra={"plant": ["-p", "wait_actuator_subscribers:=1"]})
    assert run.codes == {"plant": 0, "rms_metrics": 0, "pi_controller": 0,
                         "road_profile": 0}, describe(run)
    doc = run.metrics
    assert doc["complete"] and doc["missing"] == 0, describe(run)
    ref = run_closed_loop(cfg, record=False).metrics
    pi_only = run_closed_loop(cfg.replace(controller=cfg.controller.replace(law="pi")),
                              record=False).metrics
    assert ref["sprung_displacement_rms"] != pi_only["sprung_displacement_rms"]  # it matters
    for key in ("sprung_accel_rms", "sprung_displacement_rms", "suspension_travel_max",
                "actuator_force_rms", "valve_voltage_rms"):
        assert doc["metrics"][key] == pytest.approx(ref[key], rel=1e-9, abs=1e-300), key
    log = run.logs["pi_controller"]
    assert "law pi_ride_height" in log and "with actuator_state" in log
    assert "unpaired sprung_accel 0, actuator_state 0" in log, log[-2000:]
    assert f"answered {cfg.n_steps + 1} samples" in log


def test_undecodable_bytes_are_refused_and_counted(spawn, install_exe, probe):
    """sprung_accel is taken raw: bytes that are not an Imu never reach the law.

    They carry no stamp the controller could answer, so they are only counted
    (undecodable_sprung_accel) and logged once; the samples around them are
    answered as if they were not there.
    """
    from pneumatic_suspension_ros.wire import ImuEncoder

    ctrl = spawn([install_exe("pi_controller"), "--ros-args", "-p", "mode:=realtime",
                  "-p", "controller.kp:=0.5", "-p", "controller.Ti:=0.2",
                  "-p", "stale_ticks:=100000"], name="pi_controller")
    pub = probe.publisher(Imu, "sprung_accel")
    answers = probe.subscribe(JointState, "valve_voltage")
    probe.wait_for_subscribers(pub)
    probe.wait_for_matched_publishers("valve_voltage")
    enc = ImuEncoder("sprung_mass")
    ref = PIDController(ControllerParams(kp=0.5, Ti=0.2), 1e-3)
    k0 = prime_answers(probe, lambda k: pub.publish(enc.encode(0, k * MS, 0.0)), answers)
    for _ in range(k0):
        ref.update(0.0)
    good = enc.encode(0, k0 * MS, 1.0)
    pub.publish(good)
    pub.publish(b"\x00\x07" + good[2:])     # another encapsulation
    pub.publish(good[:40])                  # cut inside the body
    pub.publish(enc.encode(0, (k0 + 1) * MS, -2.0))
    probe.spin_until(lambda: len(answers) >= 2, 10.0, "the answers to the two good samples")
    got = [(stamp_ns(r.msg.header.stamp), r.msg.effort[0]) for r in answers]
    assert got == [(k0 * MS, ref.update(1.0)), ((k0 + 1) * MS, ref.update(-2.0))]
    st = probe.wait_status("pi_controller",
                           lambda s: s.values.get("undecodable_sprung_accel") == "2", 5.0)
    assert st.num("answered") == k0 + 2 and st.num("rejected_samples") == 0
    assert spawn.stop(ctrl) == 0
    assert spawn.output(ctrl).count("undecodable sample refused") == 1


def test_realtime_answers_on_sprung_accel_with_the_newest_actuator_state(spawn, install_exe,
                                                                        probe):
    """Realtime pairing (loop.pairing, newest): sample k never waits for actuator_state k.

    Without an actuator_state at most actuator_max_age_ticks old the sample is
    answered at once with the held output and counted unpaired (it does not
    feed the watchdog); with one, the law uses it, also when it is older than k.
    """
    from pneumatic_suspension_ros.model.laws import SensorReading, make_law
    from pneumatic_suspension_ros.wire import ImuEncoder
    from pneumatic_suspension_ros.wire_state import JointStateArrayEncoder

    gains = {"law": "pi_ride_height", "kp": 0.5, "Ti": 0.2, "height_gain": 10.0,
             "height_Ti": 10.0}
    ctrl = spawn([install_exe("pi_controller"), "--ros-args", "-p", "mode:=realtime",
                  *[x for k, v in gains.items() for x in ("-p", f"controller.{k}:={v}")],
                  "-p", "stale_ticks:=100000", "-p", "actuator_max_age_ticks:=3"],
                 name="pi_controller")
    accel = probe.publisher(Imu, "sprung_accel")
    actuator = probe.publisher(JointState, "actuator_state")
    answers = probe.subscribe(JointState, "valve_voltage")
    for pub in (accel, actuator):
        probe.wait_for_subscribers(pub)
    probe.wait_for_matched_publishers("valve_voltage")
    imu = ImuEncoder("sprung_mass")
    act = JointStateArrayEncoder("sprung_mass", ("suspension_actuator",), 1, 1, 1)
    law = make_law(ControllerParams(**gains), 1e-3)
    expected: list[tuple[int, float]] = []

    def sample(k: int, a: float, reading: tuple[float, float, float] | None) -> None:
        accel.publish(imu.encode(0, k * MS, a))
        u = law.output if reading is None else law.update(SensorReading(a, *reading))
        expected.append((k * MS, u))
        probe.spin_until(lambda: len(answers) >= len(expected), 10.0, f"the answer to {k}")

    def reading(k: int, values: tuple[float, float, float]) -> None:
        actuator.publish(act.encode(0, k * MS, values))
        # in the controller's reader before the next sprung_accel (another topic, no order)
        assert actuator.wait_for_all_acked(Duration(seconds=10.0)), f"reading {k} not acked"

    sample(1, 0.5, None)                    # no actuator_state yet: held (0 V), not waited for
    reading(2, (0.01, 0.1, 5.0))
    sample(2, 1.0, (0.01, 0.1, 5.0))        # its own
    sample(4, -1.0, (0.01, 0.1, 5.0))       # 2 ticks older
    sample(6, 2.0, None)                    # 4 ticks: too old, held
    reading(7, (0.02, -0.1, 1.0))
    sample(7, 0.25, (0.02, -0.1, 1.0))
    got = [(stamp_ns(r.msg.header.stamp), r.msg.effort[0]) for r in answers]
    assert [t for t, _ in got] == [t for t, _ in expected]
    assert [u for _, u in got] == pytest.approx([u for _, u in expected], rel=1e-12,
                                                abs=1e-15)
    st = probe.wait_status("pi_controller", lambda s: s.num("answered") >= 5, 5.0)
    assert st.values["pairing"] == "newest"
    assert st.num("unpaired_sprung_accel") == 2 and st.num("held_answers") == 2
    assert [st.num(f"actuator_age_{i}_ticks") for i in range(4)] == [2, 0, 1, 0]
    assert spawn.stop(ctrl) == 0
