"""Every node refuses bad parameters and bad files with a clear error, and exits cleanly.

Out-of-range values: exit 1 and one line naming the parameter, the value and
the allowed range (the core's ParameterError text). An unreadable params
file: exit 1 naming the file. An unknown command-line argument: usage, exit 2.
SIGINT/SIGTERM: exit 0 (rms_metrics still writes its JSON). All seven
executables start through process.run_node and declare their parameters from
the one schema (nodes/params.py NodeParam), which config files may set as
model/config_io.NODE_PARAMETERS lists.
"""

from __future__ import annotations

import ast
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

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


# -- one run_node, one schema: all seven executables ------------------------------------
SETUP_PY = Path(__file__).resolve().parent.parent / "setup.py"


def _node_entry_points() -> dict[str, str]:
    """executable -> module of setup.py's CONSOLE_SCRIPTS (the offline CLI left out)."""
    tree = ast.parse(SETUP_PY.read_text())
    scripts = next(ast.literal_eval(node.value) for node in tree.body
                   if isinstance(node, ast.Assign)
                   and getattr(node.targets[0], "id", "") == "CONSOLE_SCRIPTS")
    out = {}
    for line in scripts:
        exe, target = (part.strip() for part in line.split("="))
        module, func = target.split(":")
        assert func == "main", line
        if module.startswith("pneumatic_suspension_ros.nodes."):
            out[exe] = module
    return out


#: runs every executable's main() with run_node replaced: which class did it start?
_WHICH_CLASS = """
import importlib, json, sys
from pneumatic_suspension_ros.nodes import process
from pneumatic_suspension_ros.nodes.suspension_node import ParamNode
from pneumatic_suspension_ros.model.config_io import NODE_PARAMETERS
out = {}
for exe, module in json.loads(sys.argv[1]).items():
    mod = importlib.import_module(module)
    assert mod.run_node is process.run_node, module
    seen = []
    mod.run_node = lambda cls, argv=None: seen.append(cls) or 7
    try:
        mod.main([exe])
        code = None
    except SystemExit as exc:
        code = exc.code
    (cls,) = seen
    out[exe] = {"code": code, "name": cls.NAME, "param_node": issubclass(cls, ParamNode),
                "params": sorted(p.name for p in cls.NODE_PARAMS),
                "config_io": sorted(NODE_PARAMETERS.get(cls.NAME, ())),
                "second_sigint_exits": cls.SECOND_SIGINT_EXITS}
print(json.dumps(out))
"""


def test_every_executable_starts_through_run_node_with_the_one_schema(install_env):
    entries = _node_entry_points()
    assert len(entries) == 7, entries
    proc = subprocess.run([sys.executable, "-c", _WHICH_CLASS, json.dumps(entries)],
                          env=install_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    found = json.loads(proc.stdout.splitlines()[-1])
    for exe, info in found.items():
        assert info["code"] == 7, (exe, info)  # main exits with run_node's code
        assert info["name"] == exe and info["param_node"], (exe, info)
        # a parameter config files cannot set, or a listed name no node declares
        assert info["params"] == info["config_io"], (exe, info)
    # a bag is finished however many signals come; the loop nodes leave on a second Ctrl-C
    assert {exe for exe, info in found.items() if not info["second_sigint_exits"]} == {
        "bag_recorder", "bag_player"}


#: per bag node: an override out of the schema's range, and what the error must say
BAG_OUT_OF_RANGE = {
    "bag_recorder": ("poll_period", "0.0", "poll_period: 0.0 is outside [0.0005, 0.5] s"),
    "bag_player": ("rate", "0.0", "rate: 0.0 is outside [0.001, 10000]"),
}


@pytest.mark.parametrize("node", sorted(BAG_OUT_OF_RANGE))
def test_bag_nodes_refuse_bad_parameters_like_every_node(spawn, install_exe, tmp_path, node):
    name, value, message = BAG_OUT_OF_RANGE[node]
    cfg = yaml.safe_load(write_params(paper_config("case3_step_integrated"),
                                      tmp_path / "good.yaml").read_text())
    cfg[node] = {"ros__parameters": {name: float(value)}}
    bad_file = tmp_path / "bad.yaml"
    bad_file.write_text(yaml.safe_dump(cfg))
    procs = {
        "file": spawn([install_exe(node), "--ros-args", "--params-file", str(bad_file)],
                      name=f"{node}-bad-file"),
        "override": spawn([install_exe(node), "--ros-args", "-p", f"{name}:={value}"],
                          name=f"{node}-bad-override"),
        "unknown": spawn([install_exe(node), "--ros-args", "-p", "no_such:=1"],
                         name=f"{node}-unknown"),
        "usage": spawn([install_exe(node), "a", "b", "--no-such-option"], name=f"{node}-usage"),
    }
    codes = {case: proc.wait(30.0) for case, proc in procs.items()}
    out = {case: spawn.output(proc) for case, proc in procs.items()}
    for case in ("file", "override"):
        assert codes[case] == 1 and message in out[case], out[case]
        assert "Traceback" not in out[case], out[case]
    assert codes["unknown"] == 1 and f"{node}.no_such: unknown parameter" in out["unknown"]
    assert codes["usage"] == 2 and "usage:" in out["usage"], out["usage"]


def test_recorder_takes_its_section_of_a_suite_file(spawn, install_exe, tmp_path):
    """A suite file ('/**' run settings, a bag_recorder section) sets the recorder's
    parameters; the run settings are not the recorder's and do not stop it."""
    bag = tmp_path / "from_file"
    cfg = yaml.safe_load(write_params(paper_config("case3_step_integrated"),
                                      tmp_path / "suite.yaml").read_text())
    assert cfg["/**"]["ros__parameters"]["duration"] > 0  # run settings present
    cfg["bag_recorder"] = {"ros__parameters": {
        "output": str(bag), "topics": ["sprung_accel"], "custom_data": ["label=from_file"],
        "flush_period": 0.5}}
    params = tmp_path / "suite.yaml"
    params.write_text(yaml.safe_dump(cfg))
    rec = spawn([install_exe("bag_recorder"), "--ros-args", "--params-file", str(params)],
                name="recorder-file")
    spawn.wait_for_output(rec, f"recording to {bag} topics ['/sprung_accel']", timeout=30)
    assert spawn.stop(rec) == 0, spawn.output(rec)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"] == {"label": "from_file"}


def test_bag_parameters_are_described_with_their_ranges(tmp_path, ros_context):
    """In process: the descriptors `ros2 param describe` shows come from the schema."""
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import Parameter

    from pneumatic_suspension_ros.nodes.bag_recorder import BagRecorder

    node = None
    try:
        node = BagRecorder(context=ros_context, parameter_overrides=[
            Parameter("output", value=str(tmp_path / "bag"))])
        poll, chunk, topics, comp = node.describe_parameters(
            ["poll_period", "chunk_size", "topics", "compression"])
        assert poll.read_only and "[s]" in poll.description
        rng = poll.floating_point_range[0]
        assert (rng.from_value, rng.to_value) == (0.0005, 0.5)
        assert (chunk.integer_range[0].from_value, chunk.integer_range[0].to_value) == (
            4096, 1 << 30)
        assert topics.type == ParameterType.PARAMETER_STRING_ARRAY and node.requested == []
        assert "one of none, zstd, lz4" in comp.description
        assert node.get_parameter("output").value == str(tmp_path / "bag")
    finally:
        if node is not None:
            node.close_bag()
            node.destroy_node()
