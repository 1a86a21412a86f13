"""The README's result blocks are the commands' output, not typed numbers."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def block(name: str) -> str:
    match = re.search(rf"<!-- generated:{name} -->\n(.*?)\n<!-- end:{name} -->",
                      README.read_text(), re.S)
    assert match, f"README.md lacks the generated block {name!r}"
    return match.group(1)


def test_reproduced_tables_in_readme_are_current(reproduced: Path) -> None:
    """The README's table is reproduce.md of the session's run (conftest.py's `reproduced`)."""
    assert block("reproduce") == (reproduced / "reproduce.md").read_text().strip()


def test_tuning_output_in_readme_is_current(tuned) -> None:
    """The README's block is `tune`'s output: the session's `tune --write` (conftest.py's
    `tuned`) but for its last line, which names the file it wrote."""
    body, wrote = tuned.printed.strip().rsplit("\n", 1)
    assert wrote.startswith(f"wrote {tuned.config} ("), wrote
    assert block("tune") == "```text\n" + body.strip() + "\n```"


def test_readme_plots_exist() -> None:
    pngs = re.findall(r"\]\((docs/results/[^)]+\.png)\)", README.read_text())
    assert pngs, "README.md links no docs/results/*.png (the pattern or the README changed)"
    for png in pngs:
        path = README.parent / png
        assert path.is_file(), f"README.md links {png}, which does not exist"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000, png
