"""Swapping the plant for a rig: rig_adapter, and the suite closed through a stand-in rig.

The stand-in rig (hil_standin_rig.py) is the plant with its outputs remapped
to standin/* and re-expressed the way a real rig reports them: specific force
in g along an accelerometer x axis pointing down, with a bias; gauge pressure
in kPa; a string potentiometer in mm on y. rig_adapter, configured with the
numbers a user would derive from that description, must hand the controller
and the metrics the plant's own SI signals, so a lockstep run through the rig
path reproduces model.simulate.run_closed_loop.

Synchronisation is on concrete conditions with a deadline, never a fixed
sleep: the graph (who publishes and subscribes), the stand-in's and the
adapter's own count of matched readers (a sample written before its writer
matched a reader never reaches that reader), the adapter's diagnostics. What
depends on this machine's speed (the share of answers in time, of samples
the metrics saw) is asserted only by the tests marked `realtime`.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import time
from collections.abc import Callable

import pytest

from conftest import REPO_ROOT, VENV_BIN
from hil_support import MS, set_stamp, stamp_ns
from hil_support import CONTROLLER_EXES, controller_fixture, probe_fixture  # noqa: F401
from nodes_support import assert_answered_or_held
from pneumatic_suspension_ros.model import run_closed_loop
from pneumatic_suspension_ros.model.config_io import load_suite_config
from pneumatic_suspension_ros.model.rig import STANDARD_GRAVITY as G

from geometry_msgs.msg import PointStamped  # noqa: E402
from sensor_msgs.msg import FluidPressure, Imu  # noqa: E402

pytestmark = pytest.mark.timeout(90)

STANDIN = REPO_ROOT / "test" / "hil_standin_rig.py"
FEEDER = REPO_ROOT / "test" / "hil_rig_feeder.py"
BIAS_G = 1.0 / 64.0  # as in hil_standin_rig.py
#: the adapter's parameters for the stand-in rig, derived from its description
ADAPTER_PARAMS = [
    "accel_axis:=x", "accel_sign:=-1.0", f"accel_scale:={G!r}",
    f"accel_offset:={G * BIAS_G - G!r}",                  # a = -g*x + g*bias - g
    "pressure_scale:=1000.0", "pressure_offset:=100000.0",  # kPa gauge -> Pa absolute
    "displacement_enabled:=true", "displacement_axis:=-y",  # pulled out going down
    "displacement_scale:=0.001",
]
#: the plant as a rig: its SI truth goes to the stand-in, its valve input is the rig's
PLANT_AS_RIG = ["-r", "sprung_accel:=standin/accel", "-r", "air_spring_pressure:=standin/pressure",
                "-r", "sprung_displacement:=standin/displacement",
                "-r", "valve_voltage:=rig/valve_cmd"]


def _p(*params: str) -> list[str]:
    out: list[str] = []
    for p in params:
        out += ["-p", p]
    return out


def test_rig_adapter_converts_units_axes_and_rebases_stamps(spawn, install_exe,
                                                            probe) -> None:
    spawn([install_exe("rig_adapter"), "--ros-args", *_p(*ADAPTER_PARAMS, "rebase_stamps:=true"),
           "-r", "rig/imu:=/lab/imu", "-r", "rig/pressure:=/lab/pressure",
           "-r", "rig/displacement:=/lab/pot"], name="rig_adapter")
    imu_pub = probe.publisher(Imu, "/lab/imu")
    p_pub = probe.publisher(FluidPressure, "/lab/pressure")
    d_pub = probe.publisher(PointStamped, "/lab/pot")
    accel = probe.subscribe(Imu, "sprung_accel")
    pressure = probe.subscribe(FluidPressure, "air_spring_pressure")
    disp = probe.subscribe(PointStamped, "sprung_displacement")
    for pub in (imu_pub, p_pub, d_pub):
        probe.wait_for_subscribers(pub)
    for topic in ("sprung_accel", "air_spring_pressure", "sprung_displacement"):
        probe.wait_for_matched_publishers(topic)  # our readers matched the adapter's writers
    # ... and its writers our readers (a sample sent before is lost: VOLATILE)
    probe.wait_status("rig_adapter", lambda s: all(
        float(s.values.get(f"readers_{t}", "0")) >= 1
        for t in ("sprung_accel", "air_spring_pressure", "sprung_displacement")), 20.0)
    wall0 = 1_765_000_000 * 1_000_000_000  # a rig stamping with its wall clock
    p = FluidPressure()
    set_stamp(p, wall0 - MS)
    p.fluid_pressure = 300.0
    p_pub.publish(p)                       # before the first accelerometer sample: dropped
    probe.wait_status("rig_adapter", lambda s: s.values.get("pressure_age_ms", "nan") != "nan"
                      and s.values.get("pressure_forwarded") == "0", 10.0)  # heard, not sent
    truth = [0.0, 1.5, -12.25, 24.0, math.nan, 3.0]
    imu = Imu()
    d = PointStamped()
    for k, a in enumerate(truth):
        set_stamp(imu, wall0 + k * MS)
        imu.linear_acceleration.x = -(a + G) / G + BIAS_G
        imu.linear_acceleration.y = 0.5
        imu_pub.publish(imu)
        set_stamp(p, wall0 + k * MS)
        p.fluid_pressure = 300.0 + k
        p_pub.publish(p)
        set_stamp(d, wall0 + k * MS)
        d.point.y = -10.0 * k
        d_pub.publish(d)
    probe.spin_until(lambda: len(accel) >= 5 and len(pressure) >= 6 and len(disp) >= 6, 10.0,
                     "the converted samples")
    good = [(k, a) for k, a in enumerate(truth) if math.isfinite(a)]
    assert [stamp_ns(r.msg.header.stamp) for r in accel] == [k * MS for k, _ in good]
    for r, (_, a) in zip(accel, good):
        assert r.msg.linear_acceleration.z == pytest.approx(a, abs=1e-12)
    assert [r.msg.fluid_pressure for r in pressure] == [1e5 + 1000.0 * (300 + k)
                                                        for k in range(6)]
    assert [r.msg.point.z for r in disp] == pytest.approx([0.01 * k for k in range(6)])
    st = probe.wait_status("rig_adapter",
                           lambda s: s.values.get("accel_rejected_non_finite") == "1", 5.0)
    assert st.num("accel_forwarded") == 5


def _wait_graph(probe, want: dict[str, tuple[int, int]], timeout: float = 20.0,
                standin: tuple | None = None, adapter: dict[str, int] | None = None) -> None:
    """Wait until each topic has (publishers, subscribers) in the graph, then for matching.

    Why: the lockstep plant starts as soon as its own peers are there; a
    sample sent before the adapter and controller matched is lost (VOLATILE)
    and the loop would stall on it. The graph says who exists; `standin`
    (spawn, its process, {output: readers}) waits until the stand-in's writers
    have matched that many readers (its log line), `adapter` ({topic: readers})
    the same for rig_adapter's writers (its /diagnostics readers_<topic>).
    The nodes of the suite subscribe in lockstep only once their publisher is
    known, so their readers are matched when they appear in the graph.
    """
    node = probe.node

    def ready() -> bool:
        return all(node.count_publishers(t) >= p and node.count_subscribers(t) >= s
                   for t, (p, s) in want.items())
    probe.spin_until(ready, timeout, f"the rig chain {want}")
    if standin is not None:
        spawn, proc, readers = standin
        probe.spin_until(lambda: _standin_matched(spawn.output(proc), readers), timeout,
                         f"the stand-in's writers matching {readers}")
    if adapter:
        probe.wait_status("rig_adapter", lambda s: all(
            float(s.values.get(f"readers_{t}", "0")) >= n for t, n in adapter.items()), timeout)


def _standin_matched(output: str, readers: dict[str, int]) -> bool:
    """The stand-in's last "matched readers imu=1 ..." line has at least `readers`."""
    lines = re.findall(r"matched readers (.*)", output)
    if not lines:
        return False
    have = dict(item.split("=") for item in lines[-1].split())
    return all(int(have.get(name, 0)) >= n for name, n in readers.items())


