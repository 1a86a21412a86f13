"""Every node refuses bad parameters and bad files with a clear error, and exits cleanly.

Out-of-range values: exit 1 and one line naming the parameter, the value and
the allowed range (the core's ParameterError text). An unreadable params
file: exit 1 naming the file. An unknown command-line argument: usage, exit 2.
SIGINT/SIGTERM: exit 0 (rms_metrics still writes its JSON).
"""

from __future__ import annotations

import json
import signal

import pytest

from hil_support import probe_fixture  # noqa: F401
from nodes_support import NODES, paper_config, write_params

pytestmark = pytest.mark.timeout(120)

#: per node: a value out of the core's range, and what the error must say
OUT_OF_RANGE = {
    "road_profile": ("road.amplitude", "2.0", "road.amplitude: 2.0 is outside [0, 1] m"),
    "plant": ("vehicle.m1", "-400.0", "vehicle.m1: -400.0 is outside (0, 100000] kg"),
    "pi_controller": ("controller.kp", "-1.0",
                      "controller.kp: -1.0 is outside [0, 1e+09] V/(m/s^2)"),
    "rms_metrics": ("publish_period", "0.0", "publish_period: 0.0 is outside [0.01, 3600] s"),
}


def _run(spawn, cmd, name, timeout=30.0):
    proc = spawn(cmd, name=name)
    code = proc.wait(timeout)
    return code, spawn.output(proc)


@pytest.mark.parametrize("node", NODES)
def test_out_of_range_parameter_in_file_is_refused(spawn, install_exe, tmp_path, node):
    name, value, message = OUT_OF_RANGE[node]
    good = write_params(paper_config("case3_step_integrated"), tmp_path / "good.yaml")
    text = good.read_text()
    section = {"road_profile": "road_profile", "plant": "plant",
               "pi_controller": "pi_controller", "rms_metrics": "rms_metrics"}[node]
    if "." in name:  # a core field: edit it in place
        group, field = name.split(".")
        lines = text.splitlines()
        i = next(i for i, line in enumerate(lines) if line.strip() == f"{group}:")
        j = next(j for j in range(i, len(lines)) if lines[j].strip().startswith(f"{field}:"))
        lines[j] = lines[j].split(":")[0] + f": {value}"
        text = "\n".join(lines) + "\n"
    else:
        text = text.replace(f"{section}:\n  ros__parameters: {{}}",
                            f"{section}:\n  ros__parameters:\n    {name}: {value}")
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    code, out = _run(spawn, [install_exe(node), "--ros-args", "--params-file", str(bad)],
                     f"{node}-bad-file")
    assert code == 1, out
    assert message in out, out
    assert "Traceback" not in out, out


@pytest.mark.parametrize("node", NODES)
def test_out_of_range_parameter_override_is_refused(spawn, install_exe, node):
    name, value, message = OUT_OF_RANGE[node]
    # node-scoped -p: a file's node section would beat a plain -p (rcl precedence)
    code, out = _run(spawn, [install_exe(node), "--ros-args", "-p", f"{node}:{name}:={value}"],
                     f"{node}-bad-override")
    assert code == 1, out
    assert message in out, out


@pytest.mark.parametrize("node", NODES)
def test_unreadable_params_file_and_unknown_arguments(spawn, install_exe, tmp_path, node):
    missing = tmp_path / "no_such.yaml"
    directory = tmp_path  # a directory is unreadable as a file, for root too
    # three independent processes: started together, they share the start-up time
    procs = {
        "missing": spawn([install_exe(node), "--ros-args", "--params-file", str(missing)],
                         name=f"{node}-missing"),
        "dir": spawn([install_exe(node), "--ros-args", "--params-file", str(directory)],
                     name=f"{node}-dir"),
        "usage": spawn([install_exe(node), "--no-such-option"], name=f"{node}-usage"),
    }
    codes = {case: proc.wait(30.0) for case, proc in procs.items()}
    out = {case: spawn.output(proc) for case, proc in procs.items()}
    assert codes["missing"] == 1, out["missing"]
    assert str(missing) in out["missing"] and "cannot read" in out["missing"], out["missing"]
    assert codes["dir"] == 1, out["dir"]
    assert codes["usage"] == 2, out["usage"]
    assert "usage:" in out["usage"], out["usage"]


def test_unknown_parameter_and_integer_for_double(spawn, install_exe, tmp_path):
    code, out = _run(spawn, [install_exe("plant"), "--ros-args", "-p", "vehicle.mass:=3.0"],
                     "plant-unknown")
    assert code == 1 and "vehicle.mass: unknown parameter" in out, out
    # YAML `2` for a double parameter is promoted, not refused (rclpy would refuse it)
    cfg = paper_config("case3_step_passive")
    path = write_params(cfg, tmp_path / "int.yaml")
    path.write_text(path.read_text().replace("duration: 1.0", "duration: 1"))
    proc = spawn([install_exe("road_profile"), "--ros-args", "--params-file", str(path)],
                 name="road-int")
    spawn.wait_for_output(proc, "1001 samples", timeout=20)
    assert spawn.stop(proc) == 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signals_exit_zero_and_metrics_writes_partial_summary(spawn, install_exe, probe,
                                                              tmp_path, sig):
    params = write_params(paper_config("case3_step_integrated"), tmp_path / "p.yaml")
    summary = tmp_path / "summary.json"
    procs = {
        node: spawn([install_exe(node), "--ros-args", "--params-file", str(params),
                     *(["-p", f"summary_path:={summary}"] if node == "rms_metrics" else [])],
                    name=node)
        for node in NODES if node != "plant"}  # no plant: the run never starts
    # each node running its loop, waiting for the plant: its first 1 Hz report is out
    for node in procs:
        probe.wait_status(node, lambda s: True, timeout=30.0, what=f"a report from {node}")
    for node, proc in procs.items():
        proc.send_signal(sig)
    for node, proc in procs.items():
        assert proc.wait(15) == 0, f"{node}: {spawn.output(proc)}"
    doc = json.loads(summary.read_text())
    assert doc["complete"] is False and doc["samples"] == 0
