#!/usr/bin/env python3
"""Regenerate the result blocks of README.md and docs/CONTROL.md from the commands behind them.

Each block sits between `<!-- generated:NAME -->` and `<!-- end:NAME -->` and is
made from a `pneumatic-suspension` command's output, so no shown number was
typed by hand (test_readme.py checks every block):
  README.md        reproduce: Tables 3 and 4 side by side (cli.paper_side_by_side)
  docs/CONTROL.md  laws: reproduce's table of I-Pn under every law; tune; sweep
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this tree's package, not an older install's
from pneumatic_suspension_ros.cli import LAW_HEADING, paper_side_by_side  # noqa: E402
from pneumatic_suspension_ros.cli import main as cli  # noqa: E402

RESULTS = ROOT / "docs" / "results"
#: the sweep the docs show: the paper's gains and either side of them
SWEEP_ARGS = ["sweep", "--kp", "0.3", "0.7665", "1.2", "1.6",
              "--ti", "0.0053", "0.1499", "1.0", "inf"]


def run(argv: list[str]) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli(argv)
    if code:
        sys.exit(f"pneumatic-suspension {' '.join(argv)} failed with {code}")
    return out.getvalue().strip()


def law_table(reproduce_md: str) -> str:
    """The law table of reproduce.md (what follows its heading)."""
    return reproduce_md.split(LAW_HEADING, 1)[1].strip()


def replace_block(text: str, name: str, body: str, where: str) -> str:
    pattern = re.compile(rf"(<!-- generated:{name} -->\n).*?(<!-- end:{name} -->)", re.S)
    if not pattern.search(text):
        sys.exit(f"{where} has no block {name!r}")
    return pattern.sub(lambda m: m.group(1) + body + "\n" + m.group(2), text)


def main() -> None:
    scratch = RESULTS / "reproduce"
    run(["reproduce", "--out", str(scratch)])
    doc = json.loads((scratch / "reproduce.json").read_text())
    laws = law_table((scratch / "reproduce.md").read_text())
    for png in ("random_sprung_accel.png", "step_sprung_displacement.png"):
        shutil.copy(scratch / png, RESULTS / png)
    shutil.rmtree(scratch)
    blocks = {
        ROOT / "README.md": {"reproduce": paper_side_by_side(doc)},
        ROOT / "docs" / "CONTROL.md": {
            "laws": laws,
            "tune": "```text\n" + run(["tune"]) + "\n```",
            "sweep": run(SWEEP_ARGS),
        },
    }
    for path, bodies in blocks.items():
        text = path.read_text()
        for name, body in bodies.items():
            text = replace_block(text, name, body, path.name)
        path.write_text(text)
        print(f"{path.relative_to(ROOT)} updated")


if __name__ == "__main__":
    main()
