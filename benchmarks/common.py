"""What every benchmark shares: the install, its environment, child processes, the load, the report.

Why one module: each benchmark is a measurement and its printout; the way a
node or a helper process is started, how percentiles are ranked, how the load
is said and how the figures reach JSON are the same for all of them, and a
figure compared across benchmarks must have been taken the same way.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pneumatic_suspension_ros.launch.procs import (
    LoggedProcess,
    ProcessGroup,
    StopDeadlines,
    sourced_environ,
)

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "pneumatic_suspension_ros"
#: the colcon install's executables (what `ros2 run` would start)
LIB = ROOT / "install" / PACKAGE / "lib" / PACKAGE
#: a helper pair's stop: SIGINT (it prints its figures), then TERM, then KILL
PAIR_DEADLINES = StopDeadlines(interrupt=5.0, terminate=2.0, kill=5.0)


# -- environment and commands -------------------------------------------------------
def python() -> str:
    """The venv's interpreter where there is one (what the nodes run on)."""
    venv = ROOT / ".venv" / "bin" / "python"
    return str(venv) if venv.exists() else sys.executable


def install_environ(bench: str, needs: str | None = None) -> dict[str, str]:
    """os.environ after `. scripts/env.sh` (what run_suite.sh and the tests give the nodes).

    `needs`: an executable of the install the benchmark starts; missing, the
    benchmark stops with the command that builds it.
    """
    if needs is not None and not (LIB / needs).exists():
        raise SystemExit(f"{bench}: {LIB / needs} missing: run `make setup`")
    return sourced_environ(ROOT)


def node_cmd(name: str) -> list[str]:
    """A node of the install, else the same node from the source tree."""
    exe = LIB / name
    if exe.is_file():
        return [str(exe)]
    return [sys.executable, "-m", f"{PACKAGE}.nodes.{name}"]


def module_cmd(module: str, *args: object) -> list[str]:
    """This package's `module` re-run as a helper process (start it with cwd=ROOT)."""
    return [python(), "-m", f"benchmarks.{module}", *(str(a) for a in args)]


def start_helper(group: ProcessGroup, module: str, args: Sequence[object], *, name: str,
                 **popen: Any) -> LoggedProcess:
    """A helper process of a benchmark (a ping, an echo, a feeder, a publisher)."""
    return group.start(module_cmd(module, *args), name=name, cwd=ROOT, **popen)


def param_args(values: dict[str, object]) -> list[str]:
    """`-p name:=value` for each entry (a node's command line)."""
    return [x for k, v in values.items() for x in ("-p", f"{k}:={v}")]


def topic_list(topics: Iterable[str]) -> str:
    """A string-array parameter value: ['a', 'b']."""
    return "[" + ", ".join(f"'{t}'" for t in topics) + "]"


def run_suite_cmd(case: str, mode: str, duration: float, out: Path, *, record: bool,
                  extra: Sequence[str] = ()) -> list[str]:
    """scripts/run_suite.sh on the integrated configuration, as a user runs it."""
    return ["bash", str(ROOT / "scripts" / "run_suite.sh"), "--case", case, "--config",
            "integrated", "--mode", mode, "--duration", str(duration), "--out", str(out),
            *([] if record else ["--no-record"]), *extra]


#: the privileges a suite run is measured with: this process's own, and an ordinary
#: user's (no CAP_SYS_NICE, RLIMIT_RTPRIO 0, no PM QoS request: docs/INSTALL.md)
AS_IS, NON_ROOT = PRIVILEGES = ("as-is", "non-root")


def non_root_cmd(cmd: Sequence[str], euid: int | None = None) -> list[str]:
    """`cmd` with what an ordinary user lacks taken away from it and its children.

    RLIMIT_RTPRIO 0 (limits.conf's default; prlimit, soft and hard) and, as root,
    CAP_SYS_NICE dropped from the inheritable and bounding sets (setpriv), so no
    child can take SCHED_FIFO. Root keeps write access to /dev/cpu_dma_latency
    (it owns it): a run_suite command is given --cpu-wake-latency off too
    (what auto gives a user without the udev rule). A real user: scripts/as_user.sh.
    """
    euid = os.geteuid() if euid is None else euid
    cmd = list(cmd)
    if euid == 0 and any(str(c).endswith("run_suite.sh") for c in cmd):
        if "--cpu-wake-latency" in cmd:
            cmd[cmd.index("--cpu-wake-latency") + 1] = "off"
        else:
            cmd += ["--cpu-wake-latency", "off"]
    drop = ["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice"] if euid == 0 else []
    return ["prlimit", "--rtprio=0:0", "--", *drop, *cmd]


