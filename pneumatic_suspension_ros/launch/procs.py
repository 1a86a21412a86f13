"""Start and stop the suite's processes: one way for run_suite.sh, the tests and the benchmarks.

Why one: a node left running keeps its ROS_DOMAIN_ID busy and its DDS
participant talking to the next run; a bag writer killed before it closes
loses its tail. Every process here leads its own session (process group), so
whatever it starts stops with it; stopping is SIGINT (rclpy shuts down, bag
writers finalize), then SIGTERM, then SIGKILL, each with a deadline, and a
group is always killed at the end even when its leader already exited.
Output goes to a log file per process (a pipe nobody reads would block it).
No ROS import: the tests use it before rclpy, the shell through
``python -m pneumatic_suspension_ros.launch``.
"""

from __future__ import annotations

import ctypes
import functools
import itertools
import os
import signal
import subprocess
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

#: the variables that would make a process leave its domain or this host
_ISOLATION_KEYS = ("ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS", "FASTRTPS_DEFAULT_PROFILES_FILE",
                   "FASTDDS_DEFAULT_PROFILES_FILE", "ROS_DISCOVERY_SERVER")


@dataclass(frozen=True)
class StopDeadlines:
    """How long each stop signal gets before the next (s)."""

    interrupt: float = 10.0
    terminate: float = 5.0
    kill: float = 5.0

    def __post_init__(self) -> None:
        for name in ("interrupt", "terminate", "kill"):
            value = getattr(self, name)
            if not value >= 0.0:
                raise ValueError(f"StopDeadlines.{name} must be >= 0 s, not {value!r}")


_PR_SET_PDEATHSIG = 1
_LIBC = ctypes.CDLL(None, use_errno=True)


def _die_with_parent(parent_pid: int) -> None:
    """In the child before exec: SIGTERM when the process that started it dies.

    Why: each process leads its own session, so a killpg of the starter's
    group (a SIGKILLed run_suite.sh, a test timeout) does not reach it; without
    this a SCHED_FIFO plant outlived its run, pinned to CPU 0, and starved the
    next tests. SIGTERM, not SIGKILL: nodes finish their bag and last word on it.
    Only async-signal-safe work here (no import, no allocation worth naming):
    the libc handle is made in the parent at import. `parent_pid` is the
    starter's pid, read before the fork: an orphan is re-parented to init or
    to a subreaper, and the starter may itself be pid 1 (a container's), so
    "getppid() == 1" would be wrong both ways.
    """
    _LIBC.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent_pid:  # the starter died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


class LoggedProcess(subprocess.Popen):
    """A Popen that leads its own session and writes stdout+stderr to ``log_path``."""

    name: str
    log_path: Path

    def __init__(self, cmd: Sequence[str | os.PathLike[str]], *, name: str, log_path: Path,
                 env: Mapping[str, str] | None = None, cwd: str | os.PathLike[str] | None = None,
                 stdin: int | None = subprocess.DEVNULL, **popen_kwargs: object) -> None:
        args = [os.fspath(part) for part in cmd]
        if not args:
            raise ValueError(f"{name}: empty command")
        with open(log_path, "wb") as log:
            super().__init__(args, env=None if env is None else dict(env), cwd=cwd, stdin=stdin,
                             stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                             preexec_fn=functools.partial(_die_with_parent, os.getpid()),
                             **popen_kwargs)  # type: ignore[call-overload]
        self.name = name
        self.log_path = log_path
        #: SIGINT was sent (signal_group): stopping it later waits instead of repeating it
        self.interrupted = False

    def output(self) -> str:
        """Everything the process wrote so far."""
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def signal_group(self, sig: int) -> bool:
        """Send ``sig`` to the whole group; False when the group is gone."""
        try:
            os.killpg(self.pid, sig)
            self.interrupted = self.interrupted or sig == signal.SIGINT
            return True
        except ProcessLookupError:
            return False

    def group_alive(self) -> bool:
        """The leader or anything it started is still running (zombie leader reaped)."""
        self.poll()
        try:
            os.killpg(self.pid, 0)
            return True
        except ProcessLookupError:
            return False
        except PermissionError:
            return True

    def finished(self) -> bool:
        return self.poll() is not None and not self.group_alive()


def _wait_finished(procs: Iterable[LoggedProcess], seconds: float) -> list[LoggedProcess]:
    """Poll until every process and its group ended or ``seconds`` passed; the ones left."""
    left = [p for p in procs if not p.finished()]
    deadline = time.monotonic() + seconds
    while left and time.monotonic() < deadline:
        time.sleep(0.02)
        left = [p for p in left if not p.finished()]
    return left


def stop_processes(procs: Sequence[LoggedProcess],
                   deadlines: StopDeadlines = StopDeadlines()) -> dict[str, int]:
    """Stop every process (in parallel) and its group; {name: leader's exit code}.

    SIGINT to every group at once (once: a second SIGINT means "leave now" to
    a node, which then skips its last word), then SIGTERM to the ones still
    running after ``deadlines.interrupt``, then SIGKILL; a leader that exited
    by itself only has its leftover group killed. Returns after every leader
    was reaped.
    """
    left = [p for p in procs if not p.finished()]
    for sig, seconds in ((signal.SIGINT, deadlines.interrupt),
                         (signal.SIGTERM, deadlines.terminate),
                         (signal.SIGKILL, deadlines.kill)):
        if not left:
            break
        for proc in left:
            if proc.poll() is None:
                if sig == signal.SIGINT and proc.interrupted:
                    continue  # it is shutting down already: just wait for it
                proc.signal_group(sig)
            else:  # the leader is done: whatever it left behind goes at once
                proc.signal_group(signal.SIGKILL)
        left = _wait_finished(left, seconds)
    codes = {}
    for proc in procs:
        try:
            codes[proc.name] = proc.wait(timeout=max(deadlines.kill, 1.0))
        except subprocess.TimeoutExpired:  # unkillable (D state): say so, never hang
            codes[proc.name] = -int(signal.SIGKILL)
    return codes


