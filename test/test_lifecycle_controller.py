"""The managed controller driven through its lifecycle services, as any client would.

The test process plays the rig (an in-process probe publishes sprung_accel
and reads the valve) and is the lifecycle client (nodes/lifecycle_client.py
on the probe's node). At each step the valve is checked against the contract
(docs/NODES.md "Lifecycle"): nothing unconfigured, 0 V answers inactive, the
law from a reset state once active (bit-equal to a fresh model.controller
PIDController), 0 V within one tick of deactivate and nothing else after it,
a refused configure naming the value, an error while active ending in 0 V and
unconfigured. Realtime, with the valve on its own topic and remapped as the
rig mode runs it (valve_voltage:=/rig/valve_cmd). The controller is a
fixture: python (pi_controller, rclpy.lifecycle) and ecu (ecu_controller, the C
node on rcl_lifecycle) obey the same contract and pass the same tests.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable

import pytest

from hil_support import (CONTROLLER_EXES, MS, QOS_SAMPLES, node_cmd, prime_answers, set_stamp,
                          stamp_ns)
from hil_support import probe_fixture  # noqa: F401
from test_hil_rig import _run_suite_rig
from pneumatic_suspension_ros.model import ControllerParams, PIDController
from pneumatic_suspension_ros.model.laws import SensorReading, make_law

from lifecycle_msgs.msg import TransitionEvent  # noqa: E402  (after hil_support's importorskip)
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402

from pneumatic_suspension_ros.nodes.lifecycle_client import (  # noqa: E402
    LifecycleClient,
    LifecycleError,
)

pytestmark = pytest.mark.timeout(180)

KP, TI, DT = 2.0, 0.5, 1e-3
#: the node name every controller runs as (launch.graph.CONTROLLER_EXES: its executables)
NODE = "pi_controller"
#: the valve's topic: the simulated loop's, and the rig mode's remap (launch.graph.rig_graph)
VALVES = {"realtime": ((), "valve_voltage"),
          "rig": (("-r", "valve_voltage:=/rig/valve_cmd"), "/rig/valve_cmd")}
#: service and transition waits (the 2-core test machine is shared)
WAIT = 30.0


@pytest.fixture(params=sorted(CONTROLLER_EXES))
def controller(request) -> str:
    """python (pi_controller) or ecu (ecu_controller): run_suite's --controller."""
    return request.param


@pytest.fixture(params=sorted(VALVES))
def valve(request) -> tuple[tuple[str, ...], str]:
    return VALVES[request.param]


def fresh_pi() -> PIDController:
    return PIDController(ControllerParams(kp=KP, Ti=TI, u_min=-10.0, u_max=10.0), DT)


class Managed:
    """One managed controller process, the probe's rig side of it and its lifecycle client."""

    def __init__(self, spawn, install_exe, probe, controller, valve, *params: str) -> None:
        exe, name = CONTROLLER_EXES[controller], NODE
        remaps, self.valve_topic = valve
        self.probe = probe
        self.spawn = spawn
        self.proc = spawn(node_cmd(install_exe, exe, "mode:=realtime", "autostart:=false",
                                   f"controller.kp:={KP}", f"controller.Ti:={TI}",
                                   "controller.u_min:=-10.0", "controller.u_max:=10.0",
                                   "stale_ticks:=100000", *params, args=remaps), name=exe)
        self.name = name
        self.client = LifecycleClient(probe.node, name, probe.executor, timeout=WAIT)
        self.pub = probe.publisher(Imu, "sprung_accel")
        self.answers = probe.subscribe(JointState, self.valve_topic)
        self.events = probe.subscribe(TransitionEvent, f"/{name}/transition_event")
        self.msg = Imu()
        self.k = 0

    def state(self) -> str:
        return self.client.get_state()

    def ready(self) -> str:
        """The services answer and the transition events reach the probe; the state."""
        state = self.state()
        self.probe.wait_for_matched_publishers(f"/{self.name}/transition_event", timeout=WAIT)
        return state

    def change(self, transition: str) -> bool:
        return self.client.change_state(transition)

    def send(self, accel: float) -> int:
        """Sample self.k (stamped k ms) with `accel`; its k."""
        k = self.k
        set_stamp(self.msg, k * MS)
        self.msg.linear_acceleration.z = accel
        self.pub.publish(self.msg)
        self.k += 1
        return k

    def connect(self) -> None:
        """Both directions matched, and the valve's answers reach the probe (0 V: inactive)."""
        self.probe.wait_for_subscribers(self.pub, timeout=WAIT)
        self.probe.wait_for_matched_publishers(self.valve_topic, timeout=WAIT)
        self.k = prime_answers(self.probe, lambda k: self.send(0.0), self.answers,
                               timeout=WAIT)

    def ask(self, accel: float, send: Callable[[float], int] | None = None) -> float:
        """The answer to a sample with `accel` (sent by `send`, default self.send)."""
        before = len(self.answers)
        k = (send or self.send)(accel)
        found = self.probe.spin_until(
            lambda: next((r for r in self.answers[before:]
                          if stamp_ns(r.msg.header.stamp) == k * MS), None),
            10.0, f"the answer to sample {k}")
        return found.msg.effort[0]

    def log(self) -> str:
        return self.spawn.output(self.proc)


