"""Shared fixtures for the pneumatic_suspension_ros test suite.

In-process tests import the package from the source tree (``pythonpath = .`` in
setup.cfg). Tests that exercise the ROS side run the *installed* executables of
the colcon install made by ``make setup`` / ``scripts/setup_env.sh``:

    install_exe('plant')        -> install/pneumatic_suspension_ros/lib/pneumatic_suspension_ros/plant
    install_env                 -> os.environ + scripts/env.sh (AMENT_PREFIX_PATH, PYTHONPATH, PATH)
    ros_env                     -> install_env + a ROS_DOMAIN_ID no other test on this machine
                                   holds, localhost-only discovery, Fast DDS, per-test ROS_LOG_DIR
    spawn(cmd, name=...)        -> subprocess.Popen in its own process group (session), output
                                   to a log file; the whole group is stopped at teardown
    wait_until(cond, timeout, what) -> poll until cond() is truthy; fail naming `what` (never
                                   a fixed sleep before a check)

Example::

    def test_plant_publishes(spawn, install_exe, ros_env):
        plant = spawn([install_exe('plant'), '--ros-args', '-p', 'duration:=1.0'], name='plant')
        spawn.wait_for_output(plant, 'ready', timeout=20)
        ...
        assert spawn.stop(plant) == 0

Without an install (``make setup`` not run) the tests that need it are skipped,
except under CI (``CI`` set), where that is a failure: CI must never pass by
skipping them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
import contextlib
import functools
import io
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Any, NamedTuple

import pytest

from pneumatic_suspension_ros.domain_ids import (  # noqa: F401 (test_packaging uses them)
    DOMAIN_ID_MAX,
    DOMAIN_ID_MIN,
)
from pneumatic_suspension_ros.domain_ids import reserve_domain_id as acquire_domain_id
from pneumatic_suspension_ros.launch.procs import (
    LoggedProcess,
    ProcessGroup,
    StopDeadlines,
    ros_environ,
    sourced_environ,
    tail as _tail,
)

REPO_ROOT = Path(__file__).resolve().parent.parent
PACKAGE = 'pneumatic_suspension_ros'
VENV_BIN = REPO_ROOT / '.venv' / 'bin'
INSTALL_BASE = REPO_ROOT / 'install'
INSTALL_PREFIX = INSTALL_BASE / PACKAGE
INSTALL_LIB_DIR = INSTALL_PREFIX / 'lib' / PACKAGE
INSTALL_SHARE_DIR = INSTALL_PREFIX / 'share' / PACKAGE



# --------------------------------------------------------------------- install

def missing_install_reason() -> str | None:
    """Why the colcon install is unusable, or None if it looks complete."""
    if not (VENV_BIN / 'python').exists():
        return f'{REPO_ROOT / ".venv"} missing: run `make setup`'
    for path in (INSTALL_BASE / 'setup.sh', INSTALL_SHARE_DIR / 'package.xml'):
        if not path.exists():
            return f'{path} missing: run `make setup`'
    return None


def require_install() -> None:
    """Skip (fail under CI) when ``make setup`` has not produced an install."""
    reason = missing_install_reason()
    if reason is None:
        return
    if os.environ.get('CI'):
        pytest.fail(f'CI must run the install tests, but {reason}', pytrace=False)
    pytest.skip(reason)


def import_rclpy() -> Any:
    """rclpy, or a skip when it does not import (a failure under CI, like the install):
    a broken wheel would otherwise turn every ROS test into a green skip."""
    try:
        import rclpy
    except ImportError as exc:
        if os.environ.get('CI'):
            pytest.fail(f'CI must run the ROS tests, but rclpy does not import: {exc}',
                        pytrace=False)
        pytest.skip(f'rclpy does not import: {exc}', allow_module_level=True)
    return rclpy


@pytest.fixture
def ros_context() -> Iterator[Any]:
    """An rclpy context of its own, on a reserved ROS_DOMAIN_ID, for a node built in process
    (destroy the node before the test ends: the context is shut down after it)."""
    rclpy = import_rclpy()
    from rclpy.signals import SignalHandlerOptions

    domain, fd = acquire_domain_id()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield context
    finally:
        context.try_shutdown()
        os.close(fd)


@functools.lru_cache(maxsize=1)
def _session_environ() -> tuple[tuple[str, str], ...]:
    """os.environ at the first call after ``. scripts/env.sh``: once per session (bash is slow)."""
    return tuple(sourced_environ(REPO_ROOT).items())


def install_environ() -> dict[str, str]:
    """A fresh copy of the environment for running installed executables."""
    require_install()
    return dict(_session_environ())


def install_exe(name: str) -> Path:
    """Path of an installed executable, as `ros2 run pneumatic_suspension_ros <name>` finds it."""
    require_install()
    path = INSTALL_LIB_DIR / name
    if not path.is_file():
        present = sorted(p.name for p in INSTALL_LIB_DIR.iterdir()) if INSTALL_LIB_DIR.is_dir() else []
        pytest.fail(f'{path} is not installed (entry_points in setup.py? installed: {present})',
                    pytrace=False)
    return path


@pytest.fixture(name='install_exe')
def install_exe_fixture():
    """The :func:`install_exe` helper as a fixture."""
    return install_exe


@pytest.fixture
def install_env() -> dict[str, str]:
    """os.environ plus scripts/env.sh: AMENT_PREFIX_PATH, PYTHONPATH, PATH of the install."""
    return install_environ()


# ------------------------------------------------------------------ domain IDs

def ros_environment(log_dir: Path) -> tuple[dict[str, str], int]:
    """The env of :func:`ros_env` and the lock fd that holds its domain ID (close it after)."""
    env = install_environ()
    domain_id, lock_fd = acquire_domain_id()
    return ros_environ(env, domain_id, log_dir, rmw='rmw_fastrtps_cpp'), lock_fd


@pytest.fixture
def ros_env(tmp_path):
    """Environment for ROS processes of one test, isolated from every other test.

    A unique ROS_DOMAIN_ID (held until teardown), discovery limited to this host
    (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; the deprecated ROS_LOCALHOST_ONLY
    and any static peers removed), RMW_IMPLEMENTATION=rmw_fastrtps_cpp, node
    logs in the test's tmp_path, unbuffered Python output.
    """
    env, lock_fd = ros_environment(tmp_path)
    try:
        yield env
    finally:
        os.close(lock_fd)


# ------------------------------------------------------------------- waiting

def wait_until(cond: Callable[[], Any], timeout: float, what: str, *,
               interval: float = 0.02, abort: Callable[[], str | None] | None = None) -> Any:
    """Poll ``cond`` until it returns something truthy, and return that.

    Why not a fixed sleep: a test waits for the state it then checks, as long
    as that takes on a loaded machine and no longer. Fails naming ``what``
    after ``timeout`` s, or at once when ``abort`` returns a reason (say, a
    process the condition depends on has exited).
    """
    deadline = time.monotonic() + timeout
    while True:
        result = cond()
        if result:
            return result
        reason = abort() if abort is not None else None
        if reason:
            pytest.fail(f'gave up waiting for {what}: {reason}', pytrace=False)
        if time.monotonic() > deadline:
            pytest.fail(f'{what} did not happen within {timeout} s', pytrace=False)
        time.sleep(interval)


def exited(proc: subprocess.Popen, log: Callable[[], str] | None = None) -> Callable[[], str | None]:
    """An ``abort`` for :func:`wait_until`: the reason once ``proc`` has exited."""
    def reason() -> str | None:
        if proc.poll() is None:
            return None
        tail = f':\n{_tail(log())}' if log is not None else ''
        return f'{getattr(proc, "name", proc.args)} exited with {proc.returncode}{tail}'
    return reason


# ------------------------------------------------------------- process groups

class ProcessGroups(ProcessGroup):
    """pneumatic_suspension_ros.launch.procs.ProcessGroup, with pytest failures.

    Each process leads its own session, so everything it starts is stopped
    with it: SIGINT first (rclpy shuts down cleanly, bag writers finalize),
    then SIGTERM, then SIGKILL. stdout and stderr go to ``<tmp_path>/<name>.log``.
    """

    def __init__(self, log_dir: Path, default_env: dict[str, str]):
        super().__init__(log_dir, default_env, StopDeadlines(interrupt=10.0, terminate=5.0,
                                                             kill=5.0))
        #: processes a test stopped itself: their logs are shown with a failure too
        self.stopped: list[LoggedProcess] = []

    @staticmethod
    def output(proc: LoggedProcess) -> str:
        """Everything the process wrote so far (stdout and stderr)."""
        return proc.output()

    def wait_for_output(self, proc: LoggedProcess, text: str, timeout: float) -> str:
        """Wait until ``text`` appears in the process output; fail on exit or timeout."""
        deadline = time.monotonic() + timeout
        while True:
            out = proc.output()
            if text in out:
                return out
            if proc.poll() is not None:
                pytest.fail(f'{proc.name} exited with {proc.returncode} before printing '
                            f'{text!r}:\n{_tail(out)}', pytrace=False)
            if time.monotonic() > deadline:
                pytest.fail(f'{proc.name} did not print {text!r} within {timeout} s:\n'
                            f'{_tail(out)}', pytrace=False)
            time.sleep(0.02)

    def exit_code(self, proc: LoggedProcess, timeout: float) -> int:
        """The process's exit code; a failure showing its output when it is still running
        after ``timeout`` s (a bare ``wait`` raises TimeoutExpired, and its log is lost)."""
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f'{proc.name} still running after {timeout} s:\n'
                        f'{_tail(proc.output())}', pytrace=False)

    def stop(self, proc: LoggedProcess, timeout: float = 10.0) -> int:  # type: ignore[override]
        """Stop the process and its group; the leader's exit code (SIGINT gets ``timeout`` s)."""
        self.stopped.append(proc)
        return super().stop(proc, interrupt=timeout)

    def stop_all(self, interrupt: float | None = 5.0) -> dict[str, int]:
        """Stop every process still running, in parallel (SIGINT gets 5 s)."""
        return super().stop_all(interrupt=interrupt)

    def dump_logs(self) -> None:
        for proc in self.stopped:
            print(f'----- {proc.name} (pid {proc.pid}, stopped by the test: exit '
                  f'{proc.returncode}) -----')
            print(_tail(proc.output()))
        for proc in self.procs:
            print(f'----- {proc.name} (pid {proc.pid}, {" ".join(proc.args)}) -----')
            print(_tail(proc.output()))


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    """Keep each phase's report on the item, so fixtures can see a failed test."""
    report = yield
    setattr(item, f'_psr_report_{report.when}', report)
    return report