def privileges_text(case: str, euid: int | None = None) -> str:
    """How a case's processes ran: the user, CAP_SYS_NICE, RLIMIT_RTPRIO, the PM QoS device."""
    import resource
    euid = os.geteuid() if euid is None else euid
    who = "root" if euid == 0 else f"uid {euid}"
    if case == NON_ROOT:
        return (f"{who}, CAP_SYS_NICE dropped, RLIMIT_RTPRIO 0"
                + (", cpu_wake_latency off" if euid == 0 else ""))
    soft = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
    limit = "unlimited" if soft == resource.RLIM_INFINITY else str(soft)
    from pneumatic_suspension_ros.nodes.scheduling import _has_cap_sys_nice
    cap = "CAP_SYS_NICE" if _has_cap_sys_nice() else "no CAP_SYS_NICE"
    return f"{who}, {cap}, RLIMIT_RTPRIO {limit}"


#: a loop node's log lines that say its scheduling (nodes/scheduling.py, ecu_controller.c)
_SCHED_LINES = (
    (re.compile(r"running SCHED_FIFO at priority (\d+)"), "SCHED_FIFO {0}"),
    # normal priority with a short EEVDF slice (said after the normal-priority line)
    (re.compile(r"normal priority with a (\d+) us EEVDF slice"), "normal, slice {0} us"),
    (re.compile(r"SCHED_FIFO refused \((.*?)\); running at normal"), "normal ({0})"),
    (re.compile(r"normal scheduling \((.*)\)$", re.M), "normal ({0})"),
)
#: the controller's summary line: how often its input went stale (each a 0 V fail-safe)
_TRIPS = re.compile(r"stale (\d+) time\(s\)")


def sched_from_log(text: str) -> str:
    """What a node's log says it got: "SCHED_FIFO 20", "normal (why)", or "not said"."""
    for pattern, fmt in _SCHED_LINES:
        m = pattern.search(text)
        if m:
            return fmt.format(*m.groups())
    return "not said"


def sched_of(report: dict[str, str]) -> str:
    """A /diagnostics scheduling report (scheduling.GOT) in one phrase."""
    got = report.get("sched_got")
    if got is None:
        return "not said"
    why = report.get("sched_why", "")
    return got if got != "normal" or not why else f"normal ({why})"


def failsafe_trips(controller_log: str) -> int | None:
    """The controller's fail-safe trips from its summary line (None: no summary)."""
    found = _TRIPS.findall(controller_log)
    return int(found[-1]) if found else None