def test_states_drive_the_valve_deactivate_holds_zero_and_reactivate_resets(
        spawn, install_exe, probe, controller, valve) -> None:
    m = Managed(spawn, install_exe, probe, controller, valve)
    assert m.ready() == "unconfigured"
    assert probe.node.count_publishers(m.valve_topic) == 0  # unconfigured: no valve writer
    assert m.client.available_transitions() == ["configure", "shutdown"]
    assert m.change("configure") and m.state() == "inactive"
    m.connect()

    # inactive: every sample answered, 0 V only, whatever the reading
    assert [m.ask(a) for a in (3.0, -7.5, 1.0)] == [0.0, 0.0, 0.0]
    st = probe.wait_status(m.name, lambda s: s.values.get("lifecycle_state") == "inactive"
                           and s.num("inactive_answers") >= 3, timeout=5.0,
                           what="lifecycle_state inactive, 3 answers 0 V, on /diagnostics")
    assert st.level == 0 and st.message == "inactive: valve 0 V (activate to engage)"

    # active: the law from a reset state, bit-equal to a fresh PI
    assert m.change("activate") and m.state() == "active"
    ref = fresh_pi()
    for a in (1.0, 0.5, 2.0, -0.25):
        assert m.ask(a) == ref.update(a)

    # deactivate while samples stream at 1 kHz: the command after the last law answer is
    # the 0 V, sent before the service's reply (which comes by another writer, so not
    # ordered with it: within 50 ms, half the hold period), and nothing but 0 V after it
    streaming = probe.node.create_timer(0.001, lambda: m.send(1.0))
    probe.spin(0.2)
    before = len(m.answers)
    assert m.change("deactivate")
    t_reply = time.monotonic()
    probe.spin(0.2)
    probe.node.destroy_timer(streaming)
    probe.spin(0.2)
    after = m.answers[before:]
    volts = [r.msg.effort[0] for r in after]
    assert 0.0 in volts, "no 0 V after deactivate"
    first_zero = volts.index(0.0)
    assert all(v != 0.0 for v in volts[:first_zero])  # the law's answers until then
    assert all(v == 0.0 for v in volts[first_zero:]), "a non-zero command after deactivate"
    zero = after[first_zero]
    assert zero.t - t_reply < 0.05, "the 0 V came long after the transition's reply"
    if first_zero:  # stamped one tick past the last law answer (the valve's next tick)
        last = after[first_zero - 1]
        gap = stamp_ns(zero.msg.header.stamp) - stamp_ns(last.msg.header.stamp)
        assert gap >= MS and gap % MS == 0
    assert m.state() == "inactive"
    assert m.ask(5.0) == 0.0

    # held without samples: the 0 V is repeated (failsafe_period, 0.1 s)
    n = len(m.answers)
    probe.spin(0.5)
    assert len(m.answers) - n >= 2 and all(r.msg.effort[0] == 0.0 for r in m.answers[n:])

    # re-activate: control resumes from a reset state
    assert m.change("activate")
    ref = fresh_pi()
    for a in (1.0, 1.0, -3.0):
        assert m.ask(a) == ref.update(a)

    # deactivate, cleanup: back to no valve writer at all; the transitions were announced
    assert m.change("deactivate") and m.change("cleanup") and m.state() == "unconfigured"
    probe.spin_until(lambda: probe.node.count_publishers(m.valve_topic) == 0, 10.0,
                     "the valve writer gone after cleanup")
    # (the reply to cleanup can come before its transition_event reaches the probe)
    probe.spin_until(lambda: len(m.events) >= 12, 10.0, "the twelve transition events")
    goals = [e.msg.goal_state.label for e in m.events]
    assert goals == ["configuring", "inactive", "activating", "active", "deactivating",
                     "inactive", "activating", "active", "deactivating", "inactive",
                     "cleaningup", "unconfigured"]
    assert m.change("shutdown")
    assert m.spawn.exit_code(m.proc, WAIT) == 0


