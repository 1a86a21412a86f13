"""The plant dies mid-run (SIGKILL, realtime): the controller fails safe, the bag survives.

A realtime loop of road_profile, plant and pi_controller with bag_recorder on
the loop's topics. The plant's process group is SIGKILLed (no handler runs,
no last message is sent); the controller must command 0 V within its stale
timeout and say ERROR on /diagnostics, and the bag of the run must be
readable: closed normally by SIGINT, or SIGKILLed as well and recovered.

Transports: `udp` puts every process on UDP (nodes/dds_transport.py: with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, rmw_fastrtps ignores
FASTDDS_BUILTIN_TRANSPORTS=UDPv4 and uses shared memory anyway); `shm` leaves
the others on rmw's shared memory. The controller keeps itself off shared
memory in both: a publish towards a SIGKILLed reader blocked in the port
health check (healthy_check_timeout_ms, 1 s) and the 0 V left ~1 s late.
The trials test kills a plant stand-in ten times (benchmarks/failsafe.py,
which runs a hundred per transport).
"""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import pytest

from conftest import REPO_ROOT
from hil_support import ERROR, stamp_ns
from hil_support import CONTROLLER_EXES, controller_fixture, probe_fixture  # noqa: F401
from pneumatic_suspension_ros.bag import BagReader, Decoder
from pneumatic_suspension_ros.bag.recover import recover_bag
from pneumatic_suspension_ros.nodes.dds_transport import avoid_shared_memory
from pneumatic_suspension_ros.nodes.pi_controller import FAILSAFE_LOG_RE

from sensor_msgs.msg import Imu, JointState  # noqa: E402

pytestmark = pytest.mark.timeout(90)

CONFIG = REPO_ROOT / "config" / "rig_accel_only.yaml"
STALE_TICKS = 5
TOPICS = ["sprung_accel", "valve_voltage", "/diagnostics"]
#: how late the 0 V may leave after the stale timeout, either transport (issue 9)
SLACK_MS = 50.0
#: how often the controller repeats its 0 V while stale
REPEAT_S = 0.1


