"""Replays of a recorded live run into the suite's nodes reproduce the run.

The module records one short lockstep run of the real suite (road_profile,
plant, pi_controller, rms_metrics; paper case 3, I-Pn) with bag_recorder; each
test plays parts of that bag into fresh nodes with bag_player:

1. sprung_accel -> pi_controller: the same valve voltages, bit for bit;
2. suspension_state -> rms_metrics: the same metrics as the live run (and the
   report computed from the bag agrees);
3. road_height + valve_voltage -> plant: the same samples as the live plant.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import INSTALL_SHARE_DIR, install_exe as installed_exe
from rosbags.typesys import Stores, get_typestore

from pneumatic_suspension_ros import report
from pneumatic_suspension_ros.bag import BagReader

TS = get_typestore(Stores.ROS2_JAZZY)
DURATION = 0.8  # the step comes at 0.5 s
N_SAMPLES = round(DURATION / 1e-3) + 1
SUITE_TOPICS = ("road_height", "sprung_accel", "sprung_displacement", "air_spring_pressure",
                "suspension_state", "valve_voltage")


def config() -> Path:
    return INSTALL_SHARE_DIR / "config" / "case3_step_integrated.yaml"


def node(spawn, install_exe, name: str, *params: str, label: str | None = None):
    cmd = [install_exe(name), "--ros-args", "--params-file", config(),
           "-p", f"duration:={DURATION}", *params]
    return spawn(cmd, name=label or name)


def recorder(spawn, install_exe, bag: Path, topics, label: str):
    """A bag_recorder, not waited for: the caller starts its nodes meanwhile, then waits
    (recorder_ready) for it to record and to have subscribed to what it must not miss."""
    listed = ", ".join(f"'{t}'" for t in topics)
    return spawn([install_exe("bag_recorder"), "--ros-args", "-p", f"output:={bag}",
                  "-p", f"topics:=[{listed}]", "-p", "custom_data:=['case=step', "
                  "'configuration=integrated']"], name=label)


def recorder_ready(spawn, rec, *topics: str) -> None:
    spawn.wait_for_output(rec, "recording to", timeout=30)
    for topic in topics:
        spawn.wait_for_output(rec, f"subscribed to /{topic}", timeout=30)


def record_live_run(spawn, install_exe, tmp_path: Path) -> tuple[Path, dict]:
    bag = tmp_path / "live"
    summary = tmp_path / "live_metrics.json"
    rec = recorder(spawn, install_exe, bag, SUITE_TOPICS, "recorder-live")
    pi = node(spawn, install_exe, "pi_controller")
    metrics = node(spawn, install_exe, "rms_metrics", "-p", f"summary_path:={summary}")
    road = node(spawn, install_exe, "road_profile", "-p", "wait_subscribers:=2")
    recorder_ready(spawn, rec, "road_height", "valve_voltage")
    # the plant starts only when its writers matched the recorder's readers (and
    # pi_controller's and rms_metrics'), so the bag holds every sample of the run: the
    # recorder's "subscribed" lines say only that its readers exist (without waiting on
    # sprung_displacement and air_spring_pressure a bag once held 716 of 801 samples)
    plant = node(spawn, install_exe, "plant", "-p", "wait_state_subscribers:=2",
                 "-p", "wait_accel_subscribers:=2", "-p", "wait_displacement_subscribers:=1",
                 "-p", "wait_pressure_subscribers:=1")
    assert spawn.exit_code(plant, 40) == 0, spawn.output(plant)
    assert spawn.exit_code(metrics, 20) == 0, spawn.output(metrics)
    assert spawn.exit_code(road, 20) == 0, spawn.output(road)
    assert spawn.stop(pi) == 0
    assert spawn.stop(rec) == 0
    counts = BagReader(bag).topic_counts()
    for topic in SUITE_TOPICS:
        assert counts[f"/{topic}"] >= N_SAMPLES, (topic, counts)
    return bag, json.loads(summary.read_text())


@pytest.fixture(scope="module")
def live_run(module_spawn, tmp_path_factory) -> tuple[Path, dict]:
    """The recorded live run every test replays (read only): its bag and metrics."""
    return record_live_run(module_spawn, installed_exe, tmp_path_factory.mktemp("live"))


def by_stamp(bag: Path, topic: str, value) -> dict[int, object]:
    out = {}
    for m in BagReader(bag).messages(topics=[topic]):
        msg = TS.deserialize_cdr(m.data, m.msgtype)
        out[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = value(msg)
    return out


def play(spawn, install_exe, bag: Path, topics, *params: str) -> None:
    listed = ", ".join(f"'{t}'" for t in topics)
    player = spawn([install_exe("bag_player"), bag, "--ros-args", "-p", f"topics:=[{listed}]",
                    "-p", "wait_for_subscribers:=1", *params], name="player")
    assert spawn.exit_code(player, 40) == 0, spawn.output(player)


@pytest.mark.timeout(120)
def test_replayed_sprung_accel_gives_the_recorded_valve_voltages(spawn, install_exe, live_run, tmp_path):
    live, _ = live_run
    out = tmp_path / "replayed_valve"
    rec = recorder(spawn, install_exe, out, ["valve_voltage"], "recorder-replay")
    pi = node(spawn, install_exe, "pi_controller", label="pi_controller-replay")
    recorder_ready(spawn, rec, "valve_voltage")
    play(spawn, install_exe, live, ["/sprung_accel"], "-p", "rate:=2.0")
    assert spawn.stop(pi) == 0
    assert spawn.stop(rec) == 0

    def effort(m):
        return m.effort[0]

    # the samples' answers; not the controllers' final 0 V on shutdown, which answers no
    # sample and is stamped a tick past the last one (docs/HIL.md)
    last = (N_SAMPLES - 1) * 1_000_000
    recorded = {t: u for t, u in by_stamp(live, "/valve_voltage", effort).items() if t <= last}
    replayed = {t: u for t, u in by_stamp(out, "/valve_voltage", effort).items() if t <= last}
    assert len(recorded) == N_SAMPLES
    assert replayed == recorded  # exactly, sample by sample
    assert any(v != 0.0 for v in replayed.values())


@pytest.mark.timeout(120)
def test_replayed_state_gives_the_live_metrics(spawn, install_exe, live_run, tmp_path):
    live, live_summary = live_run
    replay_summary = tmp_path / "replay_metrics.json"
    metrics = node(spawn, install_exe, "rms_metrics", "-p", f"summary_path:={replay_summary}",
                   label="rms_metrics-replay")
    play(spawn, install_exe, live, ["/suspension_state"], "-p", "rate:=2.0")
    assert spawn.exit_code(metrics, 30) == 0, spawn.output(metrics)
    replayed = json.loads(replay_summary.read_text())
    assert replayed["complete"] and replayed["missing"] == 0
    assert replayed["metrics"] == live_summary["metrics"]

    # and the report computed from the bag: the same table
    run = report.load_run(live)
    assert run.label == "step I-Pn"
    for key, value in live_summary["metrics"].items():
        assert run.metrics[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    expected = report.markdown_table([report.RunData(
        label=run.label, bag=live, t=run.t, series=run.series,
        metrics=live_summary["metrics"])])
    assert report.markdown_table([run]) == expected


@pytest.mark.timeout(120)
def test_replayed_road_and_valve_drive_the_plant_like_live(spawn, install_exe, live_run, tmp_path):
    live, _ = live_run
    out = tmp_path / "replayed_plant"
    rec = recorder(spawn, install_exe, out, ["suspension_state", "sprung_accel"],
                   "recorder-replay")
    plant = node(spawn, install_exe, "plant", "-p", "wait_state_subscribers:=1",
                 "-p", "wait_accel_subscribers:=1", label="plant-replay")
    recorder_ready(spawn, rec, "suspension_state", "sprung_accel")
    play(spawn, install_exe, live, ["/road_height", "/valve_voltage"])
    assert spawn.exit_code(plant, 40) == 0, spawn.output(plant)
    assert spawn.stop(rec) == 0

    def positions(m):
        return (tuple(m.name), tuple(m.position))

    recorded = by_stamp(live, "/suspension_state", positions)
    replayed = by_stamp(out, "/suspension_state", positions)
    assert len(replayed) == N_SAMPLES
    assert replayed == recorded  # every PlantSample field of every sample, exactly