def _loop(spawn, install_exe, probe, tmp_path, mode: str, duration: float,
          controller: str = "python"):
    cfg = REPO_ROOT / "config" / "case3_step_integrated.yaml"
    common = ["--ros-args", "--params-file", str(cfg), "-p", f"mode:={mode}",
              "-p", f"duration:={duration}"]
    summary = tmp_path / "metrics.json"
    stats = tmp_path / "plant.json"
    standin = spawn([VENV_BIN / "python", STANDIN], name="standin_rig")
    spawn([install_exe("rig_adapter"), *common, *_p(*ADAPTER_PARAMS)], name="rig_adapter")
    ctrl = spawn([install_exe(CONTROLLER_EXES[controller]), *common,
                  "-r", "valve_voltage:=rig/valve_cmd"], name="pi_controller")
    metrics = spawn([install_exe("rms_metrics"), *common, *_p("source:=sprung_topics",
                                                              f"summary_path:={summary}")],
                    name="rms_metrics")
    spawn([install_exe("road_profile"), *common], name="road_profile")
    _wait_graph(probe, {"rig/imu": (1, 1), "sprung_accel": (1, 2), "sprung_displacement": (1, 1),
                        "rig/valve_cmd": (1, 0), "standin/accel": (0, 1)},
                standin=(spawn, standin, {"imu": 1, "pressure": 1, "displacement": 1}),
                adapter={"sprung_accel": 2})
    plant = spawn([install_exe("plant"), *common, *_p("wait_state_subscribers:=0",
                                                      f"stats_path:={stats}"), *PLANT_AS_RIG],
                  name="plant_as_rig")
    return ctrl, metrics, plant, summary, stats, load_suite_config(cfg)