def _run(spawn, install_exe, probe, tmp_path, ros_env, transport: str = "udp",
         controller: str = "python"):
    env = dict(ros_env)
    if transport == "udp":
        avoid_shared_memory(env)
    common = ["--ros-args", "--params-file", str(CONFIG), "-p", "mode:=realtime",
              "-p", "duration:=60.0"]
    bag = tmp_path / "bag"
    topics = "[" + ",".join(f"'{t}'" for t in TOPICS) + "]"
    recorder = spawn([install_exe("bag_recorder"), "--ros-args", "-p", f"output:={bag}",
                      "-p", f"topics:={topics}", "-p", "flush_period:=0.2"],
                     name="recorder", env=env)
    # the controller runs at real-time priority, as on a rig: the bound is the
    # fail-safe's, not the time-sharing scheduler's (which another busy process sets)
    ctrl = spawn([install_exe(CONTROLLER_EXES[controller]), *common,
                  "-p", f"stale_ticks:={STALE_TICKS}",
                  "-p", f"failsafe_period:={REPEAT_S}", "-p", "sched_priority:=50"],
                 name="pi_controller", env=env)
    spawn([install_exe("road_profile"), *common], name="road_profile", env=env)
    accel = probe.subscribe(Imu, "sprung_accel")
    volts = probe.subscribe(JointState, "valve_voltage")
    # the recorder subscribes to a topic once it has seen its publisher: the controller's
    # valve_voltage now, the plant's sprung_accel before the plant starts (it waits for 3)
    probe.spin_until(lambda: probe.node.count_subscribers("/valve_voltage") >= 2, 20.0,
                     "the recorder on valve_voltage")
    # start when the controller, the probe and the recorder all listen
    plant = spawn([install_exe("plant"), *common, "-p", "wait_state_subscribers:=0",
                   "-p", "wait_accel_subscribers:=3"], name="plant", env=env)
    probe.spin_until(lambda: len(accel) >= 2000 and len(volts) >= 1000, 40.0,
                     "2 s of the running loop")
    # ... in the bag too before the kill: a sample on its way to a lagging reader when its
    # writer dies is never repaired (seen under load: the probe had sprung_accel 0..1999,
    # the recorder 0..1998, sample 1999 sent < 1 ms before the SIGKILL)
    probe.wait_status("bag_recorder", lambda s: (
        float(s.values.get("count /sprung_accel", "0")) >= 2000
        and float(s.values.get("count /valve_voltage", "0")) >= 1000), 10.0,
        what="the recorder's 2 s of the running loop")
    os.killpg(plant.pid, signal.SIGKILL)
    t_kill = time.monotonic()
    print(f"killed at wall {time.time():.6f}")
    plant.wait(5.0)
    # the controller names its fail-safe command: the stamp of its last good sample and the
    # 0 V's own. Not "the first 0 V stamped after the probe's last sample": the dead plant's
    # last samples reach the probe and the controller unevenly and are never repaired (seen
    # over shared memory: 139 ticks apart), so an earlier trip's 0 V could pass for it.
    # A 0 V received a repeat period after the kill is a repeat of the final fail-safe
    # (nothing resumes after it), so its log line is out by then, and the last such line.
    def final_failsafe():
        if not any(r.t > t_kill + REPEAT_S and r.msg.effort[0] == 0.0 for r in volts):
            return None
        found = FAILSAFE_LOG_RE.findall(spawn.output(ctrl))
        return found[-1] if found else None
    logged = probe.spin_until(final_failsafe, 5.0, "the fail-safe's log line")
    sent_ms, last_k_ns, detected_ms, zero_ns = (float(logged[0]), int(logged[1]),
                                                float(logged[2]), int(logged[3]))
    zero = probe.spin_until(
        lambda: next((r for r in volts if stamp_ns(r.msg.header.stamp) == zero_ns), None),
        5.0, f"the fail-safe 0 V (stamp {zero_ns} ns) at the probe")
    assert zero.msg.effort[0] == 0.0, zero.msg
    # the probe's own delivery is no measure (a Python executor behind two 1 kHz topics,
    # and a sample it loses from its queue is repaired only at the writer's next
    # heartbeat, up to seconds): the latency is checked in the controller's log and the bag
    print(f"plant SIGKILL: kill -> 0 V at the probe {(zero.t - t_kill) * 1e3:.1f} ms")
    # the last stale event is the plant's death (nothing resumes after it)
    found = re.findall(r"sprung_accel stale: no good sample for ([0-9.]+) ms",
                       spawn.output(ctrl))
    assert found, spawn.output(ctrl)[-2000:]
    assert abs(float(found[-1]) - detected_ms) < 0.1, (found[-1], logged)
    # the fail-safe command is stamped where the plant would be by now: its stamp says,
    # in ticks, how long after the last good sample the controller sent it
    ticks = (zero_ns - last_k_ns) // 1_000_000
    print(f"controller: 0 V sent {sent_ms} ms after its last good sample (detected at "
          f"{detected_ms} ms), stamped {ticks} ticks after it (stale timeout {STALE_TICKS} ms)")
    assert STALE_TICKS <= detected_ms <= sent_ms < STALE_TICKS + SLACK_MS, logged
    assert STALE_TICKS <= ticks <= STALE_TICKS + SLACK_MS, ticks
    # the controller lives, so the probe gets every command it sent: the answers before
    # the fail-safe answer samples up to its last good one, never a later one
    answers = [r for r in volts if r.t < zero.t and r.msg.effort[0] != 0.0]
    assert answers, "no answer before the fail-safe"
    assert stamp_ns(answers[-1].msg.header.stamp) <= last_k_ns, (answers[-1].msg, last_k_ns)
    # nothing but 0 V after the failsafe: no answer to a sample that never came
    after = [r.msg.effort[0] for r in volts if r.t >= zero.t]
    assert after and all(u == 0.0 for u in after)
    err = probe.wait_status("pi_controller", lambda s: s.level == ERROR, 3.0,
                            since=t_kill, what="ERROR from pi_controller")
    assert "stale" in err.message
    assert ctrl.poll() is None, "the controller must outlive its plant"
    probe.spin(0.6)  # > flush_period: the failsafe is on disk before any SIGKILL below
    return recorder, bag, zero_ns


def _check_bag(bag, zero_ns: int) -> None:
    reader = BagReader(bag)
    counts = reader.topic_counts()
    assert counts.get("/sprung_accel", 0) >= 2000, counts
    assert counts.get("/valve_voltage", 0) >= 1000, counts
    decoder = Decoder(reader)
    last_accel_log = None
    zero_log = None
    after_zero: list[float] = []
    for m in reader.messages(["/sprung_accel", "/valve_voltage"]):
        msg = decoder.decode(m.data, m.msgtype)
        if m.topic == "/sprung_accel":
            last_accel_log = m.log_time
        elif zero_log is not None:
            after_zero.append(msg.effort[0])
        elif stamp_ns(msg.header.stamp) == zero_ns:
            assert msg.effort[0] == 0.0, msg
            zero_log = m.log_time
    assert last_accel_log is not None and zero_log is not None, "failsafe not in the bag"
    # in the bag as on the wire: nothing but 0 V once the fail-safe was sent
    assert all(u == 0.0 for u in after_zero), after_zero[:10]
    # The recorder's receive times are no measure of the fail-safe: a dead writer's last
    # samples reach it late or never (seen: the last sprung_accel logged 1.4 s after the
    # 0 V over shared memory, whose segments outlive the writer). Printed, not asserted.
    print(f"in the bag: last sprung_accel -> 0 V {(zero_log - last_accel_log) * 1e-6:.1f} ms")