def test_activate_starts_from_a_law_that_heard_no_inactive_sample(
        spawn, install_exe, probe, controller) -> None:
    """Inactive, the samples are judged and watched but never reach the law: the skyhook's
    accelerometer-bias estimate, which a reset keeps (it is the sensor's), starts from the
    first active sample. After activate the answers equal a fresh law fed only the active
    samples, bit for bit (pi_controller: ControllerStep.offer(drives=False); ecu_controller:
    psr_ecu_judge). Inactive samples at 4-6 m/s^2 would leave a bias that moves them."""
    gains = {"law": "skyhook", "sky_damping": 5000.0, "force_gain": 0.001}
    m = Managed(spawn, install_exe, probe, controller, VALVES["realtime"],
                *(f"controller.{k}:={v}" for k, v in gains.items()), "actuator_pairing:=exact")
    reading = (0.002, 0.05, 30.0)  # the same actuator_state with every sample
    actuator = probe.publisher(JointState, "actuator_state", QOS_SAMPLES)
    state = JointState(name=["suspension_travel", "travel_rate", "actuator_force"],
                       position=[reading[0]], velocity=[reading[1]], effort=[reading[2]])

    def send(accel: float) -> int:
        set_stamp(state, m.k * MS)
        actuator.publish(state)
        return m.send(accel)

    assert m.ready() == "unconfigured" and m.change("configure")
    probe.wait_for_subscribers(actuator, timeout=WAIT)
    probe.wait_for_subscribers(m.pub, timeout=WAIT)
    probe.wait_for_matched_publishers(m.valve_topic, timeout=WAIT)
    m.k = prime_answers(probe, lambda k: send(4.0), m.answers, timeout=WAIT)
    assert [m.ask(a, send) for a in (4.0, 6.0, 5.0)] == [0.0, 0.0, 0.0]
    assert m.change("activate")
    ref = make_law(ControllerParams(kp=KP, Ti=TI, u_min=-10.0, u_max=10.0, **gains), DT)
    for a in (1.0, 0.5, -2.0, 3.0):
        assert m.ask(a, send) == ref.update(SensorReading(a, *reading))
    assert ref.accel_bias != 4.0 and m.change("shutdown")


def _set_double(probe, node: str, values: dict[str, float]) -> list[bool]:
    client = probe.node.create_client(SetParameters, f"/{node}/set_parameters")
    request = SetParameters.Request(parameters=[
        ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                     double_value=v))
        for name, v in values.items()])
    answer = probe.call(client, request, WAIT, f"/{node}/set_parameters' answer")
    probe.node.destroy_client(client)
    return [r.successful for r in answer.results]


def test_a_refused_configure_names_the_value_and_stays_unconfigured(
        spawn, install_exe, probe, controller) -> None:
    m = Managed(spawn, install_exe, probe, controller, VALVES["realtime"])
    assert m.ready() == "unconfigured"
    # each value is in its own range; together they are not a valve range
    assert _set_double(probe, m.name, {"controller.u_min": 0.0, "controller.u_max": 0.0}) \
        == [True, True]
    assert not m.change("configure")
    assert m.state() == "unconfigured"
    assert "configure refused: controller.u_min: 0.0 must be below u_max 0.0" in m.log()
    probe.spin(0.5)
    assert probe.node.count_publishers(m.valve_topic) == 0
    # corrected, it configures; the law has the new limits
    assert _set_double(probe, m.name, {"controller.u_min": -1.0}) == [True]
    assert m.change("configure") and m.state() == "inactive"
    st = probe.wait_status(m.name, lambda s: s.values.get("lifecycle_state") == "inactive",
                           timeout=5.0)
    assert st.num("u_min") == -1.0 and st.num("u_max") == 0.0


