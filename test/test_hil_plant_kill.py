"""The plant dies mid-run (SIGKILL, realtime): the controller fails safe, the bag survives.

A realtime loop of road_profile, plant and pi_controller with bag_recorder on
the loop's topics. The plant's process group is SIGKILLed (no handler runs,
no last message is sent); the controller must command 0 V within its stale
timeout and say ERROR on /diagnostics, and the bag of the run must be
readable: closed normally by SIGINT, or SIGKILLed as well and recovered.

Transport: UDPv4, as between a controller and a rig on two hosts. With Fast
DDS's default shared-memory transport on one host, a publish towards a
SIGKILLed reader can block in the SHM port health check for its timeout
(healthy_check_timeout_ms, 1 s by default): measured, the 0 V then leaves up
to ~1 s late in about one run of ten. The `shm` case checks the fail-safe
still happens within that bound (docs/HIL.md).
"""

from __future__ import annotations

import os
import re
import signal
import time

import pytest

from conftest import REPO_ROOT
from hil_support import ERROR, stamp_ns
from hil_support import probe_fixture  # noqa: F401
from pneumatic_suspension_ros.bag import BagReader, Decoder
from pneumatic_suspension_ros.bag.recover import recover_bag

from sensor_msgs.msg import Imu, JointState  # noqa: E402

pytestmark = pytest.mark.timeout(90)

CONFIG = REPO_ROOT / "config" / "rig_default.yaml"
STALE_TICKS = 5
TOPICS = ["sprung_accel", "valve_voltage", "/diagnostics"]
#: how late the 0 V may leave, after the stale timeout, per transport
SLACK_MS = {"udp": 50.0, "shm": 1500.0}


def _run(spawn, install_exe, probe, tmp_path, ros_env, transport: str = "udp"):
    env = dict(ros_env)
    if transport == "udp":
        env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    common = ["--ros-args", "--params-file", str(CONFIG), "-p", "mode:=realtime",
              "-p", "duration:=60.0"]
    bag = tmp_path / "bag"
    topics = "[" + ",".join(f"'{t}'" for t in TOPICS) + "]"
    recorder = spawn([install_exe("bag_recorder"), "--ros-args", "-p", f"output:={bag}",
                      "-p", f"topics:={topics}", "-p", "flush_period:=0.2"],
                     name="recorder", env=env)
    ctrl = spawn([install_exe("pi_controller"), *common, "-p", f"stale_ticks:={STALE_TICKS}"],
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
    os.killpg(plant.pid, signal.SIGKILL)
    t_kill = time.monotonic()
    print(f"killed at wall {time.time():.6f}")
    plant.wait(5.0)
    probe.spin(0.5)
    last_accel = accel[-1]
    last_k_ns = stamp_ns(last_accel.msg.header.stamp)

    def failsafe():
        for r in volts:
            if r.msg.effort[0] == 0.0 and stamp_ns(r.msg.header.stamp) > last_k_ns:
                return r
        return None
    zero = probe.spin_until(failsafe, 5.0, "0 V after the plant died")
    # the probe's own delivery is no measure (a Python executor behind two 1 kHz topics,
    # and a sample it loses from its queue is repaired only at the writer's next
    # heartbeat, up to seconds): the latency is checked in the controller's log and the bag
    print(f"plant SIGKILL: kill -> 0 V at the probe {(zero.t - t_kill) * 1e3:.1f} ms")
    # the last stale event is the plant's death (nothing resumes after it)
    found = re.findall(r"sprung_accel stale: no good sample for ([0-9.]+) ms",
                       spawn.output(ctrl))
    assert found, spawn.output(ctrl)[-2000:]
    detected_ms = float(found[-1])
    # the fail-safe command is stamped where the plant would be by now: its stamp says,
    # in ticks, how long after the last sample the controller sent it
    ticks = (stamp_ns(zero.msg.header.stamp) - last_k_ns) // 1_000_000
    print(f"controller: 0 V sent {detected_ms} ms after its last good sample, stamped "
          f"{ticks} ticks after it (stale timeout {STALE_TICKS} ms)")
    assert STALE_TICKS <= detected_ms < STALE_TICKS + SLACK_MS[transport]
    assert STALE_TICKS <= ticks <= STALE_TICKS + SLACK_MS[transport]
    # nothing but 0 V after the failsafe: no answer to a sample that never came
    after = [r.msg.effort[0] for r in volts if r.t >= zero.t]
    assert after and all(u == 0.0 for u in after)
    err = probe.wait_status("pi_controller", lambda s: s.level == ERROR, 3.0,
                            since=last_accel.t, what="ERROR from pi_controller")
    assert "stale" in err.message
    assert ctrl.poll() is None, "the controller must outlive its plant"
    probe.spin(0.6)  # > flush_period: the failsafe is on disk before any SIGKILL below
    return recorder, bag, last_k_ns


def _check_bag(bag, last_k_ns: int) -> None:
    reader = BagReader(bag)
    counts = reader.topic_counts()
    assert counts.get("/sprung_accel", 0) >= 2000, counts
    assert counts.get("/valve_voltage", 0) >= 1000, counts
    decoder = Decoder(reader)
    last_accel_log = None
    zero_log = None
    for m in reader.messages(["/sprung_accel", "/valve_voltage"]):
        msg = decoder.decode(m.data, m.msgtype)
        if m.topic == "/sprung_accel":
            last_accel_log = m.log_time
        elif zero_log is None and msg.effort[0] == 0.0 \
                and stamp_ns(msg.header.stamp) > last_k_ns:
            zero_log = m.log_time
    assert last_accel_log is not None and zero_log is not None, "failsafe not in the bag"
    gap_ms = (zero_log - last_accel_log) * 1e-6
    print(f"in the bag: last sprung_accel -> 0 V {gap_ms:.1f} ms")
    # the recorder's receive time: a sample it lost is repaired at the writer's next
    # heartbeat, so this is checked loosely (typically 6-8 ms, see the printout)
    assert 0 < gap_ms < STALE_TICKS + 1500


@pytest.mark.parametrize("transport", ["udp", "shm"])
def test_plant_sigkill_controller_zero_volts_and_bag_closes(spawn, install_exe, probe,
                                                            tmp_path, ros_env,
                                                            transport) -> None:
    recorder, bag, last_k_ns = _run(spawn, install_exe, probe, tmp_path, ros_env, transport)
    assert spawn.stop(recorder) == 0
    assert (bag / "metadata.yaml").exists()
    _check_bag(bag, last_k_ns)


def test_plant_sigkill_then_recorder_sigkill_bag_recovers(spawn, install_exe, probe,
                                                          tmp_path, ros_env) -> None:
    recorder, bag, last_k_ns = _run(spawn, install_exe, probe, tmp_path, ros_env)
    os.killpg(recorder.pid, signal.SIGKILL)  # the rig host loses power too
    recorder.wait(5.0)
    result = recover_bag(bag)
    print(result.describe())
    assert result.messages > 3000, result.describe()
    _check_bag(bag, last_k_ns)
