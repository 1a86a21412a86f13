"""ecu_controller, the native rcl controller node (ecu/node), back to back with the Python side.

Lockstep runs with ecu_controller as pi_controller equal the offline core bit
for bit (as the Python controller's do, test_nodes_lockstep.py: the C law in
double is the Python law's arithmetic in its order, test_ecu_law.py), for d = 0 and 1,
the paper PI and the skyhook rig law (actuator_state paired by stamp); a bad
parameter is refused in one line with pi_controller's own message; its
/diagnostics carry pi_controller's keys in pi_controller's order, and its
scheduling report (written again in C) nodes/scheduling.py's words; run_suite.sh
--controller ecu runs it and the run folder says so; without a C compiler the
build says so in one line and the launcher refuses --controller ecu with it,
while a compiler that fails fails the build.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hil_support import MS, node_cmd, prime_answers, set_stamp, stamp_ns
from hil_support import probe_fixture  # noqa: F401
from nodes_support import REPO_ROOT, describe, paper_config, run_suite
from pneumatic_suspension_ros.launch.__main__ import main as launch_main
from pneumatic_suspension_ros.launch.__main__ import missing_controller
from pneumatic_suspension_ros.model.designs import RIG_D1
from pneumatic_suspension_ros.model.simulate import run_closed_loop

from sensor_msgs.msg import Imu, JointState  # noqa: E402  (after hil_support's importorskip)

pytestmark = pytest.mark.timeout(180)

SCRIPT = REPO_ROOT / "scripts" / "run_suite.sh"
METRICS = ("sprung_accel_rms", "sprung_accel_max", "sprung_displacement_rms",
           "sprung_displacement_max", "suspension_travel_max", "dynamic_tyre_load_rms",
           "actuator_force_rms", "valve_voltage_rms", "sprung_accel_wk_rms")


def _build_module():
    """ecu/node/build.py, as setup.py loads it."""
    spec = importlib.util.spec_from_file_location("ecu_build_test",
                                                  REPO_ROOT / "ecu" / "node" / "build.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


# -- lockstep: equal to the offline core ------------------------------------------------

LOCKSTEP = [
    ("case3_step_integrated", 1.0, 0),
    ("case2_random_integrated", 1.0, 0),
    ("case3_step_integrated", 1.0, 1),
    ("case2_random_integrated", 1.0, 1),
]


@pytest.mark.parametrize(("name", "duration", "delay"), LOCKSTEP,
                         ids=[f"{r[0]}-d{r[2]}" for r in LOCKSTEP])
def test_lockstep_with_ecu_controller_equals_the_offline_core(spawn, install_exe, tmp_path, name,
                                                              duration, delay):
    cfg = paper_config(name, duration=duration, mode="lockstep")
    cfg = cfg.replace(run=cfg.run.replace(actuation_delay_ticks=float(delay)))
    run = run_suite(spawn, install_exe, tmp_path, cfg, f"{name}_d{delay}", controller="ecu")
    assert run.codes == {"plant": 0, "rms_metrics": 0, "pi_controller": 0,
                         "road_profile": 0}, describe(run)
    assert "ecu_controller: native rcl node (C, psr_ecu in double)" in run.logs["pi_controller"]
    doc = run.metrics
    assert doc["complete"] and doc["missing"] == 0 and doc["rejected"] == 0, describe(run)
    ref = run_closed_loop(cfg, record=False).metrics
    for key in METRICS:
        assert doc["metrics"][key] == ref[key], key  # bit for bit
    assert doc["metrics"]["valve_voltage_rms"] > 0.0
    st = run.stats
    assert st["samples"] == cfg.n_steps + 1 and st["delay_ticks"] == delay
    assert st["rejected_voltages"] == 0 and st["late_answers"] == 0
    assert st["answers_on_time"] == cfg.n_steps + 1 - delay
    log = run.logs["pi_controller"]
    assert f"answered {cfg.n_steps + 1} samples, rejected 0" in log, log[-1500:]
    assert "final command 0 V sent;" in log


def test_lockstep_skyhook_with_paired_actuator_state_equals_the_offline_core(
        spawn, install_exe, tmp_path):
    """The rig law reads actuator_state: exact pairing by stamp, d = 1, +-10 V."""
    cfg = paper_config("case2_random_integrated", duration=0.5, mode="lockstep")
    cfg = cfg.replace(controller=RIG_D1, run=cfg.run.replace(actuation_delay_ticks=1.0))
    run = run_suite(spawn, install_exe, tmp_path, cfg, "skyhook", controller="ecu",
                    extra={"plant": ["-p", "wait_actuator_subscribers:=1"]})
    assert run.codes == {"plant": 0, "rms_metrics": 0, "pi_controller": 0,
                         "road_profile": 0}, describe(run)
    ref = run_closed_loop(cfg, record=False).metrics
    for key in METRICS:
        assert run.metrics["metrics"][key] == ref[key], key  # bit for bit
    log = run.logs["pi_controller"]
    assert "law skyhook" in log and "with actuator_state" in log
    assert "unpaired sprung_accel 0, actuator_state 0" in log, log[-2000:]
    assert f"answered {cfg.n_steps + 1} samples" in log


# -- parameters: pi_controller's validation and messages ------------------------------------

BAD_PARAMS = [
    ["controller.kp:=-1.0"],
    ["controller.Ti:=0.0"],
    ["controller.law:=lqr"],
    ["controller.u_min:=1.0"],
    ["controller.u_min:=-1.0", "controller.u_max:=-2.0"],
    ["controller.kp:=fast"],
    ["dt:=1.0"],
    ["mode:=fast"],
    ["substeps:=1.5"],
    ["stale_ticks:=0"],
    ["stale_ticks:=2.5"],
    ["max_abs_accel:=true"],
    ["actuator_pairing:=oldest"],
    ["timer_slack_ns:=0"],
    ["bogus:=1"],
]


def _refusal(exe: Path, params: list[str], env: dict[str, str]) -> tuple[int, str]:
    cmd = [str(exe), "--ros-args"]
    for p in params:
        cmd += ["-p", p]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=60)
    lines = [line for line in proc.stderr.splitlines() if ": error: " in line]
    assert len(lines) == 1, proc.stdout + proc.stderr
    return proc.returncode, lines[0].split(": error: ", 1)[1]


@pytest.mark.parametrize("params", BAD_PARAMS, ids=[" ".join(p) for p in BAD_PARAMS])
def test_a_bad_parameter_is_refused_with_pi_controllers_message(install_exe, ros_env, params):
    code, message = _refusal(install_exe("ecu_controller"), params, ros_env)
    py_code, py_message = _refusal(install_exe("pi_controller"), params, ros_env)
    assert (code, message) == (py_code, py_message) == (1, py_message)
    value = params[-1].split(":=", 1)[1]
    assert value.strip("-").lower() in message.lower() or message.endswith("unknown parameter"), \
        message


def test_a_params_files_section_and_a_plain_override_apply_in_rcls_order(install_exe, ros_env,
                                                                           tmp_path):
    """The node section of a file beats a plain -p (rcl's order), a node-scoped -p beats both."""
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    dt: 0.001\n"
                    "pi_controller:\n  ros__parameters:\n    stale_ticks: 0\n")
    exe = install_exe("ecu_controller")
    base = [str(exe), "--ros-args", "--params-file", str(path)]
    proc = subprocess.run(base + ["-p", "stale_ticks:=5"], capture_output=True, text=True,
                          env=ros_env, timeout=60)
    assert proc.returncode == 1 and "stale_ticks: 0.0 is outside [1, 1e+06] ticks" in proc.stderr
    proc = subprocess.run(base + ["-p", "pi_controller:stale_ticks:=5", "-p",
                                  "pi_controller:controller.kp:=-2"],
                          capture_output=True, text=True, env=ros_env, timeout=60)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.strip().endswith("controller.kp: -2.0 is outside [0, 1e+09] V/(m/s^2)")