def test_lockstep_through_the_rig_path_reproduces_the_reference(spawn, install_exe, probe,
                                                                tmp_path, controller) -> None:
    ctrl, metrics, plant, summary, _, cfg = _loop(spawn, install_exe, probe, tmp_path,
                                                  "lockstep", 0.5, controller)
    assert plant.wait(60) == 0, spawn.output(plant)[-3000:]
    assert metrics.wait(20) == 0, spawn.output(metrics)[-3000:]
    got = json.loads(summary.read_text())
    assert got["complete"] and got["missing"] == 0
    ref = run_closed_loop(cfg.replace(run=cfg.run.replace(duration=0.5))).metrics
    compared = 0
    for key, value in got["metrics"].items():
        if key in ref and key.startswith("sprung_"):
            assert value == pytest.approx(ref[key], rel=1e-9, abs=1e-12), key
            compared += 1
    assert compared >= 5
    assert spawn.stop(ctrl) == 0
    assert "answered 501" in spawn.output(ctrl)


#: realtime runs of the behaviour tests: what they check holds for any length (half
#: the wall time of the realtime tests' runs, whose shares are figures of that length)
BEHAVIOUR_S = {"rig_path": 1.5, "run_suite": 1.0}


def _realtime_rig_run(spawn, install_exe, probe, tmp_path,
                      duration: float = 3.0) -> tuple[dict, dict]:
    """`duration` s realtime through the rig path: the plant's stats and the metrics summary."""
    ctrl, metrics, plant, summary, stats, _ = _loop(spawn, install_exe, probe, tmp_path,
                                                    "realtime", duration)
    assert plant.wait(60) == 0, spawn.output(plant)[-3000:]
    st = json.loads(stats.read_text())
    print(f"rig path realtime: {st['latency_samples']}/{st['samples']} answers, p50/p99 "
          f"{st['latency_p50_ms']:.2f}/{st['latency_p99_ms']:.2f} ms, overruns "
          f"{st['overruns']}")
    assert metrics.wait(20) == 0, spawn.output(metrics)[-3000:]
    return st, json.loads(summary.read_text())