#: start values both controllers refuse (ControllerParams, pi_controller's NODE_PARAMS; in C
#: ecu_settings_apply and psr_ecu): no valve range, a gain out of range, a guard of 0 ticks
BAD_START = {"u_min_not_below_u_max": ("controller.u_min:=0.0", "controller.u_max:=0.0"),
             "gain_out_of_range": ("controller.kp:=-1.0",),
             "stale_ticks_0": ("stale_ticks:=0",)}
_REFERENCE: dict[str, str] = {}


def _start_line(install_exe, ros_env, exe: str, bad: tuple[str, ...]) -> str:
    """A plain run (autostart) of `exe` with `bad` given at start: exit 1, one stderr line;
    its message."""
    proc = subprocess.run(node_cmd(install_exe, exe, "mode:=realtime", *bad),
                          capture_output=True, text=True, env=ros_env, timeout=60)
    lines = [line for line in proc.stderr.splitlines() if ": error: " in line]
    assert proc.returncode == 1 and len(lines) == 1, proc.stdout + proc.stderr
    return lines[0].split(": error: ", 1)[1]


def _reference(install_exe, ros_env, case: str) -> str:
    """pi_controller's message for the case's values (the reference both are held to)."""
    if case not in _REFERENCE:
        _REFERENCE[case] = _start_line(install_exe, ros_env, "pi_controller", BAD_START[case])
    return _REFERENCE[case]


@pytest.mark.parametrize("case", sorted(BAD_START))
def test_a_bad_start_value_refuses_every_configure_with_pi_controllers_message(
        spawn, install_exe, probe, ros_env, controller, case) -> None:
    """autostart false: the node comes up unconfigured with its services answering;
    configure is refused with pi_controller's message, named in the log, again on the
    second try (the start value is not forgotten); no valve writer; shutdown exits 0."""
    message = _reference(install_exe, ros_env, case)
    assert message.startswith(BAD_START[case][0].split(":=")[0] + ": ")  # the value named
    m = Managed(spawn, install_exe, probe, controller, VALVES["realtime"], *BAD_START[case])
    assert m.ready() == "unconfigured"
    assert m.client.available_transitions() == ["configure", "shutdown"]
    def tries() -> int:  # each configure the client sent again (its answer lost) counts
        return attempt + m.client.resent.count("change_state configure")

    for attempt in (1, 2):
        assert not m.change("configure")
        assert m.state() == "unconfigured"
        probe.spin_until(lambda: m.log().count("configure refused: ") == tries(), 10.0,
                         f"refusal {attempt} in the log")
    assert m.proc.poll() is None, m.log()  # still up, for the operator to see why
    probe.spin_until(lambda: len(m.events) >= 2 * tries(), 10.0, "the transition events")
    assert [e.msg.goal_state.label for e in m.events] == ["configuring", "unconfigured"] * tries()
    assert probe.node.count_publishers(m.valve_topic) == 0
    # its state on /diagnostics (the first report a second after start: still up after it)
    st = probe.wait_status(m.name, lambda s: s.values.get("lifecycle_state") == "unconfigured",
                           timeout=5.0, what="lifecycle_state unconfigured on /diagnostics")
    assert st.level == 0, st.message
    assert m.proc.poll() is None, m.log()
    assert m.change("shutdown")
    assert m.spawn.exit_code(m.proc, WAIT) == 0, m.log()
    refusals = [line for line in m.log().splitlines() if "configure refused: " in line]
    assert [line.split("configure refused: ", 1)[1] for line in refusals] == [message] * 2
    assert all("ERROR" in line for line in refusals), refusals


@pytest.mark.parametrize("case", sorted(BAD_START))
def test_with_autostart_a_bad_start_value_exits_1_with_pi_controllers_line(
        install_exe, ros_env, controller, case) -> None:
    exe = CONTROLLER_EXES[controller]
    assert _start_line(install_exe, ros_env, exe, BAD_START[case]) \
        == _reference(install_exe, ros_env, case)


