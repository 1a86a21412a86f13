"""Processes seen from /proc: their CPU over a window, their memory, the suite's nodes below a runner.

Why /proc and not the nodes' own counters: a node's process CPU counts every
thread (rclpy's executor and Fast DDS's), which is what a tick costs the
machine, and it is read without any code in the node's hot path.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path

#: the suite's node executables, as run_suite.sh starts them
NODES = ("plant", "pi_controller", "road_profile", "rms_metrics", "bag_recorder")


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process (/proc/<pid>/stat fields 14 and 15)."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    fields = stat[stat.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_kib(pid: int) -> int | None:
    """Resident memory (VmRSS) of a process; None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    return None


class CpuMonitor:
    """(clock, cpu seconds) samples of one process, to integrate over any window.

    `clock`: time.time by default; time.monotonic to line up with a node's
    steady-clock figures (plant_stats.json's loop_start/end_monotonic_s).
    """

    def __init__(self, pid: int, clock: Callable[[], float] = time.time) -> None:
        self.pid = pid
        self.clock = clock
        self.samples: list[tuple[float, float]] = []

    def sample(self) -> None:
        try:
            self.samples.append((self.clock(), cpu_seconds(self.pid)))
        except (FileNotFoundError, ProcessLookupError):
            pass

    def cpu(self, t0: float, t1: float) -> float:
        """CPU seconds between t0 and t1 (linear between samples); NaN without samples."""
        pts = self.samples
        if not pts:
            return float("nan")

        def at(t: float) -> float:
            for (ta, ca), (tb, cb) in zip(pts, pts[1:]):
                if ta <= t <= tb:
                    return ca + (cb - ca) * (t - ta) / (tb - ta) if tb > ta else ca
            return pts[0][1] if t < pts[0][0] else pts[-1][1]
        return at(t1) - at(t0)

    def share(self, t0: float, t1: float) -> float:
        """CPU seconds per wall second between t0 and t1."""
        return self.cpu(t0, t1) / (t1 - t0) if t1 > t0 else float("nan")


def _node_of(pid: int, names: Sequence[str]) -> str | None:
    """Which of `names` a process is (its executable's name), or None."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[:2]
    except OSError:
        return None
    found = {Path(a.decode(errors="replace")).name for a in argv}
    return next((n for n in names if n in found), None)


def node_processes(root: int, names: Sequence[str] = NODES) -> dict[str, int]:
    """The processes below `root` (run_suite.sh) that are one of `names`, by name."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            ppid = int(stat[stat.rindex(")") + 2:].split()[1])
            children.setdefault(ppid, []).append(int(entry))
    found: dict[str, int] = {}
    todo = [root]
    while todo:
        for pid in children.get(todo.pop(), []):
            todo.append(pid)
            name = _node_of(pid, names)
            if name is not None:
                found.setdefault(name, pid)
    return found


def watch_cpu(proc: subprocess.Popen, nodes: Sequence[str],
              every_s: float = 0.05) -> dict[str, CpuMonitor]:
    """Sample each node's CPU (steady clock, as the plant's loop span) until `proc` ends.

    The process tree is scanned only until every one of `nodes` was seen (a scan
    reads every /proc/<pid>/stat: not to be repeated beside the running loop).
    """
    monitors: dict[str, CpuMonitor] = {}
    scan_until = time.monotonic() + 120.0  # nodes appear during start-up only
    while proc.poll() is None:
        if len(monitors) < len(nodes) and time.monotonic() < scan_until:
            for name, pid in node_processes(proc.pid, nodes).items():
                if name not in monitors:
                    monitors[name] = CpuMonitor(pid, time.monotonic)
        for monitor in monitors.values():
            monitor.sample()
        time.sleep(every_s)
    return monitors