def test_an_unknown_plain_argument_is_a_usage_error(install_exe, ros_env):
    proc = subprocess.run([str(install_exe("ecu_controller")), "--frobnicate"],
                          capture_output=True, text=True, env=ros_env, timeout=60)
    assert proc.returncode == 2 and "unrecognized arguments: --frobnicate" in proc.stderr


# -- /diagnostics: pi_controller's keys -------------------------------------------------------

def _diagnostic_keys(spawn, install_exe, probe, exe: str, law: list[str]) -> dict[str, str]:
    """Start `exe` (realtime), answer 20 samples, return its next full report's values."""
    cmd = [str(install_exe(exe)), "--ros-args", "-p", "mode:=realtime",
           "-p", "stale_ticks:=1000000", "-p", "controller.kp:=2.0", *law]
    ctrl = spawn(cmd, name=exe)
    pub = probe.publisher(Imu, "sprung_accel")
    answers = probe.subscribe(JointState, "valve_voltage")
    probe.wait_for_subscribers(pub)
    probe.wait_for_matched_publishers("valve_voltage")
    msg = Imu()

    def send(k: int) -> None:
        set_stamp(msg, k * MS)
        msg.linear_acceleration.z = -0.5
        pub.publish(msg)
    k0 = prime_answers(probe, send, answers)
    for k in range(k0, k0 + 20):
        send(k)
    probe.spin_until(lambda: any(stamp_ns(r.msg.header.stamp) == (k0 + 19) * MS
                                 for r in answers), 10.0, "the answer to the last sample")
    st = probe.wait_status("pi_controller", lambda s: int(s.values["answered"]) >= k0 + 20,
                           10.0, what=f"{exe}'s report of {k0 + 20} answers")
    ctrl.send_signal(2)
    assert ctrl.wait(15) == 0, spawn.output(ctrl)[-2000:]
    probe.unsubscribe("valve_voltage")
    probe.inbox.pop("valve_voltage")
    probe.node.destroy_publisher(pub)
    probe.diagnostics.clear()
    return st.values