def run_figures(run_dir: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """A run folder's plant_stats.json and metrics.json."""
    return (json.loads((run_dir / "plant_stats.json").read_text()),
            json.loads((run_dir / "metrics.json").read_text()))


# -- a ping / echo pair of helper processes ----------------------------------------------
def stop_requests() -> list[int]:
    """A list SIGINT and SIGTERM append to: a helper's loop ends when it is not empty."""
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    return stop


def pair_topics(role: str, prefix: str) -> tuple[str, str]:
    """(out, in) topic of a ping or an echo: the ping's out is the echo's in."""
    ping, pong = f"{prefix}_ping", f"{prefix}_pong"
    return (ping, pong) if role == "ping" else (pong, ping)


def wait_matched(pub: Any, sub: Any, deadline: float, bench: str) -> None:
    """Both directions matched (sleeping: a message taken now would be lost)."""
    while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
        if time.monotonic() > deadline:
            raise SystemExit(f"{bench}: the other process was not discovered in time")
        time.sleep(0.01)


def last_json_line(text: str, start: str = "{") -> dict[str, Any] | None:
    """The last line of a helper's output that is a JSON object starting with `start`."""
    lines = [ln for ln in text.splitlines() if ln.startswith(start)]
    return json.loads(lines[-1]) if lines else None


def ping_pong(group: ProcessGroup, module: str, args: Sequence[object], tag: str,
              echo_args: Sequence[object], ping_args: Sequence[object],
              wait_s: float, echo: tuple[Sequence[str], dict[str, str]] | None = None
              ) -> tuple[dict[str, Any], str]:
    """Start an echo and a ping of `module`; the ping's figures and what the echo said.

    `echo`: another program (its command and environment) answers instead of
    `module`'s echo role. The echo is stopped (SIGINT) once the ping has
    printed, so it can print its own figures; RuntimeError, with both logs'
    tails, when the ping failed.
    """
    if echo is None:
        echo_proc = start_helper(group, module, [*args, "--role", "echo", *echo_args],
                                 name=f"{tag}_echo")
    else:
        echo_proc = group.start(echo[0], name=f"{tag}_echo", env=echo[1], cwd=ROOT)
    ping = start_helper(group, module, [*args, "--role", "ping", *ping_args],
                        name=f"{tag}_ping")
    try:
        ping.wait(wait_s)
    except subprocess.TimeoutExpired:
        pass
    figures = last_json_line(ping.output())
    if ping.returncode != 0 or figures is None:
        raise RuntimeError(f"{module}: {tag} ping failed (exit {ping.returncode}):\n"
                           f"{ping.output()[-2000:]}\n-- echo:\n{echo_proc.output()[-2000:]}")
    group.stop(echo_proc)
    return figures, echo_proc.output()


# -- figures --------------------------------------------------------------------------
def percentiles(values: Iterable[float], qs: Sequence[float]) -> list[float]:
    """Nearest-rank percentiles (the rank LatencyHistogram uses) of the finite values.

    NaN for each q when there is none.
    """
    s = sorted(v for v in values if math.isfinite(v))
    if not s:
        return [math.nan] * len(qs)
    return [float(s[min(len(s), max(1, math.ceil(q / 100.0 * len(s)))) - 1]) for q in qs]


def spread(values: Sequence[float], fmt: str = ".1f") -> str:
    """A figure taken several times: median [min-max] (the value alone when taken once)."""
    if len(values) == 1:
        return format(values[0], fmt)
    return (f"{format(statistics.median(values), fmt)} "
            f"[{format(min(values), fmt)}-{format(max(values), fmt)}]")


def load_text(load: float | None = None) -> str:
    """The load a figure was taken under: 1-min load average on the CPU count."""
    load = os.getloadavg()[0] if load is None else load
    return f"load {load:.2f} on {os.cpu_count()} CPUs"


@contextmanager
def busy_process(log_dir: Path, wanted: bool = True) -> Iterator[LoggedProcess | None]:
    """One other process spinning on a CPU (the "one busy process" load), for the block.

    A LoggedProcess dies with the benchmark however it ends (an orphaned busy
    loop once ran on for hours and skewed every later figure).
    """
    if not wanted:
        yield None
        return
    busy = LoggedProcess([sys.executable, "-c", "while 1: pass"], name="busy",
                         log_path=Path(log_dir) / "busy.log")
    try:
        yield busy
    finally:
        busy.kill()
        busy.wait()


# -- the report -----------------------------------------------------------------------
def table_head(*columns: str) -> str:
    """A Markdown table's head (its rows: table_row)."""
    return table_row(columns) + "\n|" + "---|" * len(columns)


def table_row(cells: Iterable[object]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def aligned(rows: Sequence[tuple[str, str]], indent: str = "  ") -> list[str]:
    """name  value lines, the values in one column."""
    width = max(len(name) for name, _ in rows)
    return [f"{indent}{name:<{width}}  {value}" for name, value in rows]


def add_json_option(parser: argparse.ArgumentParser, what: str = "the figures") -> None:
    """--json [FILE]: the figures as JSON to FILE, or alone on stdout without FILE."""
    parser.add_argument("--json", nargs="?", const="-", default=None, metavar="FILE",
                        help=f"write {what} as JSON to FILE (stdout, alone, without FILE)")


def write_json(dest: str | os.PathLike[str] | None, doc: Any) -> bool:
    """Write `doc` where --json said; True when it went to stdout (print nothing else)."""
    if dest is None:
        return False
    text = json.dumps(doc, indent=2)
    if os.fspath(dest) == "-":
        print(text)
        return True
    Path(dest).write_text(text + "\n")
    return False


def positive(kind: type = float) -> Any:
    """An argparse type: a finite number > 0, else a one-line error naming the value."""
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (value > 0 and math.isfinite(value)):
            raise argparse.ArgumentTypeError(f"{text!r}: need a positive number")
        return value
    parse.__name__ = kind.__name__
    return parse


def parser(doc: str | None, full: bool = False) -> argparse.ArgumentParser:
    """A benchmark's parser: its docstring's first line (the whole of it with `full`)."""
    text = doc or ""
    script = Path(sys.argv[0])  # run as -m: this package's module file
    prog = f"python -m benchmarks.{script.stem}" if script.parent == ROOT / "benchmarks" else None
    if full:
        return argparse.ArgumentParser(prog=prog, description=text,
                                       formatter_class=argparse.RawDescriptionHelpFormatter)
    return argparse.ArgumentParser(prog=prog,
                                   description=text.splitlines()[0] if text else None)
