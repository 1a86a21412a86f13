"""Fault injection into the installed pi_controller: the test process plays the rig.

Every test runs against both controllers (controller_fixture: the Python node and
ecu_controller, the C node on rcl, docs/ECU.md).

Every sample is published by an in-process probe on the test's own domain and
the controller's answers are checked against model.controller.PIDController
fed only the samples the guard should let through: bit-equal, so a single bad
sample reaching the integrator fails the test. Realtime mode (steady clock),
as on a rig.
"""

from __future__ import annotations

import math
import signal
import time

import pytest

from hil_support import ERROR, MS, OK, WARN, prime_answers, set_stamp, stamp_ns
from hil_support import CONTROLLER_EXES, controller_fixture, probe_fixture  # noqa: F401
from pneumatic_suspension_ros.model import ControllerParams, PIDController

from sensor_msgs.msg import Imu, JointState  # noqa: E402  (after hil_support's import_rclpy)

pytestmark = pytest.mark.timeout(60)

KP, TI = 2.0, 0.5
DT = 1e-3
#: priming samples (Rig.connect) are stamped this many ticks before k = 0
PRIMING = 100_000


def start_controller(spawn, install_exe, *params: str, name: str = "pi_controller",
                     controller: str = "python"):
    cmd = [str(install_exe(CONTROLLER_EXES[controller])), "--ros-args", "-p", "mode:=realtime",
           "-p", f"controller.kp:={KP}", "-p", f"controller.Ti:={TI}",
           "-p", "controller.u_min:=-10.0", "-p", "controller.u_max:=10.0"]
    for p in params:
        cmd += ["-p", p]
    return spawn(cmd, name=name)


class Rig:
    """The probe's side of the loop: sprung_accel out, valve_voltage in."""

    def __init__(self, probe) -> None:
        self.probe = probe
        self.pub = probe.publisher(Imu, "sprung_accel")
        self.answers = probe.subscribe(JointState, "valve_voltage")
        self.msg = Imu()

    def connect(self) -> None:
        self.probe.wait_for_subscribers(self.pub)
        self.probe.wait_for_matched_publishers("valve_voltage")  # the answers' direction
        # and the controller's writer matched our reader: samples at rest (a PI at rest
        # stays there: no state, no count the tests look at) stamped before the tests' k = 0
        def stamp(k: int) -> int:
            return (k - PRIMING) * MS
        prime_answers(self.probe, lambda k: self._publish(stamp(k), 0.0), self.answers,
                      stamp_of=stamp)

    def send(self, k: int, accel: float) -> None:
        self._publish(k * MS, accel)

    def _publish(self, stamp: int, accel: float) -> None:
        set_stamp(self.msg, stamp)
        self.msg.linear_acceleration.z = accel
        self.pub.publish(self.msg)

    def answer_to(self, k: int, after: int = 0, timeout: float = 5.0) -> float:
        """Wait for the answer stamped k*dt among answers[after:]; its voltage."""
        def found():
            for r in self.answers[after:]:
                if stamp_ns(r.msg.header.stamp) == k * MS:
                    return r
            return None
        return self.probe.spin_until(found, timeout, f"the answer to sample {k}").msg.effort[0]

    def ask(self, k: int, accel: float) -> float:
        before = len(self.answers)
        self.send(k, accel)
        return self.answer_to(k, before)

    def stamps(self) -> list[int]:
        return [stamp_ns(r.msg.header.stamp) for r in self.answers]