def test_realtime_loop_closes_through_the_rig_path(spawn, install_exe, probe,
                                                   tmp_path) -> None:
    """Behaviour: every tick ran, the controller's answers reached the plant through the
    rig path, none was refused, the metrics node ended with a summary of what it saw."""
    duration = BEHAVIOUR_S["rig_path"]
    st, got = _realtime_rig_run(spawn, install_exe, probe, tmp_path, duration)
    n = round(duration / 1e-3) + 1
    assert st["samples"] == n
    assert_answered_or_held(st)  # every tick answered or held (how often in time: below)
    assert st["answers_on_time"] + st["answers_late"] >= 1  # answers reached the plant
    assert st["rejected_voltages"] == 0
    assert 1 <= got["samples"] <= n and got["samples"] + got["missing"] <= n, got


@pytest.mark.realtime
def test_realtime_rig_path_answers_in_time(spawn, install_exe, probe, tmp_path) -> None:
    """This machine's speed: with 6 Python processes on its cores, 93-98 % of the answers
    arrived inside the run on a quiet 2-core machine (docs/HIL.md)."""
    st, got = _realtime_rig_run(spawn, install_exe, probe, tmp_path)
    assert st["latency_samples"] >= 0.75 * st["samples"]
    assert got["samples"] >= 0.9 * 3001


def _run_suite_rig(spawn, install_exe, probe, tmp_path, config: str,
                   duration: float = 2.0, *, engage: str = "auto",
                   during: Callable[[], None] | None = None,
                   suite_args: tuple[str, ...] = (),
                   controller: str = "python") -> tuple[dict, str]:
    """scripts/run_suite.sh --rig on the stand-in rig: the rig plant's stats, the suite's output.

    rig_default.yaml's law (skyhook) reads actuator_state: run_suite then turns on the
    adapter's actuator channel (the stand-in's LVDT and dP transducer). `engage` is
    run_suite's --engage, `suite_args` more of its options; `during` runs once the rig
    plant has started (an operator)."""
    skyhook = load_suite_config(REPO_ROOT / "config" / config).controller.law != "pi"
    adapter = tmp_path / "my_rig.yaml"
    lines = ["rig_adapter:", "  ros__parameters:"]
    extra = [p for p in ACTUATOR_PARAMS if not p.startswith("actuator_enabled")] if skyhook else []
    for p in (*ADAPTER_PARAMS, *extra):
        name, value = p.split(":=")
        lines.append(f"    {name}: {repr(value) if name.endswith('_axis') else value}")
    adapter.write_text("\n".join(lines) + "\n")
    cfg = REPO_ROOT / "config" / config
    suite = spawn(["bash", REPO_ROOT / "scripts" / "run_suite.sh", "--rig", "--rig-adapter",
                   adapter, "--params", cfg, "--duration", str(duration), "--out", tmp_path / "runs",
                   "--engage", engage, "--controller", controller, *suite_args],
                  name="run_suite")
    graph = {"/rig/imu": (0, 1), "/rig/valve_cmd": (1, 0), "sprung_accel": (1, 2)}
    if skyhook:
        graph.update({"/rig/ride_height": (0, 1), "/rig/delta_p": (0, 1)})
    # the valve writer exists once run_suite's lifecycle client configured the controller:
    # one more process start and service discovery before it (start-up, not the loop)
    _wait_graph(probe, graph, timeout=60.0)
    common = ["--ros-args", "--params-file", str(cfg), "-p", f"duration:={duration}"]
    stats = tmp_path / "rig_plant.json"
    standin = spawn([VENV_BIN / "python", STANDIN], name="standin_rig")
    readers = {"imu": 2, **({"ride_height": 1, "delta_p": 1} if skyhook else {})}  # + recorder
    _wait_graph(probe, {"standin/accel": (0, 1), "/rig/imu": (1, 1)},
                standin=(spawn, standin, readers))
    plant = spawn([install_exe("plant"), *common, *_p("wait_state_subscribers:=0",
                                                      f"stats_path:={stats}"),
                   "-r", "valve_voltage:=/rig/valve_cmd", "-r", "sprung_accel:=standin/accel",
                   "-r", "air_spring_pressure:=standin/pressure",
                   "-r", "sprung_displacement:=standin/displacement",
                   "-r", "actuator_state:=standin/actuator_state"], name="rig_plant")
    # the road once the rig plant reads it: a realtime road waits 5 s at most for its
    # readers, and a plant that took longer to start (8 s at load 15) never had sample 0
    _wait_graph(probe, {"road_height": (0, 1)}, timeout=60.0)
    spawn([install_exe("road_profile"), *common], name="rig_road")
    if during is not None:
        during()
    assert suite.wait(90) == 0, spawn.output(suite)[-4000:]
    out = spawn.output(suite)
    assert "rig mode, no plant" in out and "complete True" in out
    assert "| rig |" in out  # the metrics table
    assert plant.wait(60) == 0, spawn.output(plant)[-3000:]  # its stats are written at exit
    st = json.loads(stats.read_text())
    run = next((tmp_path / "runs").iterdir())
    summary = re.search(r"summary: .*", (run / "pi_controller.log").read_text())
    print(f"run_suite --rig {config}: {st['latency_samples']}/{st['samples']} valve answers "
          f"reached the rig, p50/p99 {st['latency_p50_ms']:.2f}/{st['latency_p99_ms']:.2f} ms, "
          f"plant drift {st['drift_ms']:.1f} ms; controller {summary and summary.group(0)}")
    assert (run / "bag" / "metadata.yaml").exists()
    return st, out


