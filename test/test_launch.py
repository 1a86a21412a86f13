"""pneumatic_suspension_ros.launch: process start/stop, the suite graph, running a graph.

No ROS: the "nodes" here are small Python processes that behave like the
suite's (exit by themselves, wait for SIGINT, ignore it, leave a child), so
each stop rule and end rule is checked in well under a second of CPU.
"""

from __future__ import annotations

import io
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from pneumatic_suspension_ros.launch import __main__ as launch_cli
from pneumatic_suspension_ros.launch.graph import (
    DRAIN_AFTER,
    SAMPLE_TOPICS,
    EndRule,
    Graph,
    NodeSpec,
    RigOptions,
    recorded_topics,
    rig_graph,
    subscriber_counts,
    suite_graph,
)
from pneumatic_suspension_ros.launch.procs import (
    ProcessGroup,
    StopDeadlines,
    _die_with_parent,
    ros_environ,
)
from pneumatic_suspension_ros.launch.run import Interrupted, run_graph, shell_code
from pneumatic_suspension_ros.run_params import parse_setting

PY = sys.executable
#: prints "up", then waits for SIGINT and exits 0 (a node stopped at the end of a run)
WAITS = ("import signal, sys, time\n"
         "signal.signal(signal.SIGINT, lambda *a: sys.exit(0))\n"
         "print('up', flush=True)\n"
         "while True: time.sleep(0.01)\n")