def test_non_finite_and_impossible_samples_never_reach_integrator_or_output(
        spawn, install_exe, probe, controller) -> None:
    ctrl = start_controller(spawn, install_exe, "stale_ticks:=100000", "max_abs_accel:=500.0",
                            controller=controller)
    rig = Rig(probe)
    rig.connect()
    ref = PIDController(ControllerParams(kp=KP, Ti=TI, u_min=-10.0, u_max=10.0), DT)
    stream = [0.5, 1.0, math.nan, -0.75, math.inf, 2.0, -math.inf, 1e12, 0.25, -500.001,
              500.0, -1.5, -1e300, math.nan, 0.125]
    bad = 0
    for k, a in enumerate(stream):
        got = rig.ask(k, a)
        if math.isfinite(a) and abs(a) <= 500.0:
            expected = ref.update(a)
        else:
            bad += 1
            expected = ref.output          # held: the bad sample is answered, not used
        assert got == expected, (k, a, got, expected)
        assert math.isfinite(got)
    assert len(rig.answers) == len(stream)  # each stamp answered exactly once
    assert ctrl.poll() is None, "pi_controller died"
    st = probe.wait_status(
        "pi_controller",
        lambda s: s.values.get("rejected_non_finite") == "4"
        and s.values.get("rejected_out_of_range") == "3",
        timeout=5.0, what="rejection counters 4 non-finite, 3 out of range")
    assert st.level == WARN and "reject" in st.message
    assert st.num("held_answers") == bad
    # a report later, with no new rejection, is back to OK (counts are totals)
    t = time.monotonic()
    st = probe.wait_status("pi_controller", lambda s: True, timeout=5.0, since=t + 0.01)
    assert st.level == OK and st.num("rejected") == bad


def test_duplicates_and_out_of_order_stamps_are_ignored(spawn, install_exe, probe,
                                                        controller) -> None:
    ctrl = start_controller(spawn, install_exe, "stale_ticks:=100000", controller=controller)
    rig = Rig(probe)
    rig.connect()
    ref = PIDController(ControllerParams(kp=KP, Ti=TI, u_min=-10.0, u_max=10.0), DT)
    for k in range(10):
        assert rig.ask(k, 0.1 * k) == ref.update(0.1 * k)
    for _ in range(50):                      # a burst of repeats of the newest sample
        rig.send(9, 100.0)
    for k in (3, 0, 8, 5, 7, 1):             # late deliveries of old samples
        rig.send(k, -100.0)
    # one writer, reliable, in order: once the answer to 10 is in, an answer to any
    # repeat sent before it would be in too
    assert rig.ask(10, 0.3) == ref.update(0.3)
    assert sorted(rig.stamps()) == [k * MS for k in range(11)], "a repeat was answered"
    assert ctrl.poll() is None
    st = probe.wait_status(
        "pi_controller",
        lambda s: s.values.get("rejected_duplicate") == "50"
        and s.values.get("rejected_out_of_order") == "6",
        timeout=5.0, what="50 duplicates and 6 out-of-order counted")
    # the first report to count the last of them has new rejections: WARN, not OK
    # (was `level in (OK, WARN)`, which only an ERROR could fail)
    assert st.level == WARN and "rejected" in st.message, (st.level, st.message)


STALE_TICKS = 5


def wind_up_then_fall_silent(rig: Rig, probe) -> tuple[int, float, float]:
    """300 samples (the integrator winds up), then none: (last k, its time, 0 V latency).

    Waits up to 5 s for the 0 V fail-safe command stamped after the last sample.
    """
    last_k, u, before = 0, 0.0, 0
    for k in range(300):                     # a running loop: the integrator winds up
        before = len(rig.answers)  # the probe may take the 0 V with the last answer
        u = rig.ask(k, -2.0)
        last_k = k
    t_last = next(r.t for r in rig.answers[before:] if stamp_ns(r.msg.header.stamp) == last_k * MS)
    assert u > 2.0 * KP  # the answer to the last sample: P part alone would be 4 V

    def failsafe():
        for r in rig.answers[before:]:
            if r.msg.effort[0] == 0.0 and stamp_ns(r.msg.header.stamp) > last_k * MS:
                return r
        return None
    zero = probe.spin_until(failsafe, 5.0, "a 0 V failsafe command")
    latency = zero.t - t_last
    print(f"stale -> 0 V latency: {latency * 1e3:.1f} ms (timeout {STALE_TICKS} ms)")
    return last_k, t_last, latency