@pytest.mark.parametrize("law", [[], ["-p", "controller.law:=skyhook"]], ids=["pi", "skyhook"])
def test_diagnostics_have_pi_controllers_keys_in_its_order(spawn, install_exe, probe, law):
    ours = _diagnostic_keys(spawn, install_exe, probe, "ecu_controller", law)
    theirs = _diagnostic_keys(spawn, install_exe, probe, "pi_controller", law)
    assert list(ours) == list(theirs)
    for key in ("law", "kp", "Ti", "Td", "u_min", "u_max", "failsafe", "stale_timeout_ms",
                "failsafe_sent_ms", "stale_events", "rejected_out_of_range", "pairing"):
        assert ours.get(key) == theirs.get(key), key
    assert math.isfinite(float(ours["rate_hz"]))
    if not law:  # (skyhook without actuator_state holds 0 V: every reading is unpaired)
        assert float(ours["last_voltage"]) > 0.0 and float(theirs["last_voltage"]) > 0.0


# -- the scheduling report: nodes/scheduling.py's words, written again in C ---------------------

#: what nodes/scheduling.py reports (GOT) and ecu_controller.c's sched_report repeats
SCHED_KEYS = ("sched_asked", "sched_got", "sched_why", "cpu_affinity", "cpu_wake_latency")


def _without_fifo_rights() -> tuple[str, ...] | None:
    """A command prefix that takes away both grants of SCHED_FIFO (RLIMIT_RTPRIO 0; root:
    CAP_SYS_NICE dropped too), so that the refusal's words are compared; None: no tools."""
    if shutil.which("prlimit") is None:
        return None
    if os.geteuid() != 0:
        return ("prlimit", "--rtprio=0", "--")
    if shutil.which("setpriv") is None:
        return None
    return ("prlimit", "--rtprio=0", "setpriv", "--inh-caps=-sys_nice",
            "--bounding-set=-sys_nice", "--")


#: situation -> (run without the SCHED_FIFO rights, the node's scheduling parameters)
SCHED_SITUATIONS = {
    "defaults": (False, ()),
    "fifo_pinned_no_wake": (False, ("sched_priority:=5", 'cpu_affinity:="on"',
                                    'cpu_wake_latency:="off"')),
    "fifo_refused_wake_on": (True, ("sched_priority:=5", 'cpu_wake_latency:="on"')),
    "normal_fifo_not_permitted": (True, ('cpu_affinity:="off"',)),
}


