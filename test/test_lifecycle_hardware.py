"""The managed hardware nodes (plant, road_profile, rig_adapter) through their lifecycle services.

As any client would (nodes/lifecycle_client.LifecycleClient on the probe's
node), with ros2_control's meaning of the states (docs/NODES.md "Lifecycle"):
unconfigured, no publishers; inactive, reading its inputs but not driving
(the plant does not step, the road does not advance, the rig is told
nothing but 0 V); active, running; deactivate stops before the next tick
(no sample is published after the reply: the DDS source timestamps of
everything received are before it); re-activate resumes at the sample it
stopped at; the transition_event sequence; a refused configure names the
value and leaves the node unconfigured (autostart false), or exits 1 with
one line (autostart true, a plain run); the controllers' start values:
test_lifecycle_controller.py, for both.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from hil_support import MS, node_cmd, set_stamp, stamp_ns
from hil_support import probe_fixture  # noqa: F401

from geometry_msgs.msg import PointStamped  # noqa: E402  (after hil_support's importorskip)
from lifecycle_msgs.msg import TransitionEvent  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402

from pneumatic_suspension_ros.nodes.lifecycle_client import LifecycleClient  # noqa: E402

pytestmark = pytest.mark.timeout(180)

#: service and transition waits (the 2-core test machine is shared)
WAIT = 30.0
#: the transition_event goals of configure, activate, deactivate, activate, deactivate, cleanup
CYCLE = ["configuring", "inactive", "activating", "active", "deactivating", "inactive",
         "activating", "active", "deactivating", "inactive", "cleaningup", "unconfigured"]
#: realtime, long enough never to end by itself
REALTIME = ("mode:=realtime", "duration:=60.0", "autostart:=false")


class Managed:
    """One managed node process and its lifecycle client and transition events."""

    def __init__(self, spawn, install_exe, probe, exe: str, *params: str) -> None:
        self.probe, self.spawn, self.name = probe, spawn, exe
        # the probe's endpoints before the node exists: the node learns of the event reader
        # with the service client, so its first transition_event is not sent before its
        # writer matched the reader (volatile: a sample sent before the match is lost;
        # the probe's own match, ready(), says nothing of the writer's)
        self.client = LifecycleClient(probe.node, exe, probe.executor, timeout=WAIT)
        self.events = probe.subscribe(TransitionEvent, f"/{exe}/transition_event")
        self.proc = spawn(node_cmd(install_exe, exe, *params), name=exe)

    def ready(self) -> str:
        state = self.client.get_state()
        self.probe.wait_for_matched_publishers(f"/{self.name}/transition_event", timeout=WAIT)
        return state

    def change(self, transition: str) -> bool:
        return self.client.change_state(transition)

    def deactivate(self) -> int:
        """Deactivate; the wall clock (ns) once the reply is in."""
        assert self.change("deactivate")
        return time.time_ns()

    def goals(self, count: int = 0) -> list[str]:
        """The transition events' goal states, once at least `count` arrived: the service's
        reply can reach the client before the last transition_event reaches the probe."""
        if count:
            self.probe.spin_until(lambda: len(self.events) >= count, WAIT,
                                  f"{count} transition events from /{self.name}")
        return [e.msg.goal_state.label for e in self.events]

    def log(self) -> str:
        return self.spawn.output(self.proc)


def _stopped_and_resumed(m: Managed, box: list, topic: str) -> None:
    """deactivate: nothing published after the reply, nothing more comes; activate: the
    next sample is the one after the last (no sample repeated, none skipped)."""
    probe = m.probe
    probe.spin_until(lambda: len(box) >= 200, WAIT, f"200 {topic} samples once active")
    t_reply = m.deactivate()
    probe.spin(0.3)
    n = len(box)
    late = [r for r in box if r.source_ns > t_reply]
    assert not late, f"{len(late)} {topic} samples published after the deactivate reply"
    probe.spin(0.7)
    assert len(box) == n, f"{topic} kept coming while inactive"
    assert m.client.get_state() == "inactive"
    last = max(stamp_ns(r.msg.header.stamp) for r in box)
    assert m.change("activate")
    probe.spin_until(lambda: len(box) > n + 50, WAIT, f"{topic} again once re-activated")
    resumed = [stamp_ns(r.msg.header.stamp) for r in box[n:]]
    assert resumed[0] == last + MS, "re-activated at another sample than the next"
    assert resumed == sorted(set(resumed)), "a sample repeated"


def test_plant_inactive_holds_still_active_steps_deactivate_stops_and_resumes(
        spawn, install_exe, probe) -> None:
    m = Managed(spawn, install_exe, probe, "plant", *REALTIME, "configuration:=integrated",
                "settle_time:=0.1")
    assert m.ready() == "unconfigured"
    assert probe.node.count_publishers("/sprung_accel") == 0  # not configured: no writers
    assert m.client.available_transitions() == ["configure", "shutdown"]
    accel = probe.subscribe(Imu, "sprung_accel")
    probe.subscribe(JointState, "suspension_state")
    valve = probe.publisher(JointState, "valve_voltage")  # the controller's place, silent
    road = probe.publisher(PointStamped, "road_height")

    assert m.change("configure") and m.client.get_state() == "inactive"
    probe.wait_for_matched_publishers("sprung_accel", timeout=WAIT)
    probe.wait_for_subscribers(road, timeout=WAIT)
    probe.wait_for_subscribers(valve, timeout=WAIT)
    sample = PointStamped()
    for k in range(3):  # road sample 0 is what the run waits for: it is here
        set_stamp(sample, k * MS)
        road.publish(sample)
    command = JointState(name=["servo_valve"], effort=[5.0])
    valve.publish(command)
    # inactive: subscribed and reporting, but no step, no sample, no /clock
    st = probe.wait_status("plant", lambda s: s.values.get("lifecycle_state") == "inactive",
                           WAIT, what="plant inactive on /diagnostics")
    assert st.message.startswith("inactive: not driving")
    probe.spin(0.5)
    assert accel == [], "an inactive plant stepped"

    assert m.change("activate") and m.client.get_state() == "active"
    _stopped_and_resumed(m, accel, "sprung_accel")
    assert stamp_ns(accel[0].msg.header.stamp) == 0  # the run started at sample 0

    m.deactivate()
    assert m.change("cleanup") and m.client.get_state() == "unconfigured"
    probe.spin_until(lambda: probe.node.count_publishers("/sprung_accel") == 0, WAIT,
                     "the plant's writers gone after cleanup")
    assert m.goals(len(CYCLE)) == CYCLE
    assert m.change("shutdown")
    assert m.spawn.exit_code(m.proc, WAIT) == 0, m.log()


def test_road_inactive_does_not_advance_active_publishes_deactivate_stops_and_resumes(
        spawn, install_exe, probe) -> None:
    m = Managed(spawn, install_exe, probe, "road_profile", *REALTIME)
    assert m.ready() == "unconfigured"
    assert probe.node.count_publishers("/road_height") == 0
    road = probe.subscribe(PointStamped, "road_height")
    assert m.change("configure") and m.client.get_state() == "inactive"
    probe.wait_for_matched_publishers("road_height", timeout=WAIT)
    probe.wait_status("road_profile", lambda s: s.values.get("lifecycle_state") == "inactive",
                      WAIT, what="road_profile inactive on /diagnostics")
    probe.spin(0.5)
    assert road == [], "an inactive road advanced"
    assert m.change("activate")
    _stopped_and_resumed(m, road, "road_height")
    assert stamp_ns(road[0].msg.header.stamp) == 0
    m.deactivate()
    assert m.change("cleanup") and m.client.get_state() == "unconfigured"
    assert m.goals(len(CYCLE)) == CYCLE
    assert m.change("shutdown")
    assert m.spawn.exit_code(m.proc, WAIT) == 0, m.log()


def test_rig_adapter_inactive_forwards_sensors_and_tells_the_rig_only_zero(
        spawn, install_exe, probe) -> None:
    m = Managed(spawn, install_exe, probe, "rig_adapter", *REALTIME, "valve_relay:=true")
    assert m.ready() == "unconfigured"
    accel = probe.subscribe(Imu, "sprung_accel")
    rig_valve = probe.subscribe(JointState, "rig/valve_cmd")
    imu = probe.publisher(Imu, "rig/imu")
    ctrl = probe.publisher(JointState, "valve_voltage")
    assert m.change("configure") and m.client.get_state() == "inactive"
    probe.wait_for_matched_publishers("sprung_accel", timeout=WAIT)
    probe.wait_for_matched_publishers("rig/valve_cmd", timeout=WAIT)
    probe.wait_for_subscribers(imu, timeout=WAIT)
    probe.wait_for_subscribers(ctrl, timeout=WAIT)
    reading, command = Imu(), JointState(name=["servo_valve"], effort=[3.0])
    k = 0

    def tick(volts: float) -> int:
        """Rig sample k and the controller's command for it; k."""
        nonlocal k
        set_stamp(reading, k * MS)
        reading.linear_acceleration.z = 0.5
        imu.publish(reading)
        set_stamp(command, k * MS)
        command.effort = [volts]
        ctrl.publish(command)
        k += 1
        return k - 1

    def relayed(j: int) -> float:
        found = probe.spin_until(lambda: next((r for r in rig_valve
                                               if stamp_ns(r.msg.header.stamp) == j * MS),
                                              None), 10.0, f"the rig's command {j}")
        return found.msg.effort[0]

    # inactive: the sensors are read and forwarded, the rig gets 0 V for every command
    sent = [tick(3.0) for _ in range(20)]
    probe.spin_until(lambda: len(accel) >= 10, WAIT, "sprung_accel forwarded while inactive")
    assert [relayed(j) for j in sent[-5:]] == [0.0] * 5
    assert all(r.msg.effort[0] == 0.0 for r in rig_valve)

    assert m.change("activate")
    assert relayed(tick(3.0)) == 3.0
    before = len(rig_valve)
    m.deactivate()
    zero = probe.spin_until(lambda: next((r for r in rig_valve[before:]
                                          if r.msg.effort[0] == 0.0), None), 5.0,
                            "the 0 V of deactivate")
    assert stamp_ns(zero.msg.header.stamp) > (k - 1) * MS  # past the last command
    assert relayed(tick(3.0)) == 0.0
    assert m.change("activate") and relayed(tick(-2.0)) == -2.0
    m.deactivate()
    assert m.change("cleanup")
    assert m.goals(len(CYCLE)) == CYCLE
    assert m.change("shutdown")
    assert m.spawn.exit_code(m.proc, WAIT) == 0, m.log()


