"""scripts/as_user.sh refuses what it cannot do in one line, before it creates or runs anything.

The run itself (a user created, a clone set up, the suite run as that user)
is root's and minutes long; docs/INSTALL.md "Realtime priority" holds its
figures. These check the script's front door only.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "as_user.sh"


def as_user(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=30)


def test_help_says_what_it_does() -> None:
    out = as_user("--help")
    assert out.returncode == 0
    assert "unprivileged user" in out.stdout and "--cap-sys-nice" in out.stdout
    assert "--rtprio" in out.stdout and "RLIMIT_RTPRIO" in out.stdout


@pytest.mark.parametrize(("args", "said"), [
    (("--bogus", "--", "true"), "unknown option --bogus"),
    ((), "no command given"),
    (("--rtprio", "100", "--", "true"), "--rtprio 100: expected 0-99"),
    (("--rtprio", "x", "--", "true"), "--rtprio x: expected 0-99"),
])
def test_bad_arguments_are_one_line_errors(args: tuple[str, ...], said: str) -> None:
    out = as_user(*args)
    assert out.returncode == 2
    assert out.stderr.strip() == f"as_user: error: {said}" + (" (--help)" if "option" in said
                                                              or "command" in said else "")
    assert out.stdout == ""


def test_root_itself_is_refused() -> None:
    out = as_user("--user", "root", "--", "true")
    assert out.returncode == 2 and out.stdout == ""
    assert ("the point is an unprivileged user" in out.stderr
            or "run as root" in out.stderr), out.stderr