def _scheduling_report(spawn, install_exe, probe, exe: str, prefix: tuple[str, ...],
                       params: tuple[str, ...]) -> dict[str, str]:
    """Start `exe` (realtime, no samples), return its report's scheduling values."""
    ctrl = spawn([*prefix, *node_cmd(install_exe, exe, "mode:=realtime", *params)], name=exe)
    st = probe.wait_status("pi_controller", lambda s: "cpu_wake_latency" in s.values, 30.0,
                           what=f"{exe}'s scheduling report")
    ctrl.send_signal(2)
    assert ctrl.wait(15) == 0, spawn.output(ctrl)[-2000:]
    probe.diagnostics.clear()
    return {k: st.values[k] for k in SCHED_KEYS if k in st.values}


@pytest.mark.parametrize("situation", sorted(SCHED_SITUATIONS))
def test_the_scheduling_report_has_scheduling_pys_words(spawn, install_exe, probe, situation):
    """Both controllers started by this user with the same request report the same
    sched_asked, sched_got, sched_why, cpu_affinity and cpu_wake_latency values, granted
    or refused: the C node's words are scheduling.py's, and a drift of either fails."""
    unprivileged, params = SCHED_SITUATIONS[situation]
    prefix = _without_fifo_rights() if unprivileged else ()
    if prefix is None:
        pytest.skip("prlimit/setpriv not on PATH: cannot take the SCHED_FIFO rights away")
    ours = _scheduling_report(spawn, install_exe, probe, "ecu_controller", prefix, params)
    theirs = _scheduling_report(spawn, install_exe, probe, "pi_controller", prefix, params)
    assert ours == theirs
    assert set(SCHED_KEYS) - {"sched_why"} <= set(theirs), theirs
    if unprivileged:  # the refusal's reason is in the words compared
        assert "no CAP_SYS_NICE" in theirs["sched_why"] or os.geteuid() != 0, theirs


# -- run_suite.sh --controller ------------------------------------------------------------------

def test_run_suite_runs_the_ecu_controller_and_the_run_folder_says_so(spawn, tmp_path):
    out = tmp_path / "runs"
    suite = spawn(["bash", SCRIPT, "--case", "step", "--duration", "0.3", "--no-record",
                   "--controller", "ecu", "--out", out], name="run_suite")
    assert suite.wait(240) == 0, spawn.output(suite)[-4000:]
    assert "controller ecu" in spawn.output(suite)
    (run,) = list(out.iterdir())
    doc = json.loads((run / "controller.json").read_text())
    assert doc["controller"] == "ecu" and doc["executable"] == "ecu_controller"
    assert Path(doc["path"]).name == "ecu_controller"
    assert "ecu_controller: native rcl node" in (run / "pi_controller.log").read_text()
    assert json.loads((run / "metrics.json").read_text())["complete"]


