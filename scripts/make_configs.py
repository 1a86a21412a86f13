#!/usr/bin/env python3
"""Generate config/*.yaml (same as `pneumatic-suspension make-configs`).

Why generated: the files must say exactly what the core validates and what the
offline runner reproduces. Usage: python scripts/make_configs.py [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pneumatic_suspension_ros.cli import write_paper_configs  # noqa: E402


def make_configs(out_dir: str | Path = ROOT / "config") -> list[Path]:
    return write_paper_configs(out_dir)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    for path in make_configs(argv[0] if argv else ROOT / "config"):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