@pytest.mark.parametrize("config", ["rig_default.yaml", "rig_accel_only.yaml"])
def test_run_suite_rig_mode_closes_the_loop_on_a_rig(spawn, install_exe, probe,
                                                     tmp_path, config, controller) -> None:
    """scripts/run_suite.sh --rig: no plant of its own; the stand-in rig is the plant.

    Behaviour: the run completed, recorded, and the controller's commands reached the
    rig's valve input; how many in time is the machine's (the realtime test below)."""
    st, _ = _run_suite_rig(spawn, install_exe, probe, tmp_path, config, BEHAVIOUR_S["run_suite"],
                           controller=controller)
    assert_answered_or_held(st)
    assert st["answers_on_time"] + st["answers_late"] >= 1  # commands reached the rig
    run = next((tmp_path / "runs").iterdir())
    assert json.loads((run / "controller.json").read_text())["controller"] == controller
    assert st["rejected_voltages"] == 0


@pytest.mark.realtime
def test_run_suite_rig_mode_answers_in_time(spawn, install_exe, probe, tmp_path) -> None:
    """This machine's speed: 7 Python processes on its cores; with the accelerometer-only
    PI 84-99 % of the answers reached the rig on a quiet 2-core machine, with
    rig_default.yaml's skyhook law (two more topics through the stand-in and the
    adapter) 91-99 % (docs/HIL.md; how many were held for want of a fresh actuator_state
    is the controller's summary line, docs/CONTROL.md, pairing)."""
    st, _ = _run_suite_rig(spawn, install_exe, probe, tmp_path, "rig_default.yaml")
    assert st["latency_samples"] >= 0.5 * st["samples"]


# -- rig mode ends whatever the rig does ----------------------------------------------
START_TIMEOUT = 4.0
IDLE_TIMEOUT = 1.5


def _rig_suite(spawn, tmp_path, start_timeout: float = 60.0, controller: str = "python"):
    return spawn(["bash", REPO_ROOT / "scripts" / "run_suite.sh", "--rig", "--duration", "2.0",
                  "--no-record", "--rig-start-timeout", str(start_timeout),
                  "--rig-idle-timeout", str(IDLE_TIMEOUT), "--out", tmp_path / "runs",
                  "--controller", controller], name="run_suite")


#: how late after its limit a node's end check may notice it (its timer, on a loaded host)
END_SLACK = 1.0
_LINE = re.compile(r"^\[\w+\] \[(\d+\.\d+)\] \[\w+\]: (.*)$", re.M)


def _stamped(log: str) -> list[tuple[float, str]]:
    """A node's log lines with their ROS time stamps (s)."""
    return [(float(t), text) for t, text in _LINE.findall(log)]


