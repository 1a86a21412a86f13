"""benchmarks.suite's CPU accounting: the figures the lockstep / floor ratio is bounded by.

The benchmark prints each node's CPU a tick over the plant's loop and the
floor's CPU a round trip; these tests pin the arithmetic and the process
discovery it rests on, without running the suite.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    """The suite benchmark's module (what its CPU rows and process discovery use)."""
    from benchmarks import suite

    return suite


def test_cpu_between_two_instants_is_linear_between_samples(bench) -> None:
    monitor = bench.CpuMonitor(pid=1, clock=lambda: 0.0)
    assert math.isnan(monitor.cpu(0.0, 1.0))  # nothing sampled: no figure, not 0
    monitor.samples = [(0.0, 1.0), (1.0, 2.0), (2.0, 4.0)]
    assert monitor.cpu(0.5, 1.5) == pytest.approx(3.0 - 1.5)
    assert monitor.cpu(-1.0, 3.0) == pytest.approx(3.0)  # clamped to the samples' span
    assert monitor.share(0.0, 2.0) == pytest.approx(1.5)


def test_the_floor_cpu_is_the_ping_and_the_echo_per_round_trip(bench) -> None:
    ping = {"round_trips": 1000, "ping_cpu_s": 0.05}
    echo_said = "ready\n" + json.dumps({"answers": 1100, "cpu_s": 0.066}) + "\n"
    from benchmarks import floor
    cpu = floor.cpu_per_round_trip(ping, echo_said)
    assert cpu["ping_cpu_us"] == pytest.approx(50.0)
    assert cpu["echo_cpu_us"] == pytest.approx(60.0)
    assert cpu["cpu_us"] == pytest.approx(110.0)
    killed = floor.cpu_per_round_trip(ping, "ready\n")  # the echo never said its CPU
    assert math.isnan(killed["echo_cpu_us"]) and math.isnan(killed["cpu_us"])


def test_deliveries_a_tick_count_every_reader_of_the_loop_topics(bench, tmp_path) -> None:
    shutil.copy(REPO_ROOT / "config" / "case2_random_integrated.yaml", tmp_path / "params.yaml")
    # road_height, sprung_accel, valve_voltage, suspension_state: one reader each in the
    # loop (plant, controller, plant, rms_metrics), and the recorder on all four
    assert bench.deliveries_per_tick(tmp_path, record=False) == 4
    assert bench.deliveries_per_tick(tmp_path, record=True) == 8


def test_the_cpu_rows_say_the_rate_the_cpu_allows(bench, monkeypatch) -> None:
    monkeypatch.setattr(bench.os, "cpu_count", lambda: 2)
    ls = {"cpu_us_per_tick_total": 500.0, "deliveries_per_tick": 8,
          "cpu_us_per_tick": {"plant": 200.0, "pi_controller": 300.0}}
    floor = {"raw": {"round_trips_per_s": 10_000.0, "cpu_us": 120.0}}
    (name, text), (_, bound) = bench.cpu_rows(ls, floor)
    assert "500 us = plant 200 + pi_controller 300" in text
    assert "62.5 us a message, the floor's raw 60.0" in text
    # 2 CPUs / 500 us = 4000 ticks/s = 0.4 of 10 000; 0.5 of it needs 2 / 5000 s = 400 us
    assert "= 4000 ticks/s" in bound and "0.400 of raw" in bound and "<= 400 us" in bound
    assert bench.cpu_bound_ratio(ls, floor) == pytest.approx(0.4)
    [(_, missing)] = bench.cpu_rows({}, floor)
    assert missing.startswith("not measured")
    assert math.isnan(bench.cpu_bound_ratio({}, floor))


def test_node_processes_are_found_below_the_runner_by_executable_name(bench,
                                                                      tmp_path) -> None:
    exe = tmp_path / "rms_metrics"
    exe.symlink_to(sys.executable)  # a process whose argv[0] ends in a node's name
    child = subprocess.Popen([str(exe), "-c", "import time; time.sleep(30)"])
    try:
        found: dict[str, int] = {}
        deadline = time.monotonic() + 10.0
        while "rms_metrics" not in found and time.monotonic() < deadline:
            time.sleep(0.01)  # its cmdline is the new program's once exec is done
            found = bench.node_processes(os.getpid())
        assert found.get("rms_metrics") == child.pid
        assert "plant" not in found
    finally:
        child.kill()
        child.wait()
