"""One commander on the valve, with a real second publisher (test/valve_intruder.py).

The intruder is a separate process, node /stray/valve_intruder, answering
every sprung_accel sample with 7.125 V (a value the controller never sends)
beside pi_controller: it races the controller for every tick. The plant must
apply only the controller's commands (lockstep: the run equals the offline
reference to 1e-9; realtime: every applied voltage in suspension_state is one
of the controller's answers), count the intruder's and say ERROR on
/diagnostics naming it. bag_player refuses to play valve_voltage beside a
publisher of it unless allow_command_topics.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hil_support import ERROR, MS, node_cmd, set_stamp
from hil_support import controller_fixture, probe_fixture  # noqa: F401
from nodes_support import describe, paper_config, run_suite
from pneumatic_suspension_ros.bag import BagReader, BagWriter
from pneumatic_suspension_ros.model.simulate import run_closed_loop

from sensor_msgs.msg import JointState  # noqa: E402  (after hil_support's import_rclpy)


pytestmark = pytest.mark.timeout(120)

HERE = Path(__file__).resolve().parent
INTRUDER = HERE / "valve_intruder.py"
SUBSCRIBER = HERE / "bag_helper_subscriber.py"
BAD_VOLTS = 7.125
INTRUDER_NAME = "/stray/valve_intruder"
JOINT_STATE = "sensor_msgs/msg/JointState"


def start_intruder(spawn, *args: str):
    proc = spawn([sys.executable, str(INTRUDER), "--voltage", str(BAD_VOLTS), *args],
                 name="valve_intruder")
    spawn.wait_for_output(proc, '"ready"', timeout=30)
    return proc


def test_lockstep_plant_obeys_only_its_commander_node_and_equals_the_reference(
        spawn, install_exe, tmp_path, controller) -> None:
    # started first: it would be heard first. The plant waits for it on suspension_state,
    # which it reads only once its sprung_accel reader matched the plant's writer and the
    # plant's valve reader acknowledged a command of its writer: the graph listing a
    # writer does not mean the plant's reader matched it, and a 0.3 s run (74-95 ms of
    # wall) ended with none of the intruder's answers heard 3 times in ~40 (they were
    # sent during the run; repaired only at its writer's 3 s heartbeat). 40 of 40 since.
    intruder = start_intruder(spawn, "--ready-reader", "/suspension_state")
    cfg = paper_config("case3_step_integrated", duration=0.3, mode="lockstep")
    run = run_suite(spawn, install_exe, tmp_path, cfg, "commander", controller=controller, extra={
        # the intruder subscribes sprung_accel too: wait for the controller as well
        "plant": ["-p", "commander_node:=pi_controller", "-p", "wait_accel_subscribers:=2",
                  "-p", "wait_state_subscribers:=2"]})
    assert spawn.stop(intruder) == 0
    assert run.codes == {"plant": 0, "rms_metrics": 0, "pi_controller": 0,
                         "road_profile": 0}, describe(run)
    sent = json.loads(spawn.output(intruder).strip().splitlines()[-1])["sent"]
    st = run.stats
    # more than the one pre-run probe command (--ready-reader): answers during the run
    assert sent > 0 and st["intruder_voltages"] > 1, (describe(run), st)
    assert st["answers_missing"] == 0 and st["rejected_voltages"] == 0
    assert st["answers_duplicate"] == 0  # the intruder's answers never reached the store
    ref = run_closed_loop(cfg, record=False).metrics
    got = run.metrics["metrics"]
    for key in ("sprung_accel_rms", "valve_voltage_rms", "actuator_force_rms"):
        assert got[key] == pytest.approx(ref[key], rel=1e-9, abs=1e-300), key
    # (the commander is "none yet" when the intruder answered sample 0 first)
    assert f"refused valve commands from {INTRUDER_NAME}: not the commander" in run.logs["plant"]


def test_plant_keeps_the_first_commander_refuses_a_later_one_and_reports_error_naming_it(
        spawn, install_exe, tmp_path, probe, controller) -> None:
    # the intruder answers from sample 1 on: the controller is heard first (the default
    # rule, commander_node empty) because in lockstep sample 1 goes out only after the
    # commander's answer to sample 0 came in; then every tick is raced by the intruder.
    # (From sample 50 it once answered none: it had 50 samples to take through
    # spin_once and its writer's match to wait for before its first answer, and the
    # 500-tick run took 0.19 s of wall at 2 630 ticks/s with idle CPUs polling.)
    # 2 000 ticks, not 500: with every match made on both sides (below), a fresh-clone CI
    # run here still had the intruder's first answer 0.33 s after the run's start, the
    # 500-tick run over 0.19 s after it, so none was heard; the plant's sprung_accel flush
    # took 0.17 s (0.03 s when it passed), so the intruder's reader had the samples late.
    # Why, not found (its end line now says when it took its first sample); a run of
    # 0.7-2.5 s of wall leaves it that time.
    # The plant starts only once both of its matches with the intruder are made on both
    # sides: sprung_accel (the plant's writer: wait_accel_subscribers 2; the intruder's
    # reader) and valve_voltage (the plant's reader: wait_valve_publishers 2; the
    # intruder's writer). The intruder subscribes suspension_state only when its two
    # sides are (--ready-reader; no command sent, it would be the first heard), and the
    # plant waits for that reader too. (With the plant's sides alone none of the 500
    # answers was heard in CI and 3 of ~25 runs here, the intruder's writer matched 0.1 ms
    # before its first answer; the late intruder above is the same symptom.)
    intruder = start_intruder(spawn, "--from-sample", "1", "--ready-reader",
                              "/suspension_state", "--no-ready-command")
    # the plant waits for the probe too (suspension_state: metrics + intruder + probe), so
    # the probe's /diagnostics reader, discovered with it, hears the plant's last word
    probe.subscribe(JointState, "suspension_state")
    cfg = paper_config("case3_step_integrated", duration=2.0, mode="lockstep")
    run = run_suite(spawn, install_exe, tmp_path, cfg, "first_heard", controller=controller, extra={
        "plant": ["-p", "wait_accel_subscribers:=2", "-p", "wait_state_subscribers:=3",
                  "-p", "wait_valve_publishers:=2"]})
    assert spawn.stop(intruder) == 0
    assert run.codes["plant"] == 0 and run.codes["rms_metrics"] == 0, describe(run)
    st = run.stats
    # (not every one of samples 1..500: the intruder's writer may match after the first)
    assert st["intruder_voltages"] > 0, (describe(run), spawn.output(intruder))
    assert st["answers_on_time"] == cfg.n_steps + 1 and st["answers_duplicate"] == 0
    ref = run_closed_loop(cfg, record=False).metrics
    got = run.metrics["metrics"]
    for key in ("sprung_accel_rms", "valve_voltage_rms", "actuator_force_rms"):
        assert got[key] == pytest.approx(ref[key], rel=1e-9, abs=1e-300), key
    # the plant's last word (delivered before it exited): ERROR naming the intruder, with
    # the run's count
    total = str(st["intruder_voltages"])
    try:
        error = probe.wait_status(
            "plant", lambda s: (s.level == ERROR and INTRUDER_NAME in s.message
                                and s.values.get("commander_refused") == total), timeout=10,
            what=f"the plant's final ERROR naming {INTRUDER_NAME}, {total} refused")
    except BaseException:
        for s in probe.statuses("plant"):
            print("plant status:", s.level, s.message, s.values.get("commander_refused"))
        raise
    assert "a second publisher on the valve: refused" in error.message
    assert "commander /pi_controller" in error.message
    assert error.values["commander"] == "/pi_controller"
    assert error.values["commander_intruder"] == INTRUDER_NAME


def test_rig_adapter_relays_only_its_commander_to_the_rig(spawn, install_exe, probe) -> None:
    """The rig path: rig_adapter valve_relay:=true (the probe plays the controller)."""
    relayed = probe.subscribe(JointState, "rig/valve_cmd")
    ctrl = probe.publisher(JointState, "valve_voltage")
    spawn(node_cmd(install_exe, "rig_adapter", "mode:=realtime", "valve_relay:=true"),
          name="rig_adapter")
    probe.wait_for_subscribers(ctrl)
    probe.wait_for_matched_publishers("rig/valve_cmd")
    # the relay's writer matched our reader too (a command relayed before is lost: VOLATILE)
    probe.wait_status("rig_adapter",
                      lambda s: float(s.values.get("readers_valve_cmd", "0")) >= 1, 20.0)
    msg = JointState(name=["valve"])

    def send(k: int) -> None:
        set_stamp(msg, k * MS)
        msg.effort = [1.5 + k]
        ctrl.publish(msg)

    send(0)  # the probe is heard first: the commander
    probe.spin_until(lambda: len(relayed) >= 1, 20, "the first relayed command")
    start_intruder(spawn, "--no-answers", "--period", "0.005")
    error = probe.wait_status(
        "rig_adapter", lambda s: s.level == ERROR and INTRUDER_NAME in s.message, timeout=30,
        what=f"a rig_adapter ERROR naming {INTRUDER_NAME}")
    assert error.values["commander"] == "/hil_probe"
    assert int(error.values["commander_refused"]) > 0
    for k in range(1, 20):
        send(k)
        probe.spin(0.002)
    probe.spin_until(lambda: len(relayed) >= 20, 20, "20 relayed commands")
    # quiet proven, not slept on: the adapter refused more of the intruder's commands
    # after ours, then relayed our marker (its writer keeps order) and nothing between
    since = time.monotonic()
    refused = max(int(s.values.get("commander_refused", "0")) for s in probe.statuses(
        "rig_adapter"))
    probe.wait_status("rig_adapter", lambda s: int(s.values.get("commander_refused", "0"))
                      > refused, timeout=20, since=since,
                      what="the intruder refused again after our commands")
    send(20)
    probe.spin_until(lambda: len(relayed) >= 21, 20, "the marker relayed")
    assert [r.msg.effort[0] for r in relayed] == [1.5 + k for k in range(21)]


def _valve_bag(path: Path, n: int = 20) -> Path:
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types
    with BagWriter(path) as w:
        w.add_topic("/valve_voltage", JOINT_STATE)
        for k in range(n):
            hdr = t["std_msgs/msg/Header"](
                stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=k * 1_000_000),
                frame_id="")
            m = t[JOINT_STATE](header=hdr, name=["valve"], position=np.zeros(0),
                               velocity=np.zeros(0), effort=np.array([float(k)]))
            w.write("/valve_voltage", bytes(ts.serialize_cdr(m, JOINT_STATE)),
                    1_000_000_000 + k * 1_000_000)
    return path


def test_bag_player_refuses_valve_voltage_beside_a_publisher_unless_allowed(
        spawn, install_exe, tmp_path) -> None:
    bag = _valve_bag(tmp_path / "valve_bag")
    # a publisher of valve_voltage in the graph is what counts (it sends nothing here, so
    # that what the subscriber below hears is the bag's)
    start_intruder(spawn, "--no-answers")
    # discovery on this loaded machine can take seconds: look long enough (it stops at once
    # when it finds the publisher)
    player = spawn([install_exe("bag_player"), bag, "--ros-args", "-p", "command_check_time:=15.0"],
                   name="player-refuses")
    assert spawn.exit_code(player, 30) == 1, spawn.output(player)
    log = spawn.output(player)
    assert "refusing to play /valve_voltage" in log and INTRUDER_NAME in log, log
    assert "allow_command_topics:=true" in log

    out = tmp_path / "heard.json"
    sub = spawn([sys.executable, str(SUBSCRIBER), str(out), f"/valve_voltage:{JOINT_STATE}:20",
                 "--timeout", "40"], name="subscriber")
    spawn.wait_for_output(sub, "subscribed", timeout=30)
    player = spawn([install_exe("bag_player"), bag, "--ros-args", "-p",
                    "allow_command_topics:=true", "-p", "wait_for_subscribers:=1"],
                   name="player-allowed")
    assert spawn.exit_code(player, 30) == 0, spawn.output(player)
    assert "played 20 messages" in spawn.output(player)
    assert spawn.exit_code(sub, 45) == 0, spawn.output(sub)
    heard = {payload for _, payload in json.loads(out.read_text())["topics"]["/valve_voltage"]}
    played = [m.data.hex() for m in BagReader(bag).messages(topics=["/valve_voltage"])]
    assert len(played) == 20 and set(played) == heard


def test_bag_player_plays_valve_voltage_when_nobody_else_publishes_it(
        spawn, install_exe, tmp_path) -> None:
    bag = _valve_bag(tmp_path / "valve_bag", n=5)
    player = spawn([install_exe("bag_player"), bag, "--ros-args", "-p",
                    "command_check_time:=0.3"], name="player-alone")
    assert spawn.exit_code(player, 30) == 0, spawn.output(player)
    assert "played 5 messages" in spawn.output(player)
