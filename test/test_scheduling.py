"""nodes.scheduling: which threads get SCHED_FIFO.

Run in a child process: SCHED_FIFO on pytest itself would outlive the test.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys

import pytest

CAP_SYS_NICE = 23


def fifo_permission(priority: int) -> str:
    """What lets this process take SCHED_FIFO at `priority`, for a skip's message."""
    status = dict(line.split(":\t", 1) for line in open("/proc/self/status").read().splitlines()
                  if ":\t" in line)
    cap = int(status.get("CapEff", "0"), 16) >> CAP_SYS_NICE & 1
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return (f"CAP_SYS_NICE {'held' if cap else 'not held'}, RLIMIT_RTPRIO {soft} "
            f"({'>=' if soft >= priority else '<'} {priority})")


CHILD = r"""
import ctypes, json, os, threading, time
from pneumatic_suspension_ros.nodes.scheduling import set_realtime_priority

libc = ctypes.CDLL(None)
ready = threading.Barrier(3)

def named(name):
    libc.prctl(15, name.encode(), 0, 0, 0)  # PR_SET_NAME, as Fast DDS names its threads
    ready.wait()
    time.sleep(5)

for name in ("dds.asyn.0.0", "dds.udp.7412"):
    threading.Thread(target=named, args=(name,), daemon=True).start()
ready.wait()

class Log:
    def info(self, text): print(text, flush=True)
    def warning(self, text): print(text, flush=True)

def probe():  # what the kernel allows, asked without the function under test
    global refused
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
    except OSError as exc:
        refused = str(exc)

refused = None
prober = threading.Thread(target=probe)
prober.start()
prober.join()
ok = set_realtime_priority(5, Log())
policies = {}
for tid in os.listdir("/proc/self/task"):
    name = open(f"/proc/self/task/{tid}/comm").read().strip()
    policies[name] = os.sched_getscheduler(int(tid))
print(json.dumps({"ok": ok, "refused": refused, "policies": policies}))
"""


def test_fifo_for_tick_and_receive_threads_never_for_the_async_writer():
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True,
                         timeout=60, env=dict(os.environ))
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    if doc["refused"] is not None:  # not permitted here: nothing to test
        assert not doc["ok"], "set_realtime_priority said yes where the kernel refuses"
        pytest.skip(f"SCHED_FIFO not permitted here ({doc['refused']}; "
                    f"{fifo_permission(5)}): {out.stdout}")
    assert doc["ok"], f"permitted here ({fifo_permission(5)}), but refused: {out.stdout}"
    policies = doc["policies"]
    assert policies["dds.asyn.0.0"] == os.SCHED_OTHER, policies
    assert policies["dds.udp.7412"] == os.SCHED_FIFO, policies
    assert os.SCHED_FIFO in {v for k, v in policies.items() if not k.startswith("dds.")}, policies


@pytest.mark.parametrize(("limit", "cap", "refused"), [
    (0, False, "RLIMIT_RTPRIO 0 < 20 and no CAP_SYS_NICE"), (19, False, "RLIMIT_RTPRIO 19 < 20"),
    (20, False, None), (0, True, None)])
def test_fifo_permission_names_the_missing_grant(limit, cap, refused):
    from pneumatic_suspension_ros.nodes import scheduling  # the product's, not the skip's
    got = scheduling.fifo_permission(20, rtprio_limit=limit, cap_sys_nice=cap)
    assert got == refused if refused is None else refused in got


DROPPED = r"""
import json, resource
resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))  # lowering is always allowed
from pneumatic_suspension_ros.nodes import scheduling

class Log:
    lines = []
    def info(self, text): self.lines.append(text)
    def warning(self, text): self.lines.append(text)

log = Log()
ok = scheduling.set_realtime_priority(20, log)
print(json.dumps({"ok": ok, "got": scheduling.scheduling_values(), "log": log.lines}))
"""


@pytest.mark.skipif(shutil.which("setpriv") is None, reason="needs util-linux setpriv")
def test_a_refused_fifo_says_why_in_the_log_and_the_report():
    """Without CAP_SYS_NICE (dropped by setpriv) and RLIMIT_RTPRIO 0: the node runs at
    normal priority and says which grants are missing (docs/INSTALL.md)."""
    out = subprocess.run(["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice",
                          sys.executable, "-c", DROPPED], capture_output=True, text=True,
                         timeout=60, env=dict(os.environ))
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    why = "RLIMIT_RTPRIO 0 < 20 and no CAP_SYS_NICE"
    assert doc["ok"] is False, doc
    assert doc["got"] == {"sched_asked": "SCHED_FIFO 20", "sched_got": "normal",
                          "sched_why": why}, doc
    assert any(why in line and "INSTALL.md" in line for line in doc["log"]), doc["log"]


SLACK = r"""
import json, threading
from pneumatic_suspension_ros.nodes import scheduling

class Log:
    lines = []
    def info(self, text): self.lines.append(text)
    def warning(self, text): self.lines.append(text)

got = scheduling.set_timer_slack(1, Log())
later = []  # a thread started afterwards inherits it
prctl = scheduling._libc_prctl()
t = threading.Thread(target=lambda: later.append(prctl(scheduling.PR_GET_TIMERSLACK, 0)))
t.start(); t.join()
print(json.dumps({"got": got, "proc": open("/proc/self/timerslack_ns").read().strip(),
                  "later": later[0], "report": scheduling.scheduling_values(),
                  "log": Log.lines}))
"""