REFUSED = {"plant": ("clock_every:=0", "clock_every: 0"),
           "road_profile": ("lookahead:=-1.0", "lookahead: -1.0"),
           "rig_adapter": ("stale_timeout:=0.0", "stale_timeout: 0.0")}


@pytest.mark.parametrize("exe", sorted(REFUSED))
def test_a_bad_start_value_refuses_configure_naming_it_and_stays_unconfigured(
        spawn, install_exe, probe, exe: str) -> None:
    bad, named = REFUSED[exe]
    m = Managed(spawn, install_exe, probe, exe, "mode:=realtime", "autostart:=false", bad)
    assert m.ready() == "unconfigured"
    assert not m.change("configure")
    assert m.client.get_state() == "unconfigured"
    assert m.proc.poll() is None  # still up, for the operator to see why
    probe.spin_until(lambda: f"configure refused: {named}" in m.log(), 10.0,
                     "the refusal in the log")
    # (each configure the client sent again, its answer lost, was refused again)
    tries = 1 + m.client.resent.count("change_state configure")
    assert m.goals(2 * tries) == ["configuring", "unconfigured"] * tries
    assert m.change("shutdown")
    assert m.spawn.exit_code(m.proc, WAIT) == 0


@pytest.mark.parametrize("exe", sorted(REFUSED))
def test_with_autostart_a_bad_start_value_still_exits_1_with_one_line(
        spawn, install_exe, exe: str) -> None:
    bad, named = REFUSED[exe]
    proc = spawn(node_cmd(install_exe, exe, "mode:=realtime", bad), name=exe)
    assert spawn.exit_code(proc, WAIT) == 1
    errors = [line for line in spawn.output(proc).splitlines() if ": error: " in line]
    assert len(errors) == 1 and named in errors[0], spawn.output(proc)