def test_stale_input_goes_to_zero_volts_with_error_and_resumes_reset(
        spawn, install_exe, probe, controller) -> None:
    ctrl = start_controller(spawn, install_exe, f"stale_ticks:={STALE_TICKS}",
                            controller=controller)
    rig = Rig(probe)
    rig.connect()
    last_k, t_last, _ = wind_up_then_fall_silent(rig, probe)
    err = probe.wait_status("pi_controller", lambda s: s.level == ERROR, timeout=2.0,
                            since=t_last, what="an ERROR diagnostic for the stale input")
    assert "stale" in err.message
    assert ctrl.poll() is None

    # fresh data: the first answer is a fresh controller's first answer (integrator reset)
    fresh = PIDController(ControllerParams(kp=KP, Ti=TI, u_min=-10.0, u_max=10.0), DT)
    k = last_k + 1000
    t_back = time.monotonic()
    assert rig.ask(k, -2.0) == fresh.update(-2.0)
    # published at once on resuming (a sample later the input is stale again: none follows)
    st = probe.wait_status("pi_controller", lambda s: s.level != ERROR, timeout=3.0,
                           since=t_back, what="the diagnostic leaving ERROR")
    assert st.num("stale_events") >= 1 and st.values["failsafe"] == "False"

    # a restarted source (stamps from 0 again) is taken after the next gap
    probe.spin(0.1)
    fresh.reset()
    assert rig.ask(0, 1.0) == fresh.update(1.0)


@pytest.mark.realtime
def test_stale_input_reaches_zero_volts_within_200_ms_of_the_timeout(
        spawn, install_exe, probe, controller) -> None:
    start_controller(spawn, install_exe, f"stale_ticks:={STALE_TICKS}", controller=controller)
    rig = Rig(probe)
    rig.connect()
    _, _, latency = wind_up_then_fall_silent(rig, probe)
    assert latency < STALE_TICKS * DT + 0.2, latency


def test_saturation_with_anti_windup_is_reported(spawn, install_exe, probe, controller) -> None:
    ctrl = start_controller(spawn, install_exe, "stale_ticks:=100000",
                            "controller.u_min:=-1.0", "controller.u_max:=1.0",
                            controller=controller)
    rig = Rig(probe)
    rig.connect()
    ref = PIDController(ControllerParams(kp=KP, Ti=TI, u_min=-1.0, u_max=1.0), DT)
    for k in range(200):
        assert rig.ask(k, -5.0) == ref.update(-5.0) == 1.0
    # anti-windup: the integral did not grow while saturated, so the output turns at once
    assert rig.ask(200, 5.0) == ref.update(5.0) < 0.0
    st = probe.wait_status("pi_controller", lambda s: s.num("saturated_samples") >= 200,
                           timeout=5.0, what="saturation counted")
    assert st.level == WARN and "saturat" in st.message
    assert ctrl.poll() is None


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_final_zero_volts_on_shutdown(spawn, install_exe, probe, controller, sig) -> None:
    ctrl = start_controller(spawn, install_exe, "stale_ticks:=100000", controller=controller)
    rig = Rig(probe)
    rig.connect()
    for k in range(50):
        u = rig.ask(k, -1.0)
    assert u != 0.0
    ctrl.send_signal(sig)
    probe.spin_until(lambda: ctrl.poll() is not None, 10.0, "pi_controller to exit")
    assert ctrl.returncode == 0
    probe.spin_until(lambda: any(r.msg.effort[0] == 0.0 and stamp_ns(r.msg.header.stamp)
                                 > 49 * MS for r in rig.answers), 5.0,
                     "the 0 V command sent on shutdown")
    probe.spin(0.2)  # nothing may follow it: a window for a late one to show
    last = rig.answers[-1].msg
    assert last.effort[0] == 0.0, "the last command before exit was not 0 V"
    assert stamp_ns(last.header.stamp) > 49 * MS
    assert "0 V" in spawn.output(ctrl)
