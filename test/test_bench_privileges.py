"""benchmarks.suite's privilege cases: how a run is made an ordinary user's, and the table.

The suite's realtime runs as this process is and as an ordinary user would
run it (no CAP_SYS_NICE, RLIMIT_RTPRIO 0, no PM QoS request), side by side;
these tests pin the command, what is read from a run folder and the table's
arithmetic, without running the suite.
"""

from __future__ import annotations

import math
import shutil
import subprocess

import pytest

from benchmarks import common

RUN_SUITE = ["bash", "/repo/scripts/run_suite.sh", "--mode", "realtime"]


def test_as_root_the_non_root_case_drops_cap_sys_nice_the_rtprio_and_the_pm_qos() -> None:
    cmd = common.non_root_cmd([*RUN_SUITE, "--cpu-wake-latency", "auto"], euid=0)
    assert cmd[:6] == ["prlimit", "--rtprio=0:0", "--", "setpriv", "--inh-caps=-sys_nice",
                       "--bounding-set=-sys_nice"]
    assert cmd[6:] == [*RUN_SUITE, "--cpu-wake-latency", "off"]  # root owns the device
    assert common.non_root_cmd(RUN_SUITE, euid=0)[-2:] == ["--cpu-wake-latency", "off"]
    # a user already has no capability to drop, and cannot write the device anyway
    assert common.non_root_cmd(RUN_SUITE, euid=1001) == ["prlimit", "--rtprio=0:0", "--",
                                                         *RUN_SUITE]
    assert "cpu_wake_latency off" in common.privileges_text(common.NON_ROOT, euid=0)
    assert common.privileges_text(common.NON_ROOT, euid=1001) == (
        "uid 1001, CAP_SYS_NICE dropped, RLIMIT_RTPRIO 0")


@pytest.mark.skipif(shutil.which("prlimit") is None or shutil.which("setpriv") is None,
                    reason="needs util-linux prlimit and setpriv")
def test_the_non_root_command_really_cannot_take_sched_fifo() -> None:
    probe = ["python3", "-c", "import os, resource; print(resource.getrlimit("
             "resource.RLIMIT_RTPRIO)[0]); os.sched_setscheduler(0, os.SCHED_FIFO, "
             "os.sched_param(20))"]
    out = subprocess.run(common.non_root_cmd(probe), capture_output=True, text=True, timeout=30)
    assert out.stdout.strip() == "0"
    assert out.returncode != 0 and "PermissionError" in out.stderr


@pytest.mark.parametrize(("log", "said"), [
    ("[INFO] [1.0] [plant]: running SCHED_FIFO at priority 20\n", "SCHED_FIFO 20"),
    ("[WARN] [1.0] [pi_controller]: sched_priority 20: SCHED_FIFO refused (RLIMIT_RTPRIO 0 < "
     "20 and no CAP_SYS_NICE); running at normal priority (docs/INSTALL.md)\n",
     "normal (RLIMIT_RTPRIO 0 < 20 and no CAP_SYS_NICE)"),
    ("[INFO] [1.0] [pi_controller]: normal scheduling (sched_priority 0)\nnext\n",
     "normal (sched_priority 0)"),
    ("[INFO] [1.0] [pi_controller]: normal scheduling (sched_priority 0)\n[INFO] [1.1] "
     "[pi_controller]: normal priority with a 100 us EEVDF slice (sched_slice_us)\n",
     "normal, slice 100 us"),
    ("[INFO] [1.0] [pi_controller]: started\n", "not said"),
])
def test_a_node_s_scheduling_is_read_from_its_log(log: str, said: str) -> None:
    assert common.sched_from_log(log) == said


def test_the_plant_s_report_and_the_controller_s_trips_in_one_phrase() -> None:
    assert common.sched_of({"sched_got": "SCHED_FIFO 20", "sched_why": ""}) == "SCHED_FIFO 20"
    assert common.sched_of({"sched_got": "normal", "sched_why": "RLIMIT_RTPRIO 0 < 20"}) == (
        "normal (RLIMIT_RTPRIO 0 < 20)")
    assert common.sched_of({}) == "not said"
    summary = ("final command 0 V sent; summary: answered 5001 samples, held 0, stale 36 "
               "time(s), saturated 362")
    assert common.failsafe_trips("other line\n" + summary) == 36
    assert common.failsafe_trips("killed before its summary") is None


def realtime(**over: object) -> dict:
    rt = {"answers_on_time": 990, "answers_late": 6, "answers_missing": 4, "late_ticks": 12,
          "late_answers": 10, "samples": 1001, "max_lag_ms": 142.66, "failsafe_trips": 2,
          "latency_p50_ms": 0.2, "latency_p99_ms": 2.4, "latency_p999_ms": 5.25,
          "real_time_factor": 0.9996, "load_start": 7.0, "load_end": 7.5,
          "privileges": "root, CAP_SYS_NICE", "sched": {"plant": "SCHED_FIFO 20",
                                                         "pi_controller": "SCHED_FIFO 20"},
          "scheduling": {"cpu_wake_latency": "auto: 0 us held", "timer_slack": "0 ns"}}
    rt.update(over)
    return rt


def test_the_privilege_table_sets_each_case_s_figures_side_by_side(monkeypatch) -> None:
    from benchmarks import suite
    monkeypatch.setattr(suite.os, "cpu_count", lambda: 2)
    user = realtime(answers_on_time=844, answers_late=100, answers_missing=56,
                    max_lag_ms=8.2, failsafe_trips=None, latency_p999_ms=math.nan,
                    sched={"plant": "normal (RLIMIT_RTPRIO 0 < 20 and no CAP_SYS_NICE)"})
    lines = suite.privilege_table({"as-is": [realtime()], "non-root": [user, user]})
    assert lines[:2] == ["| realtime | as-is | non-root #1 | non-root #2 |",
                         "|---|---|---|---|"]
    cells = [line.removeprefix("| ").removesuffix(" |").split(" | ") for line in lines[2:]]
    rows = {name: values for name, *values in cells}
    # on time over on time + late + missing: 990 / 1000, 844 / 1000
    assert rows["answers inside the window"][:2] == ["99.00 %", "84.40 %"]
    assert rows["late ticks / late answers"][0] == "12 / 10 of 1001"
    assert rows["longest plant stall"][:2] == ["142.7 ms", "8.2 ms"]
    assert rows["fail-safe trips (the run's end: 1)"][:2] == ["2", "-"]  # no summary: "-"
    assert rows["sample->command->plant p50/p99/p99.9"][:2] == ["0.20/2.40/5.25 ms",
                                                                 "0.20/2.40/- ms"]
    assert rows["plant scheduling (sched_got)"][1].startswith("normal (RLIMIT_RTPRIO 0")
    assert rows["controller scheduling"][1:] == ["-", "-"]  # not in its report
    assert rows["plant PM QoS / timer slack"][0] == "auto: 0 us held / 0 ns"
    assert rows["load average at start / end"][0] == "7.00 / 7.50 on 2 CPUs"
    assert all(len(v) == 3 for v in rows.values())


def test_sched_priority_and_the_privilege_cases_are_checked() -> None:
    from benchmarks import suite
    assert suite.sched_priority("auto") == "auto" and suite.sched_priority("20") == "20"
    for bad in ("-1", "100", "fifo"):
        with pytest.raises(Exception, match=repr(bad)):
            suite.sched_priority(bad)
    assert suite.privilege_cases("both") == ["as-is", "non-root"]
    assert suite.privilege_cases("non-root") == ["non-root"]