def _ended(spawn, suite, tmp_path, t0: float, limit: float, why: str) -> str:
    """run_suite ended by itself within `limit` s (a hang guard: the nodes' start-up on a
    loaded machine), as incomplete (exit 1), each node by its own timeout for `why`, timed
    on its own clock (its log's stamps), or stopped by run_suite before that was due."""
    try:
        rc = suite.wait(limit)
    except subprocess.TimeoutExpired:
        pytest.fail(f"run_suite --rig still running after {limit} s:\n"
                    + spawn.output(suite)[-3000:], pytrace=False)
    took = time.monotonic() - t0
    out = spawn.output(suite)
    print(f"run_suite --rig ended after {took:.1f} s (exit {rc})")
    assert rc == 1, out[-3000:]
    assert "complete False" in out, out[-3000:]
    run = next((tmp_path / "runs").iterdir())
    logs = {name: (run / f"{name}.log").read_text()
            for name in ("rms_metrics", "pi_controller", "rig_adapter")}
    assert f"ending before the final sample: {why}" in logs["rms_metrics"], logs["rms_metrics"]
    ends = {}
    for name, log in logs.items():
        lines = _stamped(log)
        assert lines, log
        end = next(((t, text) for t, text in lines if re.match(
            r"ending(?: before the final sample)?: ", text)), None)
        if end is None:
            continue
        took_own = end[0] - lines[0][0]  # from its first line: its start was before
        if why == "no sample arrived":
            assert f"{why} within {START_TIMEOUT:g} s" in end[1], (name, end)
            assert took_own <= START_TIMEOUT + END_SLACK, (name, took_own, log[-2000:])
        else:
            idle = re.search(rf"{why}: none for ([\d.]+) s \(limit ([\d.]+) s\)", end[1])
            assert idle, (name, end)
            assert float(idle.group(2)) == IDLE_TIMEOUT, (name, end)
            assert IDLE_TIMEOUT <= float(idle.group(1)) <= IDLE_TIMEOUT + END_SLACK, (name, end)
        ends[name] = end[0]
    # run_suite stops the rest as soon as one node exits, and the nodes start seconds apart
    # on a loaded machine (seen: the controller 2 s into its 4 s start timeout when the
    # metrics node, started earlier, ended): a node it stopped must have been stopped
    # before its own end was overdue, else it did not honour its timeout
    assert "rms_metrics" in ends, logs["rms_metrics"][-2000:]
    for name in set(logs) - set(ends):
        assert re.search(r"run_suite: \w+ exited", out), (name, out[-2000:])
        lines = _stamped(logs[name])
        last = lines[-1][0]
        if why == "no sample arrived":
            assert last - lines[0][0] < START_TIMEOUT + END_SLACK, (name, logs[name][-2000:])
        else:  # the same last sample: its idle deadline is the first ender's, give or take
            assert last - min(ends.values()) < END_SLACK, (name, logs[name][-2000:])
    assert "final command 0 V sent" in logs["pi_controller"], logs["pi_controller"][-2000:]
    return out


def test_rig_mode_ends_when_the_rig_never_starts(spawn, tmp_path, controller) -> None:
    suite = _rig_suite(spawn, tmp_path, START_TIMEOUT, controller)
    t0 = time.monotonic()
    # the nodes' start timeout, plus their start-up on a loaded machine
    _ended(spawn, suite, tmp_path, t0, START_TIMEOUT + 40.0, "no sample arrived")


def _suite_listening(probe) -> None:
    """The rig-mode suite is up: controller and metrics read the adapter's sprung_accel.

    Why: the feeder starts once the adapter reads rig/*, but a metrics node that
    subscribes after the fed samples sees none and waits for its start timeout."""
    _wait_graph(probe, {"/rig/imu": (0, 1), "/rig/valve_cmd": (1, 0), "sprung_accel": (1, 2)},
                adapter={"sprung_accel": 2})


def _feed(spawn, samples: int):
    feeder = spawn([VENV_BIN / "python", FEEDER, "--samples", str(samples)], name="rig_feeder")
    spawn.wait_for_output(feeder, f"rig: published {samples}", timeout=60)
    return feeder