#: ignores SIGINT (a node wedged in the middleware): only SIGTERM ends it
DEAF = ("import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "print('up', flush=True)\nwhile True: time.sleep(0.01)\n")
#: ignores SIGINT and SIGTERM: only SIGKILL ends it
STUBBORN = ("import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"
            "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
            "print('up', flush=True)\nwhile True: time.sleep(0.01)\n")


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purposes
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def wait_printed(proc, text: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while text not in proc.output():
        assert proc.poll() is None, proc.output()
        assert time.monotonic() < deadline, f"{proc.name} never printed {text!r}"
        time.sleep(0.01)


# ------------------------------------------------------------------ procs

def test_stop_escalates_sigint_sigterm_sigkill_within_the_deadlines(tmp_path):
    group = ProcessGroup(tmp_path, deadlines=StopDeadlines(interrupt=0.5, terminate=0.5,
                                                           kill=2.0))
    polite = group.start([PY, "-c", WAITS], name="polite")
    deaf = group.start([PY, "-c", DEAF], name="deaf")
    stubborn = group.start([PY, "-c", STUBBORN], name="stubborn")
    for proc in (polite, deaf, stubborn):
        wait_printed(proc, "up")
    codes = group.stop_all()
    assert codes == {"polite": 0, "deaf": -signal.SIGTERM, "stubborn": -signal.SIGKILL}
    assert group.procs == []
    assert (tmp_path / "polite.log").read_text() == "up\n"


def test_a_leader_that_exited_has_its_leftover_group_killed(tmp_path):
    group = ProcessGroup(tmp_path)
    leader = group.start([PY, "-c", "import subprocess, sys\n"
                          f"p = subprocess.Popen([sys.executable, '-c', {STUBBORN!r}])\n"
                          "print(p.pid, flush=True)\n"], name="leader")
    assert leader.wait(20) == 0
    child = int(leader.output().split()[0])
    assert alive(child)
    assert group.stop(leader) == 0
    deadline = time.monotonic() + 5
    while alive(child) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not alive(child), "the leader's child outlived stop()"


def test_a_node_dies_with_its_starter_even_on_sigkill(tmp_path):
    """A SIGKILLed run_suite.sh (a test's timeout) must not leave its nodes running.

    Why: nodes lead their own sessions, so killing the starter's group did
    not reach them; a SCHED_FIFO plant left that way ran on for 14 minutes.
    """
    starter_code = ("import sys, time\n"
                    "from pathlib import Path\n"
                    "from pneumatic_suspension_ros.launch.procs import ProcessGroup\n"
                    f"group = ProcessGroup(Path({str(tmp_path)!r}))\n"
                    f"node = group.start([sys.executable, '-c', {WAITS!r}], name='node')\n"
                    "print(node.pid, flush=True)\n"
                    "time.sleep(600)\n")
    group = ProcessGroup(tmp_path / "outer")
    starter = group.start([PY, "-c", starter_code], name="starter",
                          env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    wait_printed(starter, "\n")
    node_pid = int(starter.output().split()[0])
    node_log = tmp_path / "node.log"
    deadline = time.monotonic() + 20
    while "up" not in node_log.read_text() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert alive(node_pid)
    os.kill(starter.pid, signal.SIGKILL)
    assert starter.wait(20) == -signal.SIGKILL
    deadline = time.monotonic() + 10
    while alive(node_pid) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not alive(node_pid), "the node outlived its SIGKILLed starter"
    group.stop_all()


@pytest.mark.parametrize("parent_is_starter", [True, False])
def test_a_child_whose_starter_is_already_gone_terminates_itself(parent_is_starter):
    """The check after prctl compares with the starter's pid read before the fork.

    Why not "getppid() == 1": an orphan goes to a subreaper (not pid 1), and
    a starter may be pid 1 itself (a container's init), where every child
    would have killed itself at start."""
    pid = os.fork()
    if pid == 0:  # the child: as LoggedProcess's preexec_fn runs, before exec
        try:
            _die_with_parent(os.getppid() if parent_is_starter else os.getppid() + 1_000_000)
            time.sleep(0.5)  # a SIGTERM, if sent, lands here
        finally:
            os._exit(0)
    _, status = os.waitpid(pid, 0)
    if parent_is_starter:
        assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
    else:
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGTERM


def test_the_context_manager_stops_everything_even_on_error(tmp_path):
    with pytest.raises(RuntimeError, match="boom"):
        with ProcessGroup(tmp_path) as group:
            proc = group.start([PY, "-c", WAITS], name="n")
            wait_printed(proc, "up")
            raise RuntimeError("boom")
    assert proc.returncode == 0


def test_a_second_process_of_one_name_gets_its_own_log(tmp_path):
    group = ProcessGroup(tmp_path)
    a = group.start([PY, "-c", "print('a')"], name="node")
    b = group.start([PY, "-c", "print('b')"], name="node")
    assert (a.name, b.name) == ("node", "node-2")
    assert a.wait(20) == b.wait(20) == 0
    assert (a.output(), b.output()) == ("a\n", "b\n")
    with pytest.raises(ValueError, match="empty command"):
        group.start([], name="x")


def test_ros_environ_isolates_a_domain_on_this_host():
    base = {"ROS_LOCALHOST_ONLY": "1", "ROS_STATIC_PEERS": "10.0.0.2", "PATH": "/bin",
            "FASTDDS_DEFAULT_PROFILES_FILE": "/x.xml", "ROS_DOMAIN_ID": "0"}
    env = ros_environ(base, 42, Path("/tmp/t"))
    assert env["ROS_DOMAIN_ID"] == "42" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert not {"ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS", "FASTDDS_DEFAULT_PROFILES_FILE"} & set(env)
    assert env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp" and env["PATH"] == "/bin"
    assert env["ROS_LOG_DIR"] == "/tmp/t/ros_log" and env["PYTHONUNBUFFERED"] == "1"
    networked = ros_environ(base, 7, network=True, rmw="rmw_cyclonedds_cpp")
    assert networked["ROS_STATIC_PEERS"] == "10.0.0.2" and "ROS_LOG_DIR" not in networked
    assert networked["RMW_IMPLEMENTATION"] == "rmw_cyclonedds_cpp"
    with pytest.raises(ValueError, match="233"):
        ros_environ(base, 233)
    with pytest.raises(ValueError, match="interrupt"):
        StopDeadlines(interrupt=-1.0)


# ------------------------------------------------------------------ graph

@pytest.mark.parametrize(("configuration", "record", "needs", "record_all", "want"), [
    # (valve, road, state, accel, displacement, pressure, actuator)
    ("passive", False, False, False, (0, 1, 1, 0, 0, 0, 0)),
    # the default bag: the loop's topics and suspension_state, not the topics repeating it
    ("passive", True, False, False, (1, 2, 2, 1, 0, 0, 0)),
    ("pneumatic", True, False, False, (1, 2, 2, 1, 0, 0, 0)),
    ("integrated", False, False, False, (1, 1, 1, 1, 0, 0, 0)),
    ("integrated", True, False, False, (2, 2, 2, 2, 0, 0, 0)),
    ("integrated", False, True, False, (1, 1, 1, 1, 0, 0, 1)),
    ("integrated", True, True, False, (2, 2, 2, 2, 0, 0, 2)),
    # --record-all: run_suite.sh's table before it moved here
    ("passive", True, False, True, (1, 2, 2, 1, 1, 1, 0)),
    ("pneumatic", True, False, True, (1, 2, 2, 1, 1, 1, 0)),
    ("integrated", True, False, True, (2, 2, 2, 2, 1, 1, 1)),
    ("integrated", True, True, True, (2, 2, 2, 2, 1, 1, 2)),
    ("integrated", False, True, True, (1, 1, 1, 1, 0, 0, 1)),  # nothing recorded
])
def test_every_lockstep_writer_waits_for_each_of_its_readers(configuration, record, needs,
                                                             record_all, want):
    c = subscriber_counts(configuration, record, needs, record_all=record_all)
    got = (c["pi_controller"]["wait_valve_subscribers"], c["road_profile"]["wait_subscribers"],
           c["plant"]["wait_state_subscribers"], c["plant"]["wait_accel_subscribers"],
           c["plant"]["wait_displacement_subscribers"], c["plant"]["wait_pressure_subscribers"],
           c["plant"]["wait_actuator_subscribers"])
    assert got == want



def test_metrics_on_sprung_topics_are_waited_for_on_each_topic_they_read():
    """rms_metrics with source sprung_topics reads sprung_accel and sprung_displacement, not
    suspension_state: the plant waits for it there (a displacement reader left out lost
    the first 103 samples)."""
    c = subscriber_counts("integrated", False, False, "sprung_topics")["plant"]
    assert (c["wait_state_subscribers"], c["wait_accel_subscribers"],
            c["wait_displacement_subscribers"], c["wait_pressure_subscribers"]) == (0, 2, 1, 0)
    with pytest.raises(ValueError, match="'imu'"):
        subscriber_counts("integrated", False, False, "imu")

def test_the_suite_graph_starts_readers_first_and_ends_with_plant_then_metrics(tmp_path):
    g = suite_graph(configuration="integrated", mode="realtime", record=True,
                    needs_actuator=False, params=tmp_path / "p.yaml", run_dir=tmp_path,
                    label="case2_random_integrated", case_name="random", prio=20)
    assert g.names() == ("rms_metrics", "pi_controller", "bag_recorder", "road_profile", "plant")
    assert [(r.node, r.timeout) for r in g.ends] == [("plant", None), ("rms_metrics", 10.0),
                                                     ("road_profile", 10.0)]
    assert g.ends[0].then_stop == ("pi_controller",)
    sets = g.sets()
    assert f"rms_metrics.summary_path={tmp_path / 'metrics.json'}" in sets
    assert "plant.wait_accel_subscribers=2" in sets and "pi_controller.sched_priority=20" in sets
    assert not any(s.startswith("rms_metrics.sched_priority") for s in sets)
    words = " ".join(g.nodes[2].args)
    assert "'suspension_state'" in words and "'/diagnostics'" in words and "case=random" in words
    # drained right after the controller's answer, which every recording holds
    assert "drain_after:=valve_voltage" in words
    assert all(DRAIN_AFTER in recorded_topics(c, n, a) for c in ("passive", "integrated")
               for n in (False, True) for a in (False, True))
    assert "actuator_state" not in recorded_topics("pneumatic")
    assert "actuator_state" not in recorded_topics("integrated")  # the PI law does not read it
    assert "actuator_state" in recorded_topics("integrated", needs_actuator=True)
    assert "actuator_state" not in recorded_topics("pneumatic", True, record_all=True)
    assert set(recorded_topics("integrated", record_all=True)) == {
        *SAMPLE_TOPICS, "actuator_state", "suspension_metrics", "/diagnostics"}


def test_every_topic_the_recorder_reads_is_one_the_plant_waits_for(tmp_path):
    """The graph's recorder topics and the plant's waits agree (a recorded topic the plant
    did not wait for loses its first samples; a waited one never recorded stalls lockstep)."""
    plant_topic = {"wait_state_subscribers": "suspension_state",
                   "wait_accel_subscribers": "sprung_accel",
                   "wait_displacement_subscribers": "sprung_displacement",
                   "wait_pressure_subscribers": "air_spring_pressure",
                   "wait_actuator_subscribers": "actuator_state"}
    for record_all in (False, True):
        for needs in (False, True):
            with_rec = subscriber_counts("integrated", True, needs, record_all=record_all)
            without = subscriber_counts("integrated", False, needs)
            by_recorder = {plant_topic[k] for k, n in with_rec["plant"].items()
                           if n > without["plant"][k]}
            topics = set(recorded_topics("integrated", needs, record_all))
            assert by_recorder == topics & set(plant_topic.values()), (record_all, needs)
            g = suite_graph(configuration="integrated", mode="lockstep", record=True,
                            needs_actuator=needs, params=tmp_path / "p.yaml", run_dir=tmp_path,
                            label="x", record_all=record_all)
            words = " ".join(g.nodes[2].args)
            assert all(f"'{t}'" in words for t in topics)
            assert ("'sprung_displacement'" in words) == record_all
    with pytest.raises(ValueError, match="'active'"):
        suite_graph(configuration="active", mode="lockstep", record=False, needs_actuator=False,
                    params=tmp_path, run_dir=tmp_path, label="x")


def test_the_rig_graph_remaps_to_the_rig_and_bounds_the_run(tmp_path):
    g = rig_graph(params=tmp_path / "p.yaml", run_dir=tmp_path, needs_actuator=True, record=True,
                  duration="2.0", run_seconds=2.0, prio=20,
                  rig=RigOptions(ns="/bench", start_timeout=4.0, idle_timeout=1.5))
    assert g.names() == ("rms_metrics", "pi_controller", "bag_recorder", "rig_adapter")
    (end,) = g.ends
    assert (end.node, end.timeout, end.overdue_fails) == ("rms_metrics", 27.0, True)
    args = {n.name: " ".join(n.args) for n in g.nodes}
    assert "-r valve_voltage:=/bench/valve_cmd" in args["pi_controller"]
    assert "pi_controller:sched_priority:=20" in args["pi_controller"]
    assert "sched_priority" not in args["rms_metrics"]
    assert "-r rig/ride_height:=/bench/ride_height" in args["rig_adapter"]
    assert "rig_adapter:start_timeout:=4 " in args["rig_adapter"]
    assert "idle_timeout:=1.5" in args["rms_metrics"]
    assert "'/bench/delta_p'" in args["bag_recorder"] and "'actuator_state'" in args["bag_recorder"]
    assert "drain_after:=/bench/valve_cmd" in args["bag_recorder"]
    assert "'/bench/valve_cmd'" in args["bag_recorder"]
    bare = rig_graph(params=tmp_path, run_dir=tmp_path, needs_actuator=False, record=False,
                     duration=None, run_seconds=10.0, rig=RigOptions(adapter=False))
    args = {n.name: " ".join(n.args) for n in bare.nodes}
    assert set(args) == {"rms_metrics", "pi_controller"}
    assert "-r sprung_accel:=/rig/sprung_accel" in args["pi_controller"]
    assert "duration" not in args["pi_controller"]
    assert bare.ends[0].timeout == 10 + 60 + 5 + 20
    with pytest.raises(ValueError, match="idle_timeout"):
        RigOptions(idle_timeout=0.0)


def test_the_wake_setting_reaches_plant_and_controller_as_a_string(tmp_path):
    """--cpu-wake-latency: auto leaves the nodes' own default; on/off go to plant and
    pi_controller quoted (bare YAML reads on/off as booleans, which the string
    parameter refuses), in the params file and on the rig's command lines alike."""
    common = dict(configuration="integrated", mode="realtime", record=False,
                  needs_actuator=False, params=tmp_path / "p.yaml", run_dir=tmp_path, label="x")
    assert not any(".cpu_wake_latency=" in s for s in suite_graph(**common).sets())
    sets = suite_graph(**common, wake="off").sets()
    assert {s for s in sets if ".cpu_wake_latency=" in s} == {
        'plant.cpu_wake_latency="off"', 'pi_controller.cpu_wake_latency="off"'}
    # run_suite writes them with run_params --set: they must come back as the string
    assert {parse_setting(s) for s in sets if ".cpu_wake_latency=" in s} == {
        ("plant", "cpu_wake_latency", "off"), ("pi_controller", "cpu_wake_latency", "off")}
    rig = rig_graph(params=tmp_path / "p.yaml", run_dir=tmp_path, needs_actuator=False,
                    record=False, duration=None, run_seconds=2.0, wake="on",
                    rig=RigOptions(adapter=False))
    args = {n.name: n.args for n in rig.nodes}
    assert 'pi_controller:cpu_wake_latency:="on"' in args["pi_controller"]
    assert not any("cpu_wake_latency:=" in a for a in args["rms_metrics"])
    for bad in ("sometimes", "ON"):
        with pytest.raises(ValueError, match=repr(bad)):
            suite_graph(**common, wake=bad)
        with pytest.raises(ValueError, match=repr(bad)):
            rig_graph(params=tmp_path, run_dir=tmp_path, needs_actuator=False, record=False,
                      duration=None, run_seconds=2.0, wake=bad, rig=RigOptions())


def test_the_cli_prints_the_graphs_node_parameters(tmp_path, capsys):
    assert launch_cli.main(["sets", "--configuration", "pneumatic", "--mode", "lockstep",
                            "--record", "0", "--needs-actuator", "0", "--run-dir", str(tmp_path),
                            "--label", "L"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "road_profile.wait_subscribers=1" in lines and "rms_metrics.label=L" in lines
    with pytest.raises(SystemExit):
        launch_cli.main(["sets", "--configuration", "pneumatic", "--mode", "lockstep",
                         "--record", "2", "--needs-actuator", "0", "--run-dir", "x", "--label", "L"])


# ------------------------------------------------------------------ run_graph

def after_up(tmp_path: Path, *names: str, then: str = "pass") -> str:
    """A fake end node that ends only once ``names`` printed 'up' (their handlers are set).

    Why: a Python process signalled before it installed its SIGINT handler dies of
    KeyboardInterrupt (exit 130), which is a start-up race, not the rule under test.
    """
    logs = [str(tmp_path / f"{n}.log") for n in names]
    return ("import pathlib, time\n"
            f"for log in {logs!r}:\n"
            "    while 'up' not in (pathlib.Path(log).read_text() if pathlib.Path(log).exists()"
            " else ''):\n"
            "        time.sleep(0.01)\n"
            f"{then}\n")


def fake_graph(scripts: dict[str, str], ends: tuple[EndRule, ...]) -> tuple[Graph, dict]:
    return Graph(tuple(NodeSpec(n, n) for n in scripts), ends), scripts


def run_fake(tmp_path, scripts, ends, stop_grace: float = 1.0, **kw):
    graph, scripts = fake_graph(scripts, ends)
    group = ProcessGroup(tmp_path, deadlines=StopDeadlines(1.0, 1.0, 2.0))
    err = io.StringIO()
    result = run_graph(graph, group, lambda exe: [PY, "-c", scripts[exe]], err=err,
                       stop_grace=stop_grace, **kw)
    assert group.procs == []
    return result, err.getvalue()


def test_a_run_waits_for_its_end_nodes_then_stops_the_rest(tmp_path):
    result, err = run_fake(tmp_path, {
        "metrics": "import time; time.sleep(0.3)", "controller": WAITS, "deaf": DEAF,
        "plant": after_up(tmp_path, "controller", "deaf")},
        (EndRule("plant", None), EndRule("metrics", 10.0)))
    assert result.codes == {"plant": 0, "metrics": 0, "controller": 0, "deaf": 143}
    assert result.failed == ["deaf"] and not result.ok
    assert err == "run_suite: deaf exited with 143\n"
    assert shell_code(-9) == 137


def test_after_a_failed_node_the_next_end_node_gets_one_second(tmp_path):
    t0 = time.monotonic()
    result, err = run_fake(tmp_path, {"metrics": WAITS,
                                      "plant": after_up(tmp_path, "metrics",
                                                        then="raise SystemExit(1)")},
                           (EndRule("plant", None), EndRule("metrics", 30.0)))
    assert time.monotonic() - t0 < 25.0  # not the 30 s the rule would give
    assert result.codes == {"plant": 1, "metrics": 0} and result.failed == ["plant"]
    assert "plant exited with 1" in err


def test_an_overdue_end_node_is_stopped_and_fails_the_run(tmp_path):
    result, err = run_fake(tmp_path, {"metrics": WAITS, "starter": after_up(tmp_path, "metrics")},
                           (EndRule("starter", None),
                            EndRule("metrics", 0.5, overdue_fails=True, message="too long")))
    assert result.overdue == ["metrics"] and not result.ok
    assert result.codes == {"metrics": 0, "starter": 0}
    assert err == "run_suite: too long\n"


def test_an_interrupt_stops_every_node(tmp_path):
    calls = iter(range(10**6))
    graph, scripts = fake_graph({"a": WAITS, "b": STUBBORN}, (EndRule("a", None),))
    group = ProcessGroup(tmp_path, deadlines=StopDeadlines(0.5, 0.5, 2.0))
    with pytest.raises(Interrupted):
        run_graph(graph, group, lambda exe: [PY, "-c", scripts[exe]],
                  interrupted=lambda: next(calls) > 3)
    assert group.procs == []
    assert not [p for p in Path("/proc").iterdir() if p.name.isdigit()
                and _is_ours(p, scripts["b"])], "a node outlived the interrupted run"


def _is_ours(proc_dir: Path, script: str) -> bool:
    try:
        return script.encode() in (proc_dir / "cmdline").read_bytes() and \
            (proc_dir / "stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_then_stop_nodes_get_sigint_when_their_end_node_ended(tmp_path):
    """The suite's rule: controller and road stop with the plant, not after rms_metrics."""
    stamp = ("import signal, sys, time\n"
             "def bye(*a):\n"
             "    print('stopped', time.time(), flush=True); sys.exit(0)\n"
             "signal.signal(signal.SIGINT, bye)\n"
             "print('up', flush=True)\n"
             "while True: time.sleep(0.01)\n")
    late = "import time; time.sleep(1.5); print('ended', time.time(), flush=True)"
    result, _ = run_fake(tmp_path, {"metrics": late, "controller": stamp,
                                    "plant": after_up(tmp_path, "controller")},
                         (EndRule("plant", None, then_stop=("controller",)),
                          EndRule("metrics", 20.0)))
    assert result.ok and result.codes == {"plant": 0, "metrics": 0, "controller": 0}
    stopped = float((tmp_path / "controller.log").read_text().split()[2])
    ended = float((tmp_path / "metrics.log").read_text().split()[1])
    assert stopped < ended, (stopped, ended)


def test_a_node_already_told_to_stop_gets_no_second_sigint(tmp_path):
    """A second SIGINT means "leave now" to a node (no final 0 V): never sent by a stop."""
    slow = ("import signal, sys, time\n"
            "seen = []\n"
            "def on_int(*a):\n"
            "    if seen: sys.exit(3)\n"
            "    seen.append(1)\n"
            "signal.signal(signal.SIGINT, on_int)\n"
            "print('up', flush=True)\n"
            "while not seen: time.sleep(0.01)\n"
            "time.sleep(0.5)\n")  # its last word takes a while
    # (the final stop's SIGINT comes while it is still saying it; it gets 20 s to finish)
    result, err = run_fake(tmp_path, {"metrics": "pass", "controller": slow,
                                      "plant": after_up(tmp_path, "controller")},
                           (EndRule("plant", None, then_stop=("controller",)),
                            EndRule("metrics", 20.0)), stop_grace=20.0)
    assert result.codes == {"plant": 0, "metrics": 0, "controller": 0}, err


# ------------------------------------------------------------------ lifecycle bring-up

class FakeLifecycle:
    """A LifecycleDriver that records what it was asked, and which nodes had started."""

    def __init__(self, tmp_path: Path, refuse: str = "", gone: str = "") -> None:
        self.tmp_path = tmp_path
        self.refuse = refuse
        self.gone = gone  # its activate waits, as a service client does, until it ended
        self.calls: list[tuple[str, str, tuple[str, ...]]] = []
        self.group: ProcessGroup | None = None  # the run's (_run_fake): who got SIGINT
        #: nodes asked to deactivate after their SIGINT (the run must ask before it)
        self.signalled_first: list[str] = []

    def _started(self) -> tuple[str, ...]:
        return tuple(sorted(p.stem for p in self.tmp_path.glob("*.log")))

    def configure(self, node: str, leave_inactive: bool, alive=lambda: True) -> str:
        self.calls.append(("configure_only" if leave_inactive else "configure", node,
                           self._started()))
        if node == self.refuse:
            raise RuntimeError(f"/{node}: configure refused; state unconfigured")
        return f"{node}: configured"

    def activate(self, node: str, alive=lambda: True) -> str:
        self.calls.append(("activate", node, self._started()))
        if node == self.gone:
            deadline = time.monotonic() + 10.0
            while alive():
                assert time.monotonic() < deadline, f"{node} still alive after 10 s"
                time.sleep(0.01)
            raise RuntimeError(f"/{node} ended while its lifecycle service was asked")
        return f"{node}: active"

    def disengage(self, node: str) -> str | None:
        self.calls.append(("disengage", node, ()))
        if self.group is not None and self.group.get(node).interrupted:
            self.signalled_first.append(node)
        return f"{node}: deactivated"

    def close(self) -> None:
        pass


def _managed_fake(tmp_path, driver, activate: bool = True):
    scripts = {"controller": WAITS, "plant": after_up(tmp_path, "controller")}
    graph = Graph(tuple(NodeSpec(n, n) for n in scripts),
                  (EndRule("plant", None, then_stop=("controller",)),),
                  managed={"controller": activate})
    return _run_fake(tmp_path, driver, graph, scripts)


def _run_fake(tmp_path, driver, graph, scripts):
    group = ProcessGroup(tmp_path, deadlines=StopDeadlines(1.0, 1.0, 2.0))
    err, out = io.StringIO(), io.StringIO()
    driver.group = group
    result = run_graph(graph, group, lambda exe: [PY, "-c", scripts[exe]], err=err, out=out,
                       stop_grace=1.0, lifecycle=driver)
    assert group.procs == []
    return result, err.getvalue(), out.getvalue()


def test_managed_nodes_are_configured_before_the_next_starts_and_disengaged_first(tmp_path):
    driver = FakeLifecycle(tmp_path)
    result, err, out = _managed_fake(tmp_path, driver)
    assert result.ok and result.codes == {"plant": 0, "controller": 0}, err
    # configured once started, before the plant existed; activated once every node
    # started; deactivated at the end, before its SIGINT
    assert driver.calls == [("configure", "controller", ("controller",)),
                            ("activate", "controller", ("controller", "plant")),
                            ("disengage", "controller", ())]
    assert driver.signalled_first == []  # (no first_off here: then_stop's node itself)
    assert out == ("run_suite: controller: configured\nrun_suite: controller: active\n"
                   "run_suite: controller: deactivated\n")


def test_activation_in_the_graphs_order_and_the_controller_deactivated_first(tmp_path):
    """The suite's order: plant, controller, road on; controller off first, then the rest
    (reverse activation) before the nodes still running stop."""
    scripts = {"controller": WAITS, "road": WAITS, "plant": WAITS, "metrics": "pass"}
    graph = Graph(tuple(NodeSpec(n, n) for n in scripts), (EndRule("metrics", 10.0),),
                  managed={"controller": True, "road": True, "plant": True},
                  activation=("plant", "controller", "road"), first_off="controller")
    driver = FakeLifecycle(tmp_path)
    result, err, _ = _run_fake(tmp_path, driver, graph, scripts)
    assert result.ok, err
    assert [(c[0], c[1]) for c in driver.calls] == [
        ("configure", "controller"), ("configure", "road"), ("configure", "plant"),
        ("activate", "plant"), ("activate", "controller"), ("activate", "road"),
        ("disengage", "controller"), ("disengage", "road"), ("disengage", "plant")]
    assert driver.signalled_first == []


def test_a_refused_bring_up_fails_the_run_and_starts_nothing_more(tmp_path):
    driver = FakeLifecycle(tmp_path, refuse="controller")
    result, err, _ = _managed_fake(tmp_path, driver, activate=False)
    assert result.failed == ["controller"] and not result.ok
    assert "run_suite: controller: /controller: configure refused; state unconfigured" in err
    assert not (tmp_path / "plant.log").exists()
    assert [c[0] for c in driver.calls] == ["configure_only"]


def test_a_node_that_ended_before_its_activation_is_skipped_and_the_run_goes_on(tmp_path):
    """A rig run's controller ends by its own start timeout while a slow node still starts:
    run_suite says so and goes on to the end rules, instead of waiting out its client's
    service timeout (60 s) for a process that is gone."""
    scripts = {"controller": after_up(tmp_path, "plant"), "plant": WAITS,
               "metrics": after_up(tmp_path, "plant")}
    graph = Graph(tuple(NodeSpec(n, n) for n in scripts), (EndRule("metrics", 10.0),),
                  managed={"controller": True, "plant": True},
                  activation=("plant", "controller"), first_off="controller")
    driver = FakeLifecycle(tmp_path, gone="controller")
    t0 = time.monotonic()
    result, err, out = _run_fake(tmp_path, driver, graph, scripts)
    assert time.monotonic() - t0 < 8.0
    assert result.ok and result.codes == {"metrics": 0, "controller": 0, "plant": 0}, err
    assert "run_suite: controller: ended (exit 0) before activate; its log says why\n" in out
    # never deactivated: it was never active
    assert [(c[0], c[1]) for c in driver.calls] == [
        ("configure", "controller"), ("configure", "plant"), ("activate", "plant"),
        ("activate", "controller"), ("disengage", "plant")]


def test_a_node_that_ended_before_its_configure_fails_the_run(tmp_path):
    scripts = {"controller": "import sys; sys.exit(3)", "plant": WAITS}
    graph = Graph(tuple(NodeSpec(n, n) for n in scripts), (EndRule("plant", 1.0),),
                  managed={"controller": True})

    class Slow(FakeLifecycle):
        def configure(self, node: str, leave_inactive: bool, alive=lambda: True) -> str:
            deadline = time.monotonic() + 10.0
            while alive():
                assert time.monotonic() < deadline
                time.sleep(0.01)
            raise RuntimeError("no such service")

    result, err, _ = _run_fake(tmp_path, Slow(tmp_path), graph, scripts)
    assert result.failed == ["controller"], err
    assert "run_suite: controller: ended (exit 3) before configure; its log says why" in err
    assert not (tmp_path / "plant.log").exists()


def test_a_graph_with_managed_nodes_needs_a_driver(tmp_path):
    graph = Graph((NodeSpec("c", "c"),), (), managed={"c": True})
    with pytest.raises(ValueError, match="managed nodes c need a lifecycle driver"):
        run_graph(graph, ProcessGroup(tmp_path), lambda exe: [PY, "-c", WAITS])


def test_engage_sets_autostart_off_and_what_the_launch_activates(tmp_path):
    common = dict(configuration="integrated", mode="lockstep", record=False,
                  needs_actuator=False, params=tmp_path / "p.yaml", run_dir=tmp_path, label="x")
    assert suite_graph(**common).managed == {}
    assert not any(".autostart=" in s for s in suite_graph(**common).sets())
    auto = suite_graph(**common, engage="auto")
    assert auto.managed == {"pi_controller": True, "road_profile": True, "plant": True}
    assert auto.activation_order() == ("plant", "pi_controller", "road_profile")
    assert auto.deactivation_order() == ("pi_controller", "road_profile", "plant")
    for node in auto.managed:
        assert f"{node}.autostart=false" in auto.sets()
    assert suite_graph(**common, engage="manual").managed == {
        "pi_controller": False, "road_profile": True, "plant": True}
    with pytest.raises(ValueError, match="engage must be one of autostart, auto, manual, "
                                         "not 'later'"):
        suite_graph(**common, engage="later")
    rig = rig_graph(params=tmp_path / "p.yaml", run_dir=tmp_path, needs_actuator=False,
                    record=False, duration=None, run_seconds=1.0, rig=RigOptions(),
                    engage="manual")
    assert rig.managed == {"pi_controller": False, "rig_adapter": True}
    assert rig.activation_order() == ("rig_adapter", "pi_controller")
    assert rig.deactivation_order() == ("pi_controller", "rig_adapter")
    ctrl = next(n for n in rig.nodes if n.name == "pi_controller")
    assert "pi_controller:autostart:=false" in ctrl.args
    adapter = next(n for n in rig.nodes if n.name == "rig_adapter")
    assert "rig_adapter:autostart:=false" in adapter.args
    other = next(n for n in rig.nodes if n.name == "rms_metrics")
    assert not any(":autostart:=" in a for a in other.args)