class ProcessGroup:
    """Processes started for one run (a test, a benchmark, run_suite.sh); stopped together.

    ``start`` names each process and logs it to ``<log_dir>/<name>.log``;
    ``stop`` / ``stop_all`` follow :func:`stop_processes`; as a context
    manager the group stops everything still running on exit, whatever
    happened inside.
    """

    def __init__(self, log_dir: Path, env: Mapping[str, str] | None = None,
                 deadlines: StopDeadlines = StopDeadlines()) -> None:
        self.log_dir = Path(log_dir)
        self.env = dict(os.environ if env is None else env)
        self.deadlines = deadlines
        self.procs: list[LoggedProcess] = []
        self._serial = itertools.count()

    def start(self, cmd: Sequence[str | os.PathLike[str]], *, name: str | None = None,
              env: Mapping[str, str] | None = None, cwd: str | os.PathLike[str] | None = None,
              **popen_kwargs: object) -> LoggedProcess:
        """Start ``cmd`` in a new session; the group's env unless ``env`` is given."""
        if not cmd:
            raise ValueError("ProcessGroup.start: empty command")
        name = name or f"{Path(os.fspath(cmd[0])).name}-{next(self._serial)}"
        taken = {p.name for p in self.procs}
        if name in taken:  # a restart under the same name keeps the first one's log
            name = next(f"{name}-{n}" for n in itertools.count(2) if f"{name}-{n}" not in taken)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        proc = LoggedProcess(cmd, name=name, log_path=self.log_dir / f"{name}.log",
                             env=self.env if env is None else env, cwd=cwd, **popen_kwargs)
        self.procs.append(proc)
        return proc

    __call__ = start

    def get(self, name: str) -> LoggedProcess:
        for proc in self.procs:
            if proc.name == name:
                return proc
        raise KeyError(f"no process named {name!r} (have {[p.name for p in self.procs]})")

    def stop(self, proc: LoggedProcess, interrupt: float | None = None) -> int:
        """Stop one process and its group; its exit code (SIGINT gets ``interrupt`` s)."""
        deadlines = self.deadlines if interrupt is None else StopDeadlines(
            interrupt, self.deadlines.terminate, self.deadlines.kill)
        try:
            return stop_processes([proc], deadlines)[proc.name]
        finally:
            if proc in self.procs:
                self.procs.remove(proc)

    def stop_many(self, procs: Sequence[LoggedProcess],
                  interrupt: float | None = None) -> dict[str, int]:
        """Stop these processes of the group, in parallel; {name: exit code}."""
        deadlines = self.deadlines if interrupt is None else StopDeadlines(
            interrupt, self.deadlines.terminate, self.deadlines.kill)
        try:
            return stop_processes(procs, deadlines)
        finally:
            self.procs = [p for p in self.procs if p not in procs]

    def stop_all(self, interrupt: float | None = None) -> dict[str, int]:
        """Stop every process still held, in parallel; {name: exit code}."""
        return ProcessGroup.stop_many(self, list(self.procs), interrupt)

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


# ------------------------------------------------------------------ environments

def sourced_environ(repo_root: Path, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """``base`` (os.environ) after ``. scripts/env.sh`` of ``repo_root``, computed by bash.

    It takes bash a few hundred ms: callers that need it often keep the result.
    """
    out = subprocess.run(
        ["bash", "-c", ". scripts/env.sh >/dev/null && env -0"], cwd=repo_root,
        env=dict(os.environ if base is None else base), check=True, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, timeout=60).stdout.decode()
    pairs = (item.split("=", 1) for item in out.split("\0") if "=" in item)
    return {k: v for k, v in pairs if k not in ("_", "SHLVL", "PWD", "OLDPWD")}


def ros_environ(base: Mapping[str, str], domain_id: int, log_dir: Path | None = None,
                network: bool = False, rmw: str | None = None) -> dict[str, str]:
    """``base`` isolated on ``domain_id``: the environment every suite process gets.

    Discovery limited to this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST;
    ROS_LOCALHOST_ONLY, static peers, discovery servers and DDS profiles
    removed) unless ``network``; ``rmw``, else the caller's RMW, else Fast DDS;
    ROS logs under ``log_dir``; unbuffered Python output.
    """
    if not isinstance(domain_id, int) or not 0 <= domain_id <= 232:
        raise ValueError(f"ROS_DOMAIN_ID must be an int in 0..232, not {domain_id!r}")
    env = dict(base)
    if not network:
        for key in _ISOLATION_KEYS:
            env.pop(key, None)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if rmw is not None:
        env["RMW_IMPLEMENTATION"] = rmw
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    if log_dir is not None:
        env["ROS_LOG_DIR"] = os.fspath(Path(log_dir) / "ros_log")
    return env


def tail(text: str, lines: int = 60) -> str:
    """The last ``lines`` lines of ``text``, for an error message."""
    return "\n".join(text.splitlines()[-lines:])


def wait_any(procs: Iterable[subprocess.Popen], timeout: float | None) -> bool:
    """Until one of ``procs`` exited (True) or ``timeout`` s passed (False)."""
    procs = list(procs)
    deadline = None if timeout is None else time.monotonic() + timeout
    while True:
        if any(p.poll() is not None for p in procs):
            return True
        if deadline is not None and time.monotonic() >= deadline:
            return False
        time.sleep(0.02)