@pytest.mark.parametrize("transport", ["udp", "shm"])
def test_plant_sigkill_controller_zero_volts_and_bag_closes(spawn, install_exe, probe, controller,
                                                            tmp_path, ros_env,
                                                            transport) -> None:
    recorder, bag, zero_ns = _run(spawn, install_exe, probe, tmp_path, ros_env, transport,
                                  controller)
    assert spawn.stop(recorder) == 0
    assert (bag / "metadata.yaml").exists()
    _check_bag(bag, zero_ns)


def test_plant_sigkill_then_recorder_sigkill_bag_recovers(spawn, install_exe, probe,
                                                          tmp_path, ros_env) -> None:
    recorder, bag, zero_ns = _run(spawn, install_exe, probe, tmp_path, ros_env)
    os.killpg(recorder.pid, signal.SIGKILL)  # the rig host loses power too
    recorder.wait(5.0)
    result = recover_bag(bag)
    print(result.describe())
    assert result.messages > 3000, result.describe()
    _check_bag(bag, zero_ns)


def _bench():
    """The fail-safe benchmark's module (its trials, not its command line)."""
    from benchmarks import failsafe

    return failsafe


@pytest.mark.timeout(120)
def test_plant_standin_sigkill_ten_times_zero_volts_within_stale(install_env,
                                                                 tmp_path) -> None:
    """Ten kills of a feeder playing the plant, the recorder, a road and a probe listening.

    On the tests' default transports (the others on shared memory), where the
    1 s block was. The controller runs at sched_priority 50 as on a rig (where
    permitted), so what is measured is the middleware path, not the other
    processes' load; the UDP figures are the benchmark's.
    """
    transport = "shm"
    bench = _bench()
    got = bench.run_trials(transport, 10, tmp_path / "trials", base_env=install_env,
                           stale_ticks=STALE_TICKS, min_run_s=0.2, max_run_s=1.0,
                           extra_params=("-p", "sched_priority:=50"))
    sent = got.sent()
    print(f"{transport}: last good sample -> 0 V sent {bench.describe(sent)}; probe "
          f"{bench.describe([t.probe_ms for t in got.trials])}")
    assert len(got.trials) == 10, got.controller_log[-2000:]
    assert [t.error for t in got.trials if t.error] == [], got.controller_log[-2000:]
    assert all(STALE_TICKS <= ms <= STALE_TICKS + SLACK_MS for ms in sent), sent


@pytest.mark.parametrize("udp_env", [False, True], ids=["default", "builtin_udpv4"])
def test_controller_participant_has_no_shared_memory_transport(spawn, install_exe, ros_env, controller,
                                                               udp_env) -> None:
    """The root cause of the 1 s fail-safe: the controller must not be on shared memory.

    The tests' ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST makes rmw_fastrtps add a
    shared-memory transport whatever FASTDDS_BUILTIN_TRANSPORTS says (the
    `builtin_udpv4` case: what this file's `udp` case used to rely on). Fast
    DDS names its shared-memory threads dds.shm.<port> and dds.shm.wdog.
    """
    env = dict(ros_env)
    if udp_env:
        env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    ctrl = spawn([install_exe(CONTROLLER_EXES[controller]), "--ros-args", "--params-file",
                  str(CONFIG), "-p", "mode:=realtime"], name="pi_controller", env=env)
    spawn.wait_for_output(ctrl, "gains:", timeout=30)
    threads = sorted(p.read_text().strip() for p in Path(f"/proc/{ctrl.pid}/task").glob("*/comm"))
    dds = [t for t in threads if t.startswith("dds.")]
    assert any(t.startswith("dds.udp.") for t in dds), dds  # the names are what we think
    assert not [t for t in dds if t.startswith("dds.shm")], dds
    assert "no shared memory" in spawn.output(ctrl)
    assert spawn.stop(ctrl) == 0