def test_a_plant_error_while_active_goes_through_error_processing_and_exits_1(
        spawn, install_exe, probe) -> None:
    """A collapsed bellows (tiny Vb0, a 0.3 m road step) diverges the active plant: it
    holds (no step), deactivating -> errorprocessing -> unconfigured, then exits 1."""
    m = Managed(spawn, install_exe, probe, "plant", "mode:=lockstep", "autostart:=false",
                "configuration:=pneumatic", "duration:=1.0", "air_spring.Vb0:=0.0001")
    assert m.ready() == "unconfigured"
    probe.subscribe(JointState, "suspension_state")
    road = probe.publisher(PointStamped, "road_height")
    assert m.change("configure") and m.change("activate")
    probe.wait_for_subscribers(road, timeout=WAIT)
    sample = PointStamped()
    for k in range(1001):
        set_stamp(sample, k * MS)
        sample.point.z = 0.3 if k >= 10 else 0.0
        road.publish(sample)
    assert m.spawn.exit_code(m.proc, WAIT) == 1, m.log()
    probe.spin_until(lambda: m.goals()[-3:] == ["deactivating", "errorprocessing",
                                                "unconfigured"], 10.0,
                     "deactivating, errorprocessing, unconfigured")
    assert m.goals() == ["configuring", "inactive", "activating", "active", "deactivating",
                         "errorprocessing", "unconfigured"]
    log = m.log()
    assert "plant diverged at sample" in log and "error processing (diverged:" in log


