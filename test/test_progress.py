"""Progress on long work: drawn on a terminal only, at most once a period, saying where the run is."""

from __future__ import annotations

import io
import sys

import pytest

from pneumatic_suspension_ros.progress import ProgressBar, StatusLine, suite_status


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_stream_that_is_not_a_terminal_gets_nothing() -> None:
    out = io.StringIO()
    with ProgressBar("sweep", 3, stream=out) as bar:
        for _ in range(3):
            bar.advance()
    status = StatusLine(lambda: "run: sim 1.0/2 s", stream=out)
    assert not status.poll()
    status.close()
    assert out.getvalue() == ""


def test_the_bar_redraws_at_most_once_a_period_and_ends_its_line() -> None:
    clock, out = FakeClock(), Terminal()
    with ProgressBar("tune", 4, stream=out, clock=clock, period=1.0, width=8) as bar:
        assert out.getvalue().count("\r") == 1  # drawn once on entry: 0/4
        bar.advance()
        assert out.getvalue().count("\r") == 1  # inside the period: not redrawn
        clock.t += 2.0
        bar.advance()
        assert out.getvalue().endswith("tune [####....] 2/4, 2 s, ~2 s left")
        clock.t += 2.0
        bar.advance(2)  # the last piece is always drawn
        # padded over the longer text before it
        assert out.getvalue().rstrip(" ").endswith("\rtune [########] 4/4, 4 s")
    assert out.getvalue().endswith("4/4, 4 s\n")


def test_wrap_advances_once_an_item_and_a_shorter_text_pads_over_the_longer() -> None:
    clock, out = FakeClock(), Terminal()
    bar = ProgressBar("x", 2, stream=out, clock=clock, period=0.0, width=2)
    assert list(bar.wrap("ab")) == ["a", "b"]
    assert bar.done == 2
    bar.close()
    assert out.getvalue().endswith("x [##] 2/2, 0 s\n")
    with pytest.raises(ValueError, match="-1"):
        ProgressBar("x", -1)


def test_the_status_line_refreshes_about_once_a_second_with_what_there_is() -> None:
    clock, out = FakeClock(), Terminal()
    said: list[str | None] = [None]
    status = StatusLine(lambda: said[0], stream=out, clock=clock, period=1.0)
    assert not status.poll()  # nothing heard yet: nothing drawn
    said[0] = "run: sim 0.5/10 s"
    assert status.poll()
    clock.t += 0.5
    said[0] = "run: sim 1/10 s"
    assert not status.poll()  # within the second
    clock.t += 0.6
    assert status.poll()
    assert out.getvalue() == "\rrun: sim 0.5/10 s\rrun: sim 1/10 s  "
    status.close()
    assert out.getvalue().endswith("\n")


def test_the_suite_status_reads_the_plant_and_the_metrics_diagnostics() -> None:
    assert suite_status(180.0, None, None) is None
    plant = {"sample": "12001", "sim_time": "12.001", "answers_late": "3",
             "late_answers": "5", "overruns": "0"}
    metrics = {"samples": "11990", "sprung_displacement_rms_mm": "14.921",
               "sprung_accel_rms": "6.7231"}
    assert suite_status(180.0, plant, metrics) == (
        "run: sim 12.0/180 s | samples 12001 | late answers 3, held ticks 5 | "
        "RMS z1 14.9 mm, z1'' 6.72 m/s²")
    # a rig run has no plant: the metrics node's count stands for the samples
    assert suite_status(60.0, None, metrics) == (
        "run: samples 11990 | RMS z1 14.9 mm, z1'' 6.72 m/s²")
    # a value that does not read as a number is left out, not shown as an error
    assert suite_status(1.0, {"sim_time": "n/a"}, None) is None


def test_what_the_command_prints_takes_the_bar_away_first(monkeypatch) -> None:
    clock, bar_out, printed = FakeClock(), Terminal(), io.StringIO()
    monkeypatch.setattr("sys.stdout", printed)
    with ProgressBar("sweep", 2, stream=bar_out, clock=clock, period=10.0, width=2) as bar:
        print("| row 1 |")
        assert bar_out.getvalue().endswith("\r\x1b[K")  # the bar's line, cleared
        bar.advance()  # drawn again at once, though within its period
        assert bar_out.getvalue().endswith("\rsweep [#.] 1/2, 0 s, ~0 s left")
    assert sys.stdout is printed and printed.getvalue() == "| row 1 |\n"
