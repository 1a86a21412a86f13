"""scripts/run_suite.sh, the user's way in: a lockstep run end to end, and Ctrl-C.

- a short run of paper case 3 (I-Pn, lockstep, recorded) exits 0, prints the
  metrics table, writes metrics equal to the offline reference loop and a bag
  holding every sample of every recorded 1 kHz topic;
- SIGINT (Ctrl-C) in the middle of a run stops every node, leaves no process
  of the run behind and still leaves a readable bag and the partial metrics;
- every run folder keeps the effective params.yaml the nodes ran with:
  `pneumatic-suspension simulate --params <run>/params.yaml` reproduces a
  lockstep run's metrics bit for bit (the same run as the first test: one run,
  two tests);
- a 30 s realtime random run with the defaults (the d = 1 rig law) stays
  bounded (slow: over 40 s of wall time).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

import pytest
import yaml

from conftest import REPO_ROOT, exited, wait_until
from hil_support import probe_fixture  # noqa: F401
from nodes_support import paper_config
from rosbags.typesys import Stores, get_typestore

from pneumatic_suspension_ros import cli
from pneumatic_suspension_ros.bag import BagReader
from pneumatic_suspension_ros.model.config_io import load_suite_config
from pneumatic_suspension_ros.model.simulate import run_closed_loop

pytestmark = pytest.mark.timeout(180)

TS = get_typestore(Stores.ROS2_JAZZY)
SCRIPT = REPO_ROOT / "scripts" / "run_suite.sh"
#: the default bag's per-tick topics (launch.graph.recorded_topics); --record-all adds these
SAMPLE_TOPICS = ("/road_height", "/sprung_accel", "/suspension_state", "/valve_voltage")
REPEATING_TOPICS = ("/sprung_displacement", "/air_spring_pressure", "/actuator_state")


def domain_processes(env: dict[str, str]) -> list[str]:
    """Processes (other than this one) on the test's ROS domain: the script's nodes.

    One whose environment cannot be read counts when it runs this repository's code:
    an unreadable node is never "no node left behind"."""
    tag = f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}".encode()
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit() or int(proc.name) == os.getpid():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(
                errors="replace")
            try:
                environ = (proc / "environ").read_bytes()
            except PermissionError:
                if str(REPO_ROOT) in cmdline:
                    found.append(f"{cmdline} (pid {proc.name}: environment unreadable)")
                continue
        except (FileNotFoundError, ProcessLookupError):  # gone meanwhile
            continue
        if tag in environ.split(b"\0"):
            found.append(cmdline)
    return found


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def run_folder(out: Path) -> Path:
    (run,) = list(out.iterdir())
    return run


@pytest.fixture(scope="module")
def lockstep_run(module_spawn, tmp_path_factory):
    """One recorded lockstep run of case 3 (1 s), read by two tests: (exit, output, folder, env)."""
    out = tmp_path_factory.mktemp("lockstep") / "runs"
    suite = module_spawn(["bash", SCRIPT, "--case", "step", "--config", "integrated", "--mode",
                          "lockstep", "--duration", "1.0", "--out", out], name="run_suite")
    code = suite.wait(150)
    return code, module_spawn.output(suite), out, module_spawn.env


def test_lockstep_run_records_and_matches_the_reference(lockstep_run):
    code, text, out, env = lockstep_run
    assert code == 0, text[-4000:]
    assert "| case3_step_integrated |" in text  # the metrics table
    assert not domain_processes(env), "nodes left behind"
    run = run_folder(out)
    assert run.name.endswith("_step_integrated_lockstep"), run.name
    doc = json.loads((run / "metrics.json").read_text())
    assert doc["complete"] and doc["missing"] == 0 and doc["samples"] == 1001
    ref = run_closed_loop(paper_config("case3_step_integrated", duration=1.0,
                                       mode="lockstep"), record=False).metrics
    for key in ("sprung_accel_rms", "sprung_accel_max", "sprung_displacement_rms",
                "sprung_displacement_max", "valve_voltage_rms", "actuator_force_rms"):
        assert doc["metrics"][key] == ref[key], (key, doc["metrics"][key], ref[key])
    reader = BagReader(run / "bag")
    want = [k * 1_000_000 for k in range(1001)]
    for topic in SAMPLE_TOPICS:  # every sample, in order, once (+ the final 0 V command)
        stamps = [stamp_ns(TS.deserialize_cdr(m.data, m.msgtype).header.stamp)
                  for m in reader.messages(topics=[topic])]
        assert stamps[:1001] == want, (topic, len(stamps), stamps[:3])
        assert len(stamps) == 1001 or (topic == "/valve_voltage" and len(stamps) <= 1003), \
            (topic, len(stamps), stamps[1001:])
    assert not set(REPEATING_TOPICS) & set(reader.topic_counts()), reader.topic_counts()
    for log in ("plant", "pi_controller", "road_profile", "rms_metrics", "bag_recorder"):
        assert (run / f"{log}.log").exists(), log


def test_engage_auto_configures_all_then_plant_controller_road_and_the_controller_off_first(
        lockstep_run):
    """run_suite's bring-up order, from its own lines (each transition is waited for before
    the next is asked) and the nodes' logs: every managed node configured and checked
    inactive as it starts, then the plant (hardware) activated, then the controller, then
    the road (the excitation: the plant waits for its sample 0, so the controller is on
    before the first sample, and the run above is the offline core's bit for bit); at the
    end the controller is deactivated first."""
    code, text, out, _ = lockstep_run
    assert code == 0, text[-4000:]
    lines = [line.removeprefix("run_suite: ") for line in text.splitlines()
             if line.startswith("run_suite: ") and (": configured" in line or ": activated"
                                                     in line or ": deactivated" in line)]
    assert lines == ["pi_controller: configured, checked inactive",
                     "road_profile: configured, checked inactive",
                     "plant: configured, checked inactive",
                     "plant: activated", "pi_controller: activated", "road_profile: activated",
                     "pi_controller: deactivated (not driving) before the nodes stop"], lines
    run = run_folder(out)
    for node in ("plant", "road_profile"):
        log = (run / f"{node}.log").read_text()
        assert log.index("configured, inactive") < log.index("active: running"), node
    ctrl = (run / "pi_controller.log").read_text()
    assert ctrl.index("active: the law drives") < ctrl.index("inactive: valve 0 V, held")


def test_ctrl_c_stops_every_node_and_keeps_the_bag(spawn, ros_env, probe, tmp_path):
    out = tmp_path / "runs"
    suite = spawn(["bash", SCRIPT, "--case", "random", "--config", "integrated", "--mode",
                   "realtime", "--duration", "60", "--out", out, "--record-all"],
                  name="run_suite")

    def recorder_ready() -> bool:
        logs = list(out.glob("*/bag_recorder.log"))
        return bool(logs) and "subscribed to /suspension_state" in logs[0].read_text(
            errors="replace")

    wait_until(recorder_ready, 60, "the recorder subscribed to /suspension_state",
               abort=exited(suite, lambda: spawn.output(suite)))
    # a couple of thousand realtime ticks, as the plant's own 1 Hz report counts them
    # (the plant's first reports, while it is still unconfigured, have no count)
    probe.wait_status("plant", lambda s: s.num("sample", missing=0.0) >= 2000, timeout=60,
                      what="the plant past sample 2000")
    os.killpg(suite.pid, signal.SIGINT)  # what Ctrl-C in a terminal sends
    code = suite.wait(60)
    text = spawn.output(suite)
    assert code == 130, text[-3000:]
    assert "interrupted, stopping the nodes" in text
    assert not domain_processes(ros_env), "nodes left behind"
    run = run_folder(out)
    bag = BagReader(run / "bag")
    counts = bag.topic_counts()
    assert counts.get("/sprung_accel", 0) > 1000, counts
    for topic in REPEATING_TOPICS:  # --record-all (the realtime law reads actuator_state)
        assert counts.get(topic, 0) > 1000, (topic, counts)
    doc = json.loads((run / "metrics.json").read_text())
    assert not doc["complete"] and doc["samples"] > 1000



METRIC_KEYS = ("sprung_accel_rms", "sprung_accel_max", "sprung_displacement_rms",
               "sprung_displacement_max", "valve_voltage_rms", "actuator_force_rms")


def test_the_run_folder_params_file_is_the_runs_offline_prediction(lockstep_run, tmp_path):
    code, text, out, _ = lockstep_run
    assert code == 0, text[-4000:]
    run = run_folder(out)
    cfg = load_suite_config(run / "params.yaml")  # the file the nodes got, overrides merged
    assert (cfg.run.duration, cfg.run.mode, cfg.run.delay_ticks) == (1.0, "lockstep", 0)
    assert cfg.road.profile == "step" and cfg.controller.law == "pi"
    text = (run / "params.yaml").read_text()
    assert f"summary_path: {run / 'metrics.json'}" in text  # node overrides are in it too
    doc = json.loads((run / "metrics.json").read_text())
    assert doc["complete"] and doc["samples"] == 1001
    offline = tmp_path / "offline"
    assert cli.main(["simulate", "--params", str(run / "params.yaml"), "--out",
                     str(offline)]) == 0
    ref = json.loads((offline / "integrated_step_metrics.json").read_text())
    for key in METRIC_KEYS:
        assert doc["metrics"][key] == ref[key], (key, doc["metrics"][key], ref[key])


@pytest.mark.timeout(300)
def test_a_30_s_realtime_random_run_with_the_defaults_stays_bounded(spawn, ros_env, tmp_path):
    """The paper PI diverges at d = 1 (590 mm seen); the realtime default must not.

    The defaults include SCHED_FIFO 20 where allowed: at normal priority on a loaded
    2-core machine this run reached 269 mm (answers up to seconds late)."""
    out = tmp_path / "runs"
    suite = spawn(["bash", SCRIPT, "--case", "random", "--mode", "realtime", "--duration",
                   "30", "--no-record", "--out", out], name="run_suite")
    assert suite.wait(240) == 0, spawn.output(suite)[-4000:]
    run = run_folder(out)
    cfg = load_suite_config(run / "params.yaml")
    assert cfg.run.delay_ticks == 1 and cfg.controller.law == "skyhook"
    doc = json.loads((run / "metrics.json").read_text())
    assert doc["complete"], doc
    # on failure, what the loop went through: the plant's stalls and held answers, the
    # controller's fail-safe trips
    stats = json.loads((run / "plant_stats.json").read_text())
    trips = [line for line in (run / "pi_controller.log").read_text().splitlines()
             if "stale" in line or "summary" in line]
    assert doc["metrics"]["sprung_displacement_max"] < 0.100, (doc["metrics"], stats, trips)


@pytest.mark.parametrize("extra", [["--no-record"], ["--rig"]])
def test_record_all_without_a_simulated_recording_is_refused(extra):
    """--record-all names what it needs instead of recording nothing (or a rig's topics)."""
    proc = subprocess.run(["bash", str(SCRIPT), "--record-all", *extra], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "--record-all is for a recorded simulated run" in proc.stderr


def test_a_bad_cpu_wake_latency_is_refused_naming_it():
    proc = subprocess.run(["bash", str(SCRIPT), "--cpu-wake-latency", "sometimes"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "--cpu-wake-latency must be auto, on or off, not 'sometimes'" in proc.stderr


BAD_PARAMS = {
    "unknown": ("plant:\n  ros__parameters:\n    plant:\n      m_s: 1.0\n",
                "plant.plant: unknown parameter"),
    "yaml": ("plant: [not closed\n", "not valid YAML"),
}


@pytest.mark.parametrize("bad", sorted(BAD_PARAMS))
@pytest.mark.parametrize("where", [[], ["--config", "integrated", "--mode", "lockstep"]],
                         ids=["file_decides", "config_and_mode_given"])
def test_an_invalid_params_file_is_one_line_naming_it(tmp_path, bad, where):
    """Both checks of the file (the settings it decides, the run's params.yaml): one line,
    no Python traceback, no empty run folder left."""
    text, reason = BAD_PARAMS[bad]
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    out = tmp_path / "runs"
    proc = subprocess.run(["bash", str(SCRIPT), "--params", str(path), "--out", str(out),
                           *where], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("run_suite: error: ") and reason in lines[0], lines
    assert str(path) in lines[0], lines
    assert not out.exists() or not any(out.iterdir()), list(out.iterdir())


def test_cpu_wake_latency_off_reaches_both_loop_nodes(spawn, ros_env, tmp_path):
    """--cpu-wake-latency off: neither plant nor pi_controller holds the PM QoS request
    (auto holds it where allowed: test_nodes_lockstep); the run folder's params say so."""
    out = tmp_path / "runs"
    suite = spawn(["bash", SCRIPT, "--case", "step", "--config", "integrated", "--duration",
                   "0.2", "--no-record", "--cpu-wake-latency", "off", "--out", out],
                  name="run_suite")
    assert suite.wait(240) == 0, spawn.output(suite)[-4000:]
    run = run_folder(out)
    for node in ("plant", "pi_controller"):
        assert "cpu_wake_latency" not in (run / f"{node}.log").read_text()
    params = yaml.safe_load((run / "params.yaml").read_text())
    off = sorted(node for node, section in params.items()
                 if section["ros__parameters"].get("cpu_wake_latency") == "off")
    assert off == ["pi_controller", "plant"], params
