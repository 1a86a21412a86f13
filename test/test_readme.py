"""The README's result blocks are the commands' output, not typed numbers."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pneumatic_suspension_ros.cli import main

README = Path(__file__).resolve().parent.parent / "README.md"


def block(name: str) -> str:
    match = re.search(rf"<!-- generated:{name} -->\n(.*?)\n<!-- end:{name} -->",
                      README.read_text(), re.S)
    assert match, f"README.md lacks the generated block {name!r}"
    return match.group(1)


def test_reproduced_tables_in_readme_are_current(tmp_path: Path) -> None:
    assert main(["reproduce", "--out", str(tmp_path), "--no-plots"]) == 0
    assert block("reproduce") == (tmp_path / "reproduce.md").read_text().strip()


def test_tuning_output_in_readme_is_current(capsys: pytest.CaptureFixture) -> None:
    assert main(["tune"]) == 0
    assert block("tune") == "```text\n" + capsys.readouterr().out.strip() + "\n```"


def test_readme_plots_exist() -> None:
    for png in re.findall(r"\]\((docs/results/[^)]+\.png)\)", README.read_text()):
        assert (README.parent / png).stat().st_size > 10_000
