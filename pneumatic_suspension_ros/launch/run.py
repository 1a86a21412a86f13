"""Run a :class:`~.graph.Graph`: start its nodes, wait for the ones that end the run, stop the rest.

One run's rules (run_suite.sh's, the node tests' and the benchmarks'): the
nodes start in the graph's order, each in its own session with a log in the
run folder; the :class:`~.graph.EndRule` nodes are waited for in turn (an
overdue one is stopped; once one failed, the next get 1 s at most); then
every other node gets SIGINT and must exit 0. The graph's managed nodes are
configured through a LifecycleDriver as soon as each has started, before
the next node starts (and checked inactive); once all started they are
activated in the graph's activation order (those the graph leaves inactive
aside: --engage manual's controller). At the end the graph's `first_off`
(the controller) is deactivated first, as soon as the loop's end rule ended,
and the rest, in the reverse of their activation, before the nodes still
running are stopped.
A node that exits non-zero fails the run and is named on stderr. SIGINT or
SIGTERM to this process stops every node (SIGINT, TERM, KILL) and ends with
130. Whatever happens, no node outlives the run.
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable, Mapping
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Protocol, TextIO

from ..progress import is_terminal
from .graph import STOP_GRACE_S, Graph
from .procs import LoggedProcess, ProcessGroup, StopDeadlines, wait_any


class Interrupted(Exception):
    """SIGINT or SIGTERM arrived while the run was going."""


class LifecycleDriver(Protocol):
    """The run's lifecycle client (nodes/lifecycle_client.LaunchLifecycle: ROS lives there).

    Each method returns a line for the run's log, or raises with a one-line reason.
    ``alive()`` says whether the node's process still runs: a client stops waiting
    for a node that has ended (a rig run's controller ends by its own start timeout
    while a slow node is still starting).
    """

    def configure(self, node: str, leave_inactive: bool,
                  alive: Callable[[], bool] = lambda: True) -> str: ...

    def activate(self, node: str, alive: Callable[[], bool] = lambda: True) -> str: ...

    def disengage(self, node: str) -> str | None: ...

    def close(self) -> None: ...


@dataclass
class RunResult:
    """Every node's exit code (shell style: 128 + signal when killed) and the verdict."""

    codes: dict[str, int] = field(default_factory=dict)
    failed: list[str] = field(default_factory=list)
    overdue: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed


def shell_code(code: int) -> int:
    """Popen's -N for 'killed by signal N' as a shell reports it (128 + N)."""
    return 128 - code if code < 0 else code