#: in a process of its own (rclpy's default context): a rig adapter whose relay to the rig
#: raises while active, as a middleware that fails a write would
RELAY_FAULT = r"""
import rclpy
from sensor_msgs.msg import JointState
from pneumatic_suspension_ros.nodes.rig_adapter import RigAdapterNode

rclpy.init(args=["rig_adapter", "--ros-args", "-p", "mode:=realtime", "-p",
                 "duration:=60.0", "-p", "autostart:=false", "-p", "valve_relay:=true"])
node = RigAdapterNode()
node.trigger_configure()
node.trigger_activate()
print("state", node.hw.state, flush=True)
real = node.pub_valve.publish
sent = []

def publish(msg):
    if msg.effort[0] != 0.0:
        raise RuntimeError("rig link down")
    sent.append(msg.effort[0])
    real(msg)

node.pub_valve.publish = publish
command = JointState(name=["servo_valve"], effort=[2.5])
command.header.stamp.nanosec = 5_000_000
node._on_valve(command, None)
print("state", node.hw.state, "relayed", node.relayed, flush=True)
print("zeros", len(sent), "others", sum(v != 0.0 for v in sent), flush=True)
node._on_valve(command, None)  # not active: the rig is told 0 V, never the command
print("after", len(sent), "others", sum(v != 0.0 for v in sent), flush=True)
"""


def test_rig_adapter_an_error_while_active_sends_zero_and_ends_unconfigured(ros_env) -> None:
    """A relay that raises while active: the fail-safe 0 V to the rig, then deactivate ->
    error processing -> unconfigured (issue 20: an error while active), the reason logged."""
    done = subprocess.run([sys.executable, "-c", RELAY_FAULT], env=ros_env, text=True,
                          capture_output=True, timeout=60)
    out = done.stdout + done.stderr
    assert done.returncode == 0, out
    assert "state active\n" in out
    # the failed write was not counted; 0 V went out (deactivate's, error processing's)
    assert "state unconfigured relayed 0\n" in out, out
    zeros = int(out.split("zeros ")[1].split()[0])
    assert zeros >= 1 and "others 0\n" in out, out
    assert f"after {zeros + 1} others 0\n" in out, out
    assert "valve relay failed: RuntimeError: rig link down" in out
    assert "error processing (valve relay: RuntimeError: rig link down): not driving" in out