@pytest.fixture
def spawn(request, tmp_path, ros_env):
    """Start processes (default env: ``ros_env``) that are stopped at teardown.

    Depends on ros_env so its domain ID is released only after every process
    of the test has been stopped. On failure, the tail of every still-running
    process's output is printed in the teardown section of the report.
    """
    groups = ProcessGroups(tmp_path, ros_env)
    try:
        yield groups
    finally:
        if any(getattr(getattr(request.node, f'_psr_report_{when}', None), 'failed', False)
               for when in ('setup', 'call')):
            groups.dump_logs()
        groups.stop_all()


@pytest.fixture(scope='module')
def module_spawn(tmp_path_factory):
    """A :func:`spawn` for a module-scoped fixture (one run several tests read).

    Its processes get their own domain ID, held until the module is done;
    they are stopped at module teardown.
    """
    log_dir = tmp_path_factory.mktemp('module_spawn')
    env, lock_fd = ros_environment(log_dir)
    groups = ProcessGroups(log_dir, env)
    try:
        yield groups
    finally:
        groups.stop_all()
        os.close(lock_fd)


@pytest.fixture(scope='session')
def reproduced(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The output directory of one ``pneumatic-suspension reproduce`` (with plots) per session.

    Why shared: test_cli checks its files and test_readme its tables against
    README.md and docs/CONTROL.md; each ran the command itself, 13-16 s apiece
    on CI. The tables (reproduce.md, reproduce.json) do not depend on the plots.
    """
    from pneumatic_suspension_ros.cli import main

    out = tmp_path_factory.mktemp('reproduce')
    assert main(['reproduce', '--out', str(out)]) == 0
    return out


class Tuned(NamedTuple):
    """What one ``pneumatic-suspension tune --write --json`` wrote and printed."""

    config: Path   # --write: the suite config with the chosen law
    report: Path   # --json
    printed: str   # stdout


@pytest.fixture(scope='session')
def tuned(tmp_path_factory: pytest.TempPathFactory) -> Tuned:
    """One ``tune --write --json`` per session, for test_cli and test_readme.

    Why shared: both ran the margin search (several seconds); docs/CONTROL.md
    shows plain ``tune``'s output, which is this one's but for the last line
    (``wrote <config> ...``).
    """
    from pneumatic_suspension_ros.cli import main

    out = tmp_path_factory.mktemp('tune')
    config, report = out / 'tuned.yaml', out / 't.json'
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(['tune', '--write', str(config), '--json', str(report)]) == 0
    return Tuned(config, report, printed.getvalue())


def pytest_report_header(config):
    reason = missing_install_reason()
    state = f'install: {INSTALL_PREFIX}' if reason is None else f'install: NOT READY ({reason})'
    return [f'pneumatic_suspension_ros: python {sys.version.split()[0]}, {state}']