def run_graph(graph: Graph, group: ProcessGroup, command: Callable[[str], list[str]],
              *, stop_grace: float = STOP_GRACE_S, err: TextIO = sys.stderr,
              prefix: str = "run_suite: ", extra_args: Mapping[str, list[str]] | None = None,
              interrupted: Callable[[], bool] = lambda: False, log_prefix: str = "",
              lifecycle: LifecycleDriver | None = None, out: TextIO = sys.stdout) -> RunResult:
    """Start ``graph`` in ``group`` and run it to its end; stops everything it started.

    ``command(exe)`` gives the words that start an executable; ``extra_args``
    appends per-node arguments; ``log_prefix`` + node name names each process
    (its log file). ``interrupted()`` is polled while waiting:
    True stops every node at once and raises :class:`Interrupted`. ``lifecycle``
    drives the graph's managed nodes (required when it has some); a node that
    refuses fails the run, which then stops everything.
    """
    if graph.managed and lifecycle is None:
        raise ValueError(f"managed nodes {', '.join(graph.managed)} need a lifecycle driver")
    result = RunResult()
    procs: dict[str, LoggedProcess] = {}
    engaged: list[str] = []

    def disengage(only: str | None = None) -> None:
        """Deactivate the managed nodes still running (`only`: that one), before they stop."""
        assert lifecycle is not None or not engaged
        for name in [n for n in graph.deactivation_order() if n in engaged]:
            if only is not None and name != only:
                continue
            engaged.remove(name)
            if procs[name].poll() is None:
                try:
                    line = lifecycle.disengage(name)  # type: ignore[union-attr]
                except Exception as exc:  # noqa: BLE001  reported; the SIGINT still follows
                    print(f"{prefix}{name}: deactivate failed: {exc}", file=err, flush=True)
                    continue
                if line:
                    print(f"{prefix}{line}", file=out, flush=True)

    def note(name: str, code: int) -> None:
        result.codes[name] = code
        if code != 0 and name not in result.failed:
            print(f"{prefix}{name} exited with {code}", file=err, flush=True)
            result.failed.append(name)

    def running(name: str) -> Callable[[], bool]:
        return lambda: procs[name].poll() is None

    def ended(name: str, transition: str) -> str:
        """The line for a node whose process ended before `transition`; "" if it runs."""
        code = procs[name].poll()
        if code is None:
            return ""
        return f"ended (exit {shell_code(code)}) before {transition}; its log says why"

    def wait(proc: LoggedProcess, timeout: float | None) -> bool:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if interrupted():
                raise Interrupted
            left = 0.2 if deadline is None else min(0.2, deadline - time.monotonic())
            if wait_any([proc], max(left, 0.0)):
                return True
            if deadline is not None and time.monotonic() >= deadline:
                return False

    try:
        for spec in graph.nodes:
            procs[spec.name] = group.start(command(spec.exe) + list(spec.args)
                                           + list((extra_args or {}).get(spec.name, [])),
                                           name=log_prefix + spec.name)
            if spec.name in graph.managed and lifecycle is not None:
                try:
                    line = lifecycle.configure(spec.name, not graph.managed[spec.name],
                                               alive=running(spec.name))
                except Exception as exc:  # noqa: BLE001  the run fails, naming the node
                    print(f"{prefix}{spec.name}: {ended(spec.name, 'configure') or exc}",
                          file=err, flush=True)
                    result.failed.append(spec.name)
                    break
                engaged.append(spec.name)
                print(f"{prefix}{line}", file=out, flush=True)
        for name in graph.activation_order() if not result.failed else ():
            if not graph.managed[name]:
                continue  # left inactive for an operator (--engage manual)
            try:
                line = lifecycle.activate(name, alive=running(name))  # type: ignore[union-attr]
            except Exception as exc:  # noqa: BLE001  the run fails, naming the node
                why = ended(name, "activate")
                if why:  # it ended by its own rule (or failed: its code says which, below)
                    engaged.remove(name)
                    print(f"{prefix}{name}: {why}", file=out, flush=True)
                    continue
                print(f"{prefix}{name}: {exc}", file=err, flush=True)
                result.failed.append(name)
                break
            print(f"{prefix}{line}", file=out, flush=True)
        for rule in graph.ends if not result.failed else ():
            proc = procs[rule.node]
            # after a failure nothing waits long for the rest (a reader of a dead writer)
            timeout = rule.timeout if not result.failed else min(rule.timeout or 1.0, 1.0)
            if not wait(proc, timeout):
                if rule.message:
                    print(f"{prefix}{rule.message}", file=err, flush=True)
                if rule.overdue_fails:
                    result.overdue.append(rule.node)
                    result.failed.append(rule.node)
            note(rule.node, shell_code(group.stop_many([proc], interrupt=10.0)[proc.name]))
            if rule.then_stop and graph.first_off:
                disengage(graph.first_off)
            for name in rule.then_stop:
                # a managed node is deactivated before its SIGINT, first_off or not (without
                # this, a graph with no first_off signalled it first, and deactivated it
                # after only if it was still running: the fake test's node was not, 1 in 4
                # runs beside a busy process)
                disengage(name)
                if name in procs and procs[name].poll() is None:
                    procs[name].signal_group(signal.SIGINT)
        disengage()
        rest = [p for name, p in procs.items() if name not in result.codes]
        codes = group.stop_many(rest, interrupt=stop_grace)
        for name, proc in procs.items():  # in start order, as the shell named them
            if proc in rest:
                note(name, shell_code(codes[proc.name]))
    finally:  # only what this run started: the group may hold the caller's processes
        group.stop_many([p for p in procs.values() if p in group.procs])
    return result


class SignalFlag:
    """SIGINT/SIGTERM set a flag the run polls (no work inside a signal handler)."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.signum = signum

    def __call__(self) -> bool:
        return self.signum is not None


def exe_command(exe_dir: Path | None) -> Callable[[str], list[str]]:
    """``exe_dir/exe``, or ``ros2 run pneumatic_suspension_ros exe`` without a dir."""
    if exe_dir is None:
        return lambda exe: ["ros2", "run", "pneumatic_suspension_ros", exe]
    return lambda exe: [str(Path(exe_dir) / exe)]


def launch(graph: Graph, log_dir: Path, exe_dir: Path | None,
           env: Mapping[str, str] | None = None,
           lifecycle: LifecycleDriver | None = None,
           status_duration: float | None = None) -> int:
    """The CLI's run: 0 when every node exited cleanly, 1 if not, 130 when interrupted.

    ``status_duration``: on a terminal, one status line while the run goes
    (nodes.status_watch; the only ROS this process imports, and only then).
    """
    flag = SignalFlag()
    flag.install()
    group = ProcessGroup(log_dir, env, StopDeadlines(interrupt=10.0, terminate=10.0, kill=10.0))
    with ExitStack() as stack:
        if status_duration is not None and is_terminal(sys.stdout):
            from ..nodes.status_watch import suite_status_line
            stack.enter_context(suite_status_line(status_duration, sys.stdout))
        try:
            result = run_graph(graph, group, exe_command(exe_dir), interrupted=flag,
                               lifecycle=lifecycle)
        except Interrupted:
            return 130
    return 0 if result.ok else 1
