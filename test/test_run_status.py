"""run_suite.sh's status line: on a terminal once a second while the run goes, never in a log.

The terminal is `script`'s pseudo-terminal (util-linux), so the run sees a
tty on its stdout while the test reads what it drew from the log.
"""

from __future__ import annotations

import re
import shlex
import shutil

import pytest

from conftest import REPO_ROOT

pytestmark = pytest.mark.timeout(180)

SCRIPT = REPO_ROOT / "scripts" / "run_suite.sh"
STATUS = re.compile(r"\rrun: sim ([0-9.]+)/3 s \| samples (\d+) \| late answers \d+, "
                    r"held ticks \d+ \| RMS z1 \S+ mm, z1'' \S+ m/s²")


def _run(tmp_path, tty: bool) -> list[str]:
    return ["bash", str(SCRIPT), "--case", "random", "--config", "integrated", "--mode",
            "realtime", "--duration", "3", "--no-record", "--out",
            str(tmp_path / ("tty" if tty else "pipe"))]


@pytest.mark.skipif(shutil.which("script") is None, reason="needs util-linux script")
def test_on_a_terminal_the_run_shows_its_status_and_in_a_log_nothing(spawn, tmp_path) -> None:
    cmd = shlex.join(_run(tmp_path, tty=True))
    tty = spawn.start(["script", "-qefc", cmd, "/dev/null"], name="run_suite_tty")
    assert tty.wait(150) == 0, spawn.output(tty)[-3000:]
    with open(tty.log_path, newline="") as f:  # as written: the carriage returns kept
        said = f.read()
    lines = STATUS.findall(said)
    assert lines, f"no status line in:\n{said[-3000:]}"
    # refreshed as the run went: sim time and samples grow
    sims = [float(s) for s, _ in lines]
    assert sims == sorted(sims) and len(set(sims)) >= 2, lines
    assert 0 <= said.rfind("\rrun: sim") < said.find("metrics JSON:")  # then the summary

    pipe = spawn.start(_run(tmp_path, tty=False), name="run_suite_pipe")
    assert pipe.wait(150) == 0, spawn.output(pipe)[-3000:]
    with open(pipe.log_path, newline="") as f:
        logged = f.read()
    assert "metrics JSON:" in logged and "run: sim" not in logged and "\r" not in logged