def test_run_suite_refuses_an_unknown_controller():
    proc = subprocess.run(["bash", str(SCRIPT), "--controller", "matlab"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    assert "--controller must be python or ecu, not 'matlab'" in proc.stderr


# -- the build --------------------------------------------------------------------------------

def test_no_c_compiler_is_one_line_and_the_launcher_refuses_with_it(tmp_path, capsys):
    build = _build_module()
    empty = tmp_path / "bin"
    empty.mkdir()
    assert build.find_compiler({"PATH": str(empty)}) is None
    note = build.build(tmp_path / "ecu_controller", env={"PATH": str(empty)})
    assert note == build.NO_COMPILER and "\n" not in note and "apt-get install gcc" in note
    assert not (tmp_path / "ecu_controller").exists()
    exe_dir = tmp_path / "lib"
    exe_dir.mkdir()
    (exe_dir / "ecu_controller.missing").write_text(note + "\n")
    assert missing_controller("ecu", exe_dir) == note
    assert missing_controller("python", exe_dir) is not None  # no pi_controller there either
    run_dir = tmp_path / "run"
    code = launch_main(["suite", "--configuration", "integrated", "--mode", "lockstep",
                        "--record", "0", "--needs-actuator", "0", "--run-dir", str(run_dir),
                        "--label", "x", "--exe-dir", str(exe_dir), "--controller", "ecu"])
    assert code == 2
    assert capsys.readouterr().err.strip() == f"launch: error: --controller ecu: {note}"
    assert not (run_dir / "controller.json").exists()


def test_a_failing_c_compiler_fails_the_build(tmp_path):
    """With a compiler, a C part that does not build is an error, never a silent fall-back."""
    build = _build_module()
    cc = tmp_path / "cc"
    cc.write_text("#!/bin/sh\necho 'cc: internal error' >&2\nexit 1\n")
    cc.chmod(0o755)
    with pytest.raises(build.BuildError, match="(?s)the C build failed .*cc: internal error"):
        build.build(tmp_path / "ecu_controller", env={"PATH": str(tmp_path), "CC": str(cc)})
    assert not (tmp_path / "ecu_controller").exists()


# -- benchmarks.suite: both controllers side by side -----------------------------------------

def _stats(cpu: float, rate: float, p99: float) -> tuple[dict, dict]:
    ls = {"cpu_us_per_tick": {"pi_controller": cpu}, "tick_rate_hz": rate}
    rt = {"answers_on_time": 999, "answers_late": 1, "answers_missing": 0,
          "latency_p50_ms": p99 / 2, "latency_p99_ms": p99, "latency_p999_ms": p99 * 2}
    return ls, rt


def test_bench_suite_prints_both_controllers_and_judges_the_ecu_targets():
    from benchmarks.suite import comparison_rows, ecu_targets

    floor = {"raw": {"round_trips_per_s": 1000.0}}
    pairs = [{"python": _stats(200.0, 300.0, 0.5), "ecu": _stats(15.0, 420.0, 0.4)},
             {"ecu": _stats(18.0, 500.0, 0.3), "python": _stats(250.0, 350.0, 0.45)}]
    rows = dict(comparison_rows(pairs, floor))
    assert rows["ecu: controller CPU a tick (lockstep)"] == "15, 18 (range 15-18) us"
    assert rows["python: lockstep tick rate (/ raw floor)"].startswith("300, 350")
    assert rows["ecu / python lockstep rate (same pair)"] == "1.40, 1.43 (range 1.40-1.43)"
    assert rows["ecu: realtime inside the window"].startswith("99.90, 99.90")
    assert [met for _, met in ecu_targets(pairs)] == [True, True, True]
    pairs[1]["ecu"][0]["tick_rate_hz"] = 400.0  # 1.14x in that pair: not met
    pairs[0]["ecu"][0]["cpu_us_per_tick"]["pi_controller"] = 25.0
    assert [met for _, met in ecu_targets(pairs)] == [False, False, True]
    assert ecu_targets([{"python": _stats(1.0, 1.0, 1.0)}]) == []
    texts = [text for text, _ in ecu_targets(pairs, {"c": {"echo_cpu_us": 73.64}})]
    assert texts[0] == "ecu_controller CPU a tick <= 20 us (a bare C rcl echo here: 73.6 us a message)"
    assert texts[1] == "lockstep >= 1.3x the Python controller's rate (same pair)"
    for pair, plant in zip(pairs, (300.0, 350.0)):
        for stats, _ in pair.values():
            stats["cpu_us_per_tick"]["plant"] = plant
    # (300 + 200) / (300 + 25) and (350 + 250) / (350 + 18): the serial tick's best case
    assert ecu_targets(pairs)[1][0] == ("lockstep >= 1.3x the Python controller's rate (same "
                                        "pair; plant + controller CPU a tick in series predicts "
                                        "1.54, 1.63 (range 1.54-1.63)x)")


def test_floor_c_echo_answers_every_ping_on_rcl():
    """benchmarks/c_echo.c builds with the node's flags on its rcl and answers each ping.

    Its CPU a message is the floor the ecu_controller's CPU target is set beside;
    a C echo that lost pings or answered none would make that figure meaningless.
    """
    from benchmarks.floor import measure_floor, summary_lines

    floor = measure_floor(0.5, variants=("c",))
    c = floor["c"]
    assert c["round_trips"] > 0 and c["timeouts"] == 0 and c["mismatched"] == 0, c
    assert math.isfinite(c["echo_cpu_us"]) and c["echo_cpu_us"] > 0, c
    assert any(line.startswith("  c ") for line in summary_lines(floor))
    with pytest.raises(ValueError, match="'float64': the C echo answers the loop pair only"):
        measure_floor(0.5, variants=("c",), message="float64")