def test_rig_mode_ends_when_the_rig_stops_publishing(spawn, probe, tmp_path, controller) -> None:
    suite = _rig_suite(spawn, tmp_path, controller=controller)
    _suite_listening(probe)
    _feed(spawn, 300)  # 0.3 s of a 2 s run, then silence (the rig stays up)
    t0 = time.monotonic()
    _ended(spawn, suite, tmp_path, t0, IDLE_TIMEOUT + 30.0, "samples stopped arriving")


def test_rig_mode_ends_when_the_rig_disappears(spawn, probe, tmp_path, controller) -> None:
    suite = _rig_suite(spawn, tmp_path, controller=controller)
    _suite_listening(probe)
    feeder = _feed(spawn, 300)
    os.killpg(feeder.pid, signal.SIGKILL)  # no goodbye: its readers and writers just vanish
    t0 = time.monotonic()
    _ended(spawn, suite, tmp_path, t0, IDLE_TIMEOUT + 30.0, "samples stopped arriving")


# -- the actuator channel: a ride-height sensor and a dP transducer -> actuator_state ------
#: the stand-in's LVDT (mm on x, 250 at rest, growing as the suspension extends) and its dP
#: transducer (bar, reading 0.05 bar at zero), as a user would derive them; piston_area is
#: left at its default, the paper's Sp, which is the stand-in's
ACTUATOR_PARAMS = ["actuator_enabled:=true", "ride_height_axis:=-x", "ride_height_scale:=0.001",
                   "ride_height_offset:=0.25", "delta_p_scale:=100000.0",
                   "delta_p_offset:=-5000.0"]
RATE_TAU = 0.002  # the adapter's default travel_rate_time_constant


def _through_rig_sensors(cfg, rate_time_constant: float | None) -> dict[str, float]:
    """model.simulate.run_closed_loop's loop, with the travel rate the rig path gives the law.

    None: the plant's exact rate (then this is run_closed_loop, checked below);
    otherwise model.rig.TravelRateEstimator on the sampled travel, as rig_adapter does.
    """
    from collections import deque
    from dataclasses import replace

    from pneumatic_suspension_ros.model.laws import make_law
    from pneumatic_suspension_ros.model.metrics import RunningMetrics
    from pneumatic_suspension_ros.model.rig import TravelRateEstimator
    from pneumatic_suspension_ros.model.road import make_road
    from pneumatic_suspension_ros.model.simulate import build_plant, sensor_reading

    plant = build_plant(cfg)
    road = make_road(cfg.road, cfg.run.dt, cfg.run.duration)
    law = make_law(cfg.controller, cfg.run.dt)
    metrics = RunningMetrics(cfg.run.dt)
    rate = None if rate_time_constant is None else TravelRateEstimator(rate_time_constant)
    pending = deque([0.0] * cfg.run.delay_ticks)
    dt_ns = round(cfg.run.dt * 1e9)
    for k in range(cfg.n_steps + 1):
        h = road.height_at(k)
        s = plant.sample(h)
        reading = sensor_reading(s)
        if rate is not None:
            reading = replace(reading,
                              travel_rate=rate.update(k * dt_ns, reading.suspension_travel))
        pending.append(law.update(reading))
        u = pending.popleft()
        metrics.update(s)
        if k < cfg.n_steps:
            plant.step(u, h)
    return metrics.summary()


