#!/usr/bin/env python3
"""Regenerate README.md's result blocks from the commands that produce them.

Each block sits between `<!-- generated:NAME -->` and `<!-- end:NAME -->` and is
the verbatim output of a `pneumatic-suspension` command, so the README never
shows a number that was typed by hand (test_readme.py checks the tables).
"""

from __future__ import annotations

import contextlib
import io
import re
import shutil
import sys
from pathlib import Path

from pneumatic_suspension_ros.cli import main as cli

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"


def run(argv: list[str]) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli(argv)
    if code:
        sys.exit(f"pneumatic-suspension {' '.join(argv)} failed with {code}")
    return out.getvalue().strip()


def replace_block(text: str, name: str, body: str) -> str:
    pattern = re.compile(rf"(<!-- generated:{name} -->\n).*?(<!-- end:{name} -->)", re.S)
    if not pattern.search(text):
        sys.exit(f"README.md has no block {name!r}")
    return pattern.sub(lambda m: m.group(1) + body + "\n" + m.group(2), text)


def main() -> None:
    readme = ROOT / "README.md"
    text = readme.read_text()
    scratch = RESULTS / "reproduce"
    run(["reproduce", "--out", str(scratch)])
    text = replace_block(text, "reproduce", (scratch / "reproduce.md").read_text().strip())
    for png in ("random_sprung_accel.png", "step_sprung_displacement.png"):
        shutil.copy(scratch / png, RESULTS / png)
    shutil.rmtree(scratch)
    text = replace_block(text, "tune", "```text\n" + run(["tune"]) + "\n```")
    text = replace_block(text, "sweep", run(["sweep", "--kp", "0.3", "0.7665", "1.2", "1.6",
                                             "--ti", "0.0053", "0.1499", "1.0", "inf"]))
    readme.write_text(text)
    print("README.md updated")


if __name__ == "__main__":
    main()
