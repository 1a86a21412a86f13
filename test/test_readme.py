"""The result blocks of README.md and docs/ are the commands' output, not typed numbers."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from pneumatic_suspension_ros.cli import LAW_HEADING, paper_side_by_side

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
CONTROL = ROOT / "docs" / "CONTROL.md"
#: the front door's length (issue: a newcomer reads it in two minutes)
README_MAX_LINES = 150


def block(name: str, path: Path = README) -> str:
    match = re.search(rf"<!-- generated:{name} -->\n(.*?)\n<!-- end:{name} -->",
                      path.read_text(), re.S)
    assert match, f"{path.name} lacks the generated block {name!r}"
    return match.group(1)


def test_reproduced_tables_in_readme_are_current(reproduced: Path) -> None:
    """The README's Tables 3 and 4 and CONTROL.md's law table are the session's reproduce
    (conftest.py's `reproduced`): its JSON side by side, its Markdown's law table."""
    doc = json.loads((reproduced / "reproduce.json").read_text())
    assert block("reproduce") == paper_side_by_side(doc)
    md = (reproduced / "reproduce.md").read_text()
    assert block("laws", CONTROL) == md.split(LAW_HEADING, 1)[1].strip()


def test_tuning_output_in_the_docs_is_current(tuned) -> None:
    """CONTROL.md's block is `tune`'s output: the session's `tune --write` (conftest.py's
    `tuned`) but for its last line, which names the file it wrote."""
    body, wrote = tuned.printed.strip().rsplit("\n", 1)
    assert wrote.startswith(f"wrote {tuned.config} ("), wrote
    assert block("tune", CONTROL) == "```text\n" + body.strip() + "\n```"


@pytest.mark.parametrize("doc", [README, CONTROL], ids=lambda p: p.name)
def test_readme_plots_exist(doc: Path) -> None:
    pngs = re.findall(r"\]\(((?:docs/)?results/[^)]+\.png)\)", doc.read_text())
    assert pngs, f"{doc.name} links no results/*.png (the pattern or the file changed)"
    for png in pngs:
        path = doc.parent / png
        assert path.is_file(), f"{doc.name} links {png}, which does not exist"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000, png


def test_the_readme_is_short_and_its_links_lead_somewhere() -> None:
    text = README.read_text()
    assert len(text.splitlines()) <= README_MAX_LINES, len(text.splitlines())
    links = re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", text)
    assert links, "README.md links nothing (the pattern or the README changed)"
    for link in links:
        assert (ROOT / link).exists(), f"README.md links {link}, which does not exist"


#: the cases a realtime figure is taken in (docs/BENCHMARKS.md, "Which case")
REALTIME_CASES = ("SCHED_FIFO 20, root", "normal priority, root", "normal priority, non-root")


def test_every_realtime_benchmark_figure_says_its_case() -> None:
    """Each benchmark entry of docs/BENCHMARKS.md with a realtime figure names the
    privileges it was taken with: they decide the figure (docs/INSTALL.md)."""
    text = (ROOT / "docs" / "BENCHMARKS.md").read_text()
    assert all(case in text for case in REALTIME_CASES)
    entries = re.findall(r"^- `benchmarks/(\w+)\.py`:(.*?)(?=^- `|\Z)", text, re.S | re.M)
    assert {name for name, _ in entries} >= {"suite", "recorder", "soak", "realtime_model"}
    for name, body in entries:
        if re.search(r"\brealtime\b", body) and re.search(r"[Mm]easured", body):
            flat = " ".join(body.split()).replace("**", "")
            assert any(case in flat for case in REALTIME_CASES), \
                f"benchmarks/{name}.py's figures do not say their case ({REALTIME_CASES})"
    readme = README.read_text()
    assert "SCHED_FIFO 20 or normal priority, root or non-root" in readme