def test_lockstep_skyhook_through_ride_height_and_delta_p(spawn, install_exe, probe,
                                                          tmp_path, controller) -> None:
    """plant -> stand-in (LVDT in mm, dP in bar) -> adapter -> skyhook controller -> plant.

    What is compared, and why: the law reads the travel rate, which a rig
    does not measure; the adapter derives it from the ride-height samples
    (a backward difference filtered with tau = 2 ms), the offline core uses
    the plant's exact rate. So the lockstep run must equal, to 1e-9 (unit
    round-off only), the core's loop with that same estimator in it; and that
    loop must stay close to run_closed_loop: on this road (random, 1 s, RIG_D1,
    d = 0) the estimator's lag (dt/2 + tau) costs +0.4 % max and +2.4 % RMS
    sprung acceleration, +3.2 % max and +3.9 % RMS displacement, +1.6 % max
    travel (measured offline; the bare difference, tau = 0, costs a quarter of
    that), hence the 6 % bound.
    """
    from pneumatic_suspension_ros.model.config_io import save_suite_config
    from pneumatic_suspension_ros.model.designs import RIG_D1
    from pneumatic_suspension_ros.model.rig import PAPER_PISTON_AREA

    base = load_suite_config(REPO_ROOT / "config" / "case2_random_integrated.yaml")
    cfg = base.replace(controller=RIG_D1,
                       run=base.run.replace(duration=1.0, mode="lockstep",
                                            actuation_delay_ticks=0))
    assert cfg.actuator.Sp == PAPER_PISTON_AREA  # the stand-in's piston, the adapter's default
    params = tmp_path / "skyhook_rig.yaml"
    save_suite_config(cfg, params, "skyhook through the rig path")
    exact = run_closed_loop(cfg, record=False).metrics
    assert _through_rig_sensors(cfg, None) == exact  # the loop below is the core's loop
    derived = _through_rig_sensors(cfg, RATE_TAU)

    common = ["--ros-args", "--params-file", str(params)]
    summary = tmp_path / "metrics.json"
    standin = spawn([VENV_BIN / "python", STANDIN], name="standin_rig")
    adapter = spawn([install_exe("rig_adapter"), *common, *_p(*ADAPTER_PARAMS, *ACTUATOR_PARAMS)],
                    name="rig_adapter")
    ctrl = spawn([install_exe(CONTROLLER_EXES[controller]), *common,
                  "-r", "valve_voltage:=rig/valve_cmd"], name="pi_controller")
    metrics = spawn([install_exe("rms_metrics"), *common, *_p(f"summary_path:={summary}")],
                    name="rms_metrics")
    spawn([install_exe("road_profile"), *common], name="road_profile")
    _wait_graph(probe, {"rig/imu": (1, 1), "rig/ride_height": (1, 1), "rig/delta_p": (1, 1),
                        "sprung_accel": (1, 1), "actuator_state": (1, 1),
                        "rig/valve_cmd": (1, 0), "standin/accel": (0, 1),
                        "standin/actuator_state": (0, 1)},
                standin=(spawn, standin, {"imu": 1, "ride_height": 1, "delta_p": 1}),
                adapter={"sprung_accel": 1, "actuator_state": 1})
    # (rms_metrics subscribes suspension_state once the plant is there; the plant waits)
    plant = spawn([install_exe("plant"), *common, *_p("wait_actuator_subscribers:=1"),
                   *PLANT_AS_RIG, "-r", "actuator_state:=standin/actuator_state"],
                  name="plant_as_rig")
    assert plant.wait(80) == 0, spawn.output(plant)[-3000:]
    assert metrics.wait(20) == 0, spawn.output(metrics)[-3000:]
    got = json.loads(summary.read_text())
    assert got["complete"] and got["missing"] == 0
    assert spawn.stop(ctrl) == 0
    log = spawn.output(ctrl)
    n = cfg.n_steps + 1
    assert "law skyhook" in log and f"answered {n} samples" in log, log[-2000:]
    assert "unpaired sprung_accel 0, actuator_state 0" in log, log[-2000:]
    assert spawn.stop(adapter) == 0
    # every actuator_state sample had the dP of its own sample (the stand-in sends it first)
    assert f"actuator_state {n} published, 0 with an older delta_p" in spawn.output(adapter)

    keys = ("sprung_accel_rms", "sprung_accel_max", "sprung_displacement_rms",
            "sprung_displacement_max", "suspension_travel_max", "actuator_force_rms",
            "valve_voltage_rms")
    for key in keys:
        assert got["metrics"][key] == pytest.approx(derived[key], rel=1e-9, abs=1e-12), key
    print("rig path (derived travel rate) vs run_closed_loop (exact rate): "
          + ", ".join(f"{k} {derived[k] / exact[k] - 1:+.2%}" for k in keys))
    assert derived["sprung_accel_rms"] != exact["sprung_accel_rms"]  # the estimator is in it
    for key in keys[:5]:
        assert got["metrics"][key] == pytest.approx(exact[key], rel=0.06), key