def test_timer_slack_is_set_on_the_loop_thread_read_back_and_reported():
    """In a child process: the slack is the calling thread's, and outlives the call."""
    out = subprocess.run([sys.executable, "-c", SLACK], capture_output=True, text=True,
                         timeout=60, env=dict(os.environ))
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    assert (doc["got"], doc["proc"], doc["later"]) == (1, "1", 1), doc
    assert doc["report"] == {"timer_slack": "1 ns"}
    assert doc["log"] == ["timer_slack_ns: the loop's thread has 1 ns of timer slack"]


def test_a_refused_timer_slack_is_a_warning_and_reported():
    from pneumatic_suspension_ros.nodes import scheduling

    calls: list[tuple[int, int]] = []

    def refuse(option: int, arg: int) -> int:
        calls.append((option, arg))
        raise OSError(1, "Operation not permitted")

    class Log(list):
        info = warning = list.append

    log = Log()
    saved = dict(scheduling.GOT)
    try:
        assert scheduling.set_timer_slack(5000, log, prctl=refuse) is None
        assert scheduling.GOT["timer_slack"].startswith("5000 ns asked: refused")
        assert calls == [(scheduling.PR_SET_TIMERSLACK, 5000)]
        assert "prctl refused" in log[0]
        # the default asks for the kernel's own and says nothing
        assert scheduling.set_timer_slack(50_000, log, prctl=lambda o, a: 50_000) == 50_000
        assert len(log) == 1 and scheduling.GOT["timer_slack"] == "50000 ns"
    finally:
        scheduling.GOT.clear()
        scheduling.GOT.update(saved)


SLICE = r"""
import json, os, sys, threading, time
from pneumatic_suspension_ros.nodes import scheduling

class Log:
    lines = []
    def info(self, text): self.lines.append(text)
    def warning(self, text): self.lines.append(text)

if sys.argv[1] == "ignored":  # a kernel before 6.12: the request is accepted, the slice stays
    calls = scheduling._sched_attr_calls()
    scheduling._sched_attr_calls = lambda: (calls[0], lambda tid: 0)
started = threading.Event()
threading.Thread(target=lambda: (started.set(), time.sleep(5)), daemon=True).start()
started.wait()  # a thread of the middleware's, there before the request
ok = scheduling.set_realtime_priority(0, Log()) or scheduling.set_fair_slice(
    int(sys.argv[2]), Log())
later = {}
t = threading.Thread(target=lambda: later.update(tid=threading.get_native_id(), slice=[
    line for line in open(f"/proc/self/task/{threading.get_native_id()}/sched")
    if line.startswith("se.slice")]))
t.start(); t.join()
slices = {}
for tid in os.listdir("/proc/self/task"):
    try:  # the joined thread may still be listed, its files gone
        lines = open(f"/proc/self/task/{tid}/sched").readlines()
    except FileNotFoundError:
        continue
    slices[tid] = next(int(x.split(":")[1]) for x in lines if x.startswith("se.slice"))
print(json.dumps({"ok": ok, "got": scheduling.scheduling_values(), "log": Log.lines,
                  "slices": slices, "later": int(later["slice"][0].split(":")[1])}))
"""


def _slice_child(*args: str) -> dict:
    """SLICE in a child as an unprivileged user would run it (CAP_SYS_NICE dropped, where
    setpriv is there): the slice must need no privilege."""
    drop = (["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice"]
            if shutil.which("setpriv") else [])
    out = subprocess.run([*drop, sys.executable, "-c", SLICE, *args], capture_output=True,
                         text=True, timeout=60, env=dict(os.environ))
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _custom_slices() -> bool:
    """Linux >= 6.12 honours sched_attr.sched_runtime for SCHED_OTHER."""
    major, minor = (int(x) for x in os.uname().release.split(".")[:2])
    return (major, minor) >= (6, 12)


@pytest.mark.skipif(not os.path.exists("/proc/self/sched"), reason="no /proc/<pid>/sched")
def test_normal_priority_asks_every_thread_for_a_short_slice_without_privilege():
    """Every thread (those there before too) and every thread made after get the slice,
    and the report says so; on a kernel that ignores it the report says that."""
    if not _custom_slices():
        pytest.skip(f"Linux {os.uname().release} has no custom EEVDF slices (>= 6.12)")
    doc = _slice_child("honoured", "250")
    assert doc["ok"] is True, doc
    assert set(doc["slices"].values()) == {250_000}, doc["slices"]
    assert doc["later"] == 250_000, doc
    assert doc["got"]["sched_got"] == "normal, slice 250 us", doc["got"]
    assert any("250 us EEVDF slice" in line for line in doc["log"]), doc["log"]
    # below the kernel's least slice: asked for as the least (0.1 ms)
    assert _slice_child("honoured", "1")["got"]["sched_got"] == "normal, slice 100 us"


def test_a_kernel_that_keeps_its_slice_is_reported_not_hidden():
    doc = _slice_child("ignored", "100")
    assert doc["ok"] is False, doc
    assert doc["got"]["sched_got"] == "normal", doc["got"]
    assert doc["got"]["sched_why"].endswith(
        "; sched_slice_us 100: this kernel (" + os.uname().release + ") keeps its default "
        "slice (custom slices need Linux >= 6.12)"), doc["got"]
    assert any("the kernel's default slice stays" in line for line in doc["log"]), doc["log"]


def test_slice_zero_leaves_the_kernel_default():
    doc = _slice_child("honoured", "0")
    assert doc["ok"] is False and doc["got"]["sched_got"] == "normal", doc
    assert len(set(doc["slices"].values())) == 1 and doc["later"] in doc["slices"].values(), doc