def test_a_params_file_that_cannot_be_read_is_refused_at_start_as_pi_controller_does(
        install_exe, ros_env, controller, tmp_path) -> None:
    """Before a node exists, whatever autostart says: with autostart, pi_controller's one
    line (it reads its params files first), exit 1; with autostart given false (-p, or a
    readable params file), rcl's refusal, exit 2."""
    missing = tmp_path / "missing.yaml"
    off = tmp_path / "off.yaml"
    off.write_text(f"{NODE}:\n  ros__parameters:\n    autostart: false\n")
    exe = str(install_exe(CONTROLLER_EXES[controller]))

    def start(*args: str) -> tuple[int, str]:
        proc = subprocess.run([exe, "--ros-args", *args], capture_output=True, text=True,
                              env=ros_env, timeout=60)
        lines = [line for line in proc.stderr.splitlines() if ": error: " in line]
        assert len(lines) == 1, proc.stdout + proc.stderr
        return proc.returncode, lines[0].split(": error: ", 1)[1]

    assert start("--params-file", str(missing)) == (
        1, f"config file '{missing}': cannot read: No such file or directory")
    assert start("--params-file", str(tmp_path)) == (
        1, f"config file '{tmp_path}': cannot read: Is a directory")
    for given_false in (("-p", "autostart:=false"), ("--params-file", str(off))):
        code, message = start(*given_false, "--params-file", str(missing))
        assert code == 2 and message.startswith("invalid ROS arguments: "), message
        assert str(missing) in message


def test_an_error_while_active_sends_zero_and_ends_unconfigured(
        spawn, install_exe, probe, controller) -> None:
    # a ride-height law with no valve limits: an absurd (finite) travel reading makes its
    # output infinite, which must never reach the valve
    m = Managed(spawn, install_exe, probe, controller, VALVES["realtime"],
                "controller.law:=pi_ride_height", "controller.height_gain:=1000000.0",
                "controller.u_min:=-.inf", "controller.u_max:=.inf")
    actuator = probe.publisher(JointState, "actuator_state", QOS_SAMPLES)
    state = JointState(name=["suspension_travel", "travel_rate", "actuator_force"],
                       position=[0.0], velocity=[0.0], effort=[0.0])

    def send(accel: float, travel: float = 0.0) -> None:
        set_stamp(state, m.k * MS)
        state.position = [travel]
        actuator.publish(state)
        m.send(accel)

    assert m.ready() == "unconfigured" and m.change("configure")
    probe.wait_for_subscribers(actuator, timeout=WAIT)
    m.connect()
    assert m.change("activate")
    before = len(m.answers)
    send(1.0)
    probe.spin_until(lambda: len(m.answers) > before, 10.0, "an answer while active")
    assert m.answers[-1].msg.effort[0] != 0.0
    n = len(m.answers)
    send(1.0, travel=1e308)
    probe.spin_until(lambda: any(e.msg.goal_state.label == "unconfigured" for e in m.events),
                     WAIT, "error processing to end in unconfigured")
    volts = [r.msg.effort[0] for r in m.answers[n:]]
    assert volts and all(v == 0.0 for v in volts), volts  # the fail-safe 0 V, nothing else
    goals = [e.msg.goal_state.label for e in m.events]
    assert goals[-3:] == ["deactivating", "errorprocessing", "unconfigured"]
    assert m.state() == "unconfigured"
    assert "error while active: ArithmeticError: the law's output is inf V" in m.log()
    assert m.proc.poll() is None
    # configure starts again
    assert m.change("configure") and m.state() == "inactive"


