"""The benchmarks' shared pieces: how a percentile is ranked, a bad number refused, JSON written.

Every benchmark prints through these, so a figure compared across two of
them was ranked, formatted and refused the same way.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import common

REPO_ROOT = Path(__file__).resolve().parents[1]


def test_percentiles_are_nearest_rank_over_the_finite_values() -> None:
    values = [5.0, 1.0, math.nan, 3.0, 2.0, 4.0]
    assert common.percentiles(values, (50, 99, 100)) == [3.0, 5.0, 5.0]
    assert common.percentiles([7], (0, 50)) == [7.0, 7.0]
    assert all(math.isnan(v) for v in common.percentiles([math.nan], (50, 99)))


def test_spread_is_median_min_max_once_taken_more_than_once() -> None:
    assert common.spread([2.0]) == "2.0"
    assert common.spread([3.0, 1.0, 2.0], ".2f") == "2.00 [1.00-3.00]"


@pytest.mark.parametrize("text", ["0", "-1", "nan", "inf", "two"])
def test_a_bad_number_is_refused_naming_it(text: str) -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seconds", type=common.positive())
    with pytest.raises(SystemExit):
        p.parse_args(["--seconds", text])
    with pytest.raises(argparse.ArgumentTypeError, match=repr(text)):
        common.positive()(text)
    assert common.positive(int)("3") == 3


def test_json_goes_to_the_file_or_alone_to_stdout(tmp_path, capsys) -> None:
    assert common.write_json(None, {"a": 1}) is False
    assert common.write_json(tmp_path / "f.json", {"a": 1}) is False
    assert json.loads((tmp_path / "f.json").read_text()) == {"a": 1}
    assert capsys.readouterr().out == ""
    assert common.write_json("-", {"a": 1}) is True
    assert json.loads(capsys.readouterr().out) == {"a": 1}


def test_report_lines() -> None:
    assert common.table_head("a", "bb") == "| a | bb |\n|---|---|"
    assert common.aligned([("x", "1"), ("longer", "2")]) == ["  x       1", "  longer  2"]
    assert common.param_args({"a": 1, "b": "'x'"}) == ["-p", "a:=1", "-p", "b:='x'"]
    assert common.topic_list(["a", "/b"]) == "['a', '/b']"


def test_the_runner_refuses_an_unknown_benchmark_naming_it() -> None:
    out = subprocess.run([sys.executable, "-m", "benchmarks", "nosuch"], cwd=REPO_ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 2
    assert "no benchmark 'nosuch'" in out.stderr