def test_run_suite_rig_engage_manual_holds_zero_until_an_operator_activates(
        spawn, install_exe, probe, tmp_path, controller) -> None:
    """run_suite.sh --rig --engage manual on the stand-in rig: the operator's procedure.

    The controller is configured and checked by run_suite, answers the rig's samples
    with 0 V until activated by hand, drives the valve once active, and after a
    deactivate sends 0 V only; run_suite ends the run as usual."""
    client = LifecycleClient(probe.node, NODE, probe.executor, timeout=WAIT)
    valve = probe.subscribe(JointState, "/rig/valve_cmd")
    marks: dict[str, int] = {}

    def operator() -> None:
        probe.spin_until(lambda: len(valve) >= 100, WAIT, "100 commands of the inactive controller")
        assert client.get_state() == "inactive"
        marks["inactive"] = len(valve)
        assert client.change_state("activate")
        marks["active"] = len(valve)
        probe.spin_until(lambda: any(r.msg.effort[0] != 0.0 for r in valve[marks["active"]:]),
                         10.0, "a command of the law")
        probe.spin(0.2)
        marks["deactivate"] = len(valve)
        assert client.change_state("deactivate") and client.get_state() == "inactive"
        probe.spin(1.0)
        marks["end"] = len(valve)

    # the run's end stays the rig's (its final sample), not the idle timeout's, however
    # slowly a busy machine runs the stand-in
    _, out = _run_suite_rig(spawn, install_exe, probe, tmp_path, "rig_accel_only.yaml",
                            duration=3.0, engage="manual", during=operator,
                            suite_args=("--rig-idle-timeout", "30"), controller=controller)
    assert "pi_controller: configured, left inactive (valve 0 V)" in out
    assert all(r.msg.effort[0] == 0.0 for r in valve[:marks["inactive"]])
    # One writer: commands arrive in the order sent, but not in order with the service's
    # reply, and a busy probe takes a backlog of them late (a law answer sent before the
    # deactivate was taken 0.36 s after its reply at load 10). The stand-in rig on a busy
    # machine leaves gaps past stale_ticks, so fail-safe 0 V commands come between law
    # answers (hundreds a run): the deactivate's 0 V is not simply the first zero. So:
    # the law's last answer was taken within the second after the reply, and everything
    # after it, to the run's end, is 0 V, while samples kept coming.
    after = valve[marks["deactivate"]:]
    law = [i for i, r in enumerate(after) if r.msg.effort[0] != 0.0]
    last = law[-1] if law else -1
    assert last < marks["end"] - marks["deactivate"], "a law answer long after deactivate"
    assert len(after) - last > 10, "too few commands after deactivate"  # samples kept coming


def test_the_lifecycle_cli_drives_the_node_and_exits_by_the_outcome(
        spawn, install_exe, probe, ros_env, controller) -> None:
    """`pneumatic-suspension lifecycle NODE ...`: what an operator types (no ros2cli here)."""
    import sys

    m = Managed(spawn, install_exe, probe, controller, VALVES["realtime"])
    assert m.ready() == "unconfigured"

    def cli(*words: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "pneumatic_suspension_ros.cli", "lifecycle",
                               m.name, *words, "--timeout", str(WAIT)], env=ros_env,
                              capture_output=True, text=True, timeout=2 * WAIT)

    done = cli("configure")
    assert (done.returncode, done.stdout) == (0, f"/{m.name}: configure done; state inactive\n")
    assert cli("get").stdout == "inactive\n"
    assert sorted(cli("list").stdout.split()) == ["activate", "cleanup", "shutdown"]
    refused = cli("deactivate")  # not a transition of inactive
    assert (refused.returncode, refused.stdout) == (
        1, f"/{m.name}: deactivate refused; state inactive\n")
    assert cli("engage").returncode == 2  # not a transition: the usage
    assert m.state() == "inactive"


def test_the_client_stops_waiting_once_the_caller_says_the_node_ended(probe) -> None:
    """LifecycleClient (run_suite's): a node that is not there is waited for until the
    timeout, naming its service; one whose process the caller saw end, not at all."""
    client = LifecycleClient(probe.node, "/no_such_node", probe.executor, timeout=0.5)
    t0 = time.monotonic()
    with pytest.raises(LifecycleError, match=r"/no_such_node/change_state: no such service "
                                             r"within 0.5 s \(is /no_such_node running\?\)"):
        client.change_state("configure")
    assert time.monotonic() - t0 >= 0.5
    asked = []

    def alive() -> bool:  # ended after the first look
        asked.append(True)
        return len(asked) < 2

    client.timeout = 60.0
    t0 = time.monotonic()
    with pytest.raises(LifecycleError, match=r"^/no_such_node ended while its lifecycle "
                                             r"service was asked$"):
        client.require("configure", "inactive", alive)
    assert len(asked) == 2 and time.monotonic() - t0 < 5.0
    client.close()
