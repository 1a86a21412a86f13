"""Where a loop process runs: CPU affinity by role, SCHED_FIFO priority, and how
deep an idle CPU may sleep (a PM QoS request on /dev/cpu_dma_latency).

Why per process and for every thread: the middleware's receive threads wake
the node's wait set, so they must neither queue behind other processes nor
run on another CPU than the data they hand over.
"""

from __future__ import annotations

import ctypes
import os
import struct
from collections.abc import Callable, Collection
from typing import Any

from .params import NodeParam

#: what this process asked for and got (one per process: scheduling is the process's),
#: logged as it is decided and reported on every node's /diagnostics (scheduling_values)
GOT: dict[str, str] = {}

#: CAP_SYS_NICE's bit in /proc/self/status CapEff (linux/capability.h)
CAP_SYS_NICE = 23


def _has_cap_sys_nice(status_path: str = "/proc/self/status") -> bool | None:
    try:
        with open(status_path) as status:
            for line in status:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> CAP_SYS_NICE & 1)
    except (OSError, ValueError, IndexError):
        pass
    return None


def fifo_permission(priority: int, rtprio_limit: int | None = None,
                    cap_sys_nice: bool | None = None) -> str | None:
    """Why SCHED_FIFO at `priority` will be refused to this process, or None if permitted.

    Why: a refused request alone says EPERM; a user needs to know which of the
    two grants is missing (docs/INSTALL.md, "Realtime priority"): an
    RLIMIT_RTPRIO of at least `priority` (limits.conf rtprio, systemd
    LimitRTPRIO) or CAP_SYS_NICE (root has it unless dropped).
    """
    if rtprio_limit is None:
        import resource
        rtprio_limit = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
        if rtprio_limit == resource.RLIM_INFINITY:
            rtprio_limit = 99
    if cap_sys_nice is None:
        cap_sys_nice = bool(_has_cap_sys_nice())
    if cap_sys_nice or rtprio_limit >= priority:
        return None
    return f"RLIMIT_RTPRIO {rtprio_limit} < {priority} and no CAP_SYS_NICE"


def scheduling_values() -> dict[str, str]:
    """The process's scheduling as /diagnostics key-values (sched_*, cpu_*)."""
    return dict(GOT)

#: sched_slice_us unless set: what the loop nodes ask for at normal priority (measured in
#: docs/INSTALL.md, "Normal priority")
SLICE_DEFAULT_US = 100

#: the values of cpu_affinity and cpu_wake_latency
SETTINGS = ("auto", "on", "off")
#: which of the allowed CPUs each loop role takes (index into the sorted allowed set)
AFFINITY_ROLES = {"plant": 0, "controller": 1}
#: the roles `auto` pins in realtime. Not the controller: pinned beside the plant it made
#: SCHED_FIFO realtime runs worse (stale trips, max |z1| +150-180 %, README "Benchmarks"),
#: and at normal priority it changed nothing measurable (docs/NODES.md, "Hot path")
AUTO_PINNED = ("plant",)


def sched_priority_param() -> NodeParam:
    return NodeParam("sched_priority", 0,
                     "SCHED_FIFO priority of the process (0: normal scheduling); for realtime "
                     "runs on a loaded machine (needs root or CAP_SYS_NICE)", 0, 99)


#: sched_slice_us's range: the kernel clamps a custom slice to 0.1-100 ms (0: its default)
SLICE_MIN_US, SLICE_MAX_US = 100, 100_000


def sched_slice_param() -> NodeParam:
    return NodeParam("sched_slice_us", SLICE_DEFAULT_US,
                     "at normal priority (SCHED_FIFO not asked or refused), the EEVDF time "
                     "slice every thread asks for, in us (Linux >= 6.12, no privilege "
                     "needed): a short slice lets a waking tick preempt a CPU-bound "
                     "neighbour instead of waiting out its slice; 0 = the kernel's default",
                     0, SLICE_MAX_US, "us")


def cpu_affinity_param() -> NodeParam:
    return NodeParam("cpu_affinity", "auto",
                     "pin every thread of the process to one CPU (plant and controller on "
                     "different ones): auto = on for the plant in realtime when the machine "
                     "has >= 2 CPUs, else off (the controller: on only when asked)",
                     choices=SETTINGS)


def cpu_wake_latency_param() -> NodeParam:
    return NodeParam("cpu_wake_latency", "auto",
                     "hold a PM QoS request of 0 us on /dev/cpu_dma_latency while running, so "
                     "that an idle CPU polls instead of sleeping and a message wakes its "
                     "reader at once: auto = where the device is writable (root, or a udev "
                     "rule), on = the same but a refusal is a warning, off = never",
                     choices=SETTINGS)


def timer_slack_param() -> NodeParam:
    return NodeParam("timer_slack_ns", DEFAULT_TIMER_SLACK_NS,
                     "timer slack of the loop's thread (prctl PR_SET_TIMERSLACK): how much "
                     "later than asked the kernel may end its timed waits, to group wake-ups; "
                     "50000 is the kernel's default for a normal thread (at SCHED_FIFO the "
                     "kernel uses none)", 1, 100_000_000, "ns")


#: the kernel's timer slack of a normal thread (prctl(2): 50 us)
DEFAULT_TIMER_SLACK_NS = 50_000
#: prctl(2) options (linux/prctl.h)
PR_SET_TIMERSLACK, PR_GET_TIMERSLACK = 29, 30


def _libc_prctl() -> Callable[[int, int], int]:
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong,
                           ctypes.c_ulong]
    libc.prctl.restype = ctypes.c_int

    def prctl(option: int, arg: int) -> int:
        rc = libc.prctl(option, arg, 0, 0, 0)
        if rc < 0:
            err = ctypes.get_errno()
            raise OSError(err, os.strerror(err))
        return rc
    return prctl


def set_timer_slack(ns: int, logger: Any,
                    prctl: Callable[[int, int], int] | None = None) -> int | None:
    """The calling thread's timer slack set to `ns` (and every thread it starts later
    inherits it); the slack read back, None where refused (logged).

    Why: a timed wait (the plant's wait for its next tick) may end up to the
    slack late: 50 us by default, 5 % of a tick. Per thread (prctl acts on
    its caller; another thread's /proc timerslack_ns needs CAP_SYS_NICE), so
    it is set from the thread that runs the loop.
    """
    call = _libc_prctl() if prctl is None else prctl
    try:
        call(PR_SET_TIMERSLACK, int(ns))
        got = call(PR_GET_TIMERSLACK, 0)
    except (OSError, AttributeError) as exc:
        logger.warning(f"timer_slack_ns {ns}: prctl refused ({exc}); the thread keeps its own")
        GOT["timer_slack"] = f"{ns} ns asked: refused ({exc})"
        return None
    if ns != DEFAULT_TIMER_SLACK_NS:
        logger.info(f"timer_slack_ns: the loop's thread has {got} ns of timer slack")
    GOT["timer_slack"] = f"{got} ns"
    return got


#: the kernel's PM QoS file: while a process holds it open with a value written, no CPU
#: enters an idle state that takes longer than that many microseconds to leave
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"


def wake_latency_wanted(setting: str) -> bool:
    """Whether `setting` asks for the PM QoS request (in either mode).

    Why lockstep too: every hop of a lockstep tick wakes a reader on the other
    CPU, and its CPUs are busy anyway (lockstep 1.63-2.04x -> 2.08-2.49x real
    time, 3 alternating pairs), so what polling costs is small there.
    """
    if setting not in SETTINGS:
        raise ValueError(f"cpu_wake_latency {setting!r}: expected auto, on or off")
    return setting != "off"


class CpuWakeLatency:
    """A held PM QoS request: 0 us until close() (or the process's end) drops it.

    Why: an idle CPU that halts (a VM's vCPU exits to the host) takes tens of
    microseconds to wake for the next message, on every hop of the loop.
    Measured here (2 vCPUs under KVM, cpuidle haltpoll, which polls for a 0
    request): the floor's ping-pong 5 150-5 620 -> 10 700-11 080 round trips/s,
    lockstep 1.63-2.04x -> 2.08-2.49x real time (docs/NODES.md, "Hot path").
    """

    def __init__(self, fd: int, path: str) -> None:
        self.fd, self.path = fd, path

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def hold_cpu_wake_latency(setting: str, logger: Any,
                          path: str = CPU_DMA_LATENCY) -> CpuWakeLatency | None:
    """The request of `setting`, held; None when not wanted or refused (logged: a
    warning when asked for with on, info under auto)."""
    if not wake_latency_wanted(setting):
        GOT["cpu_wake_latency"] = f"{setting}: not asked"
        return None
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as exc:
        say = logger.warning if setting == "on" else logger.info
        say(f"cpu_wake_latency {setting}: {path} refused ({exc.strerror or exc}); idle CPUs "
            "may sleep deep, which delays each message's wake-up (docs/NODES.md)")
        GOT["cpu_wake_latency"] = f"{setting}: {path} refused ({exc.strerror or exc})"
        return None
    try:
        os.write(fd, struct.pack("i", 0))
    except OSError as exc:
        os.close(fd)
        logger.warning(f"cpu_wake_latency {setting}: writing {path} failed "
                       f"({exc.strerror or exc}); no request held")
        GOT["cpu_wake_latency"] = f"{setting}: writing {path} failed ({exc.strerror or exc})"
        return None
    logger.info(f"cpu_wake_latency {setting}: holding a 0 us PM QoS request on {path}")
    GOT["cpu_wake_latency"] = f"{setting}: 0 us held"
    return CpuWakeLatency(fd, path)


def affinity_cpu(role: str, setting: str, mode: str,
                 allowed: Collection[int] | None = None) -> int | None:
    """The CPU `role` is pinned to under `setting` in `mode`, or None (not pinned).

    Why roles and not numbers: plant and controller must land on different
    CPUs so that the one answering does not wait for the other to be
    descheduled; on one CPU pinning cannot help and is skipped.
    """
    if role not in AFFINITY_ROLES:
        raise ValueError(f"cpu_affinity role {role!r}: expected one of "
                         f"{', '.join(AFFINITY_ROLES)}")
    if setting not in SETTINGS:
        raise ValueError(f"cpu_affinity {setting!r}: expected auto, on or off")
    cpus = sorted(os.sched_getaffinity(0) if allowed is None else allowed)
    if setting == "off" or len(cpus) < 2 or (setting == "auto" and (
            mode != "realtime" or role not in AUTO_PINNED)):
        return None
    return cpus[AFFINITY_ROLES[role] % len(cpus)]


def _thread_name(tid: str) -> str:
    try:
        with open(f"/proc/self/task/{tid}/comm") as comm:
            return comm.read().strip()
    except OSError:
        return ""


def _each_thread(apply: Callable[[int], object], skip: tuple[str, ...] = ()) -> Exception | None:
    """`apply` to every thread of this process (but those named skip*); the refusal, if any.

    Why every thread: the middleware's receive threads wake the node's wait set.
    """
    try:
        for tid in os.listdir("/proc/self/task"):
            if skip and _thread_name(tid).startswith(skip):
                continue
            apply(int(tid))
    except (OSError, AttributeError) as exc:
        return exc
    return None


def pin_process(role: str, setting: str, mode: str, logger: Any) -> int | None:
    """Pin every thread of this process (the middleware's too) to affinity_cpu(); the CPU."""
    cpu = affinity_cpu(role, setting, mode)
    if cpu is None:
        GOT["cpu_affinity"] = f"{setting}: not pinned"
        return None
    refused = _each_thread(lambda tid: os.sched_setaffinity(tid, {cpu}))
    if refused is not None:
        logger.warning(f"cpu_affinity {setting}: pinning {role} to CPU {cpu} refused "
                       f"({refused}); running unpinned")
        GOT["cpu_affinity"] = f"{setting}: CPU {cpu} refused ({refused})"
        return None
    logger.info(f"cpu_affinity {setting}: {role} pinned to CPU {cpu}")
    GOT["cpu_affinity"] = f"{setting}: CPU {cpu}"
    return cpu


#: threads left at normal priority: Fast DDS's asynchronous writer thread
#: ("dds.asyn.<domain>.<n>") was seen spinning at 94 % of a CPU after a reader
#: process vanished; at SCHED_FIFO, pinned beside the plant's tick thread, it
#: starved the tick for 14 minutes (the run never ended). At normal priority it
#: only runs while the FIFO threads sleep.
NORMAL_PRIORITY_THREADS = ("dds.asyn",)


class _SchedAttr(ctypes.Structure):
    """struct sched_attr (linux/sched/types.h): what sched_setattr(2) takes."""

    _fields_ = [("size", ctypes.c_uint32), ("sched_policy", ctypes.c_uint32),
                ("sched_flags", ctypes.c_uint64), ("sched_nice", ctypes.c_int32),
                ("sched_priority", ctypes.c_uint32), ("sched_runtime", ctypes.c_uint64),
                ("sched_deadline", ctypes.c_uint64), ("sched_period", ctypes.c_uint64),
                ("sched_util_min", ctypes.c_uint32), ("sched_util_max", ctypes.c_uint32)]


#: sched_setattr / sched_getattr (asm/unistd_64.h; the same numbers on x86-64 and arm64's
#: generic table are 314/315 and 274/275)
_SYSCALLS = {"x86_64": (314, 315), "aarch64": (274, 275)}


def _sched_attr_calls() -> tuple[Callable[[int, int], int], Callable[[int], int]] | None:
    """(set slice ns of a thread -> errno, read a thread's slice ns) or None off Linux."""
    numbers = _SYSCALLS.get(os.uname().machine)
    if numbers is None:
        return None
    libc = ctypes.CDLL(None, use_errno=True)
    set_nr, get_nr = numbers

    def set_slice(tid: int, ns: int) -> int:
        nice = os.getpriority(os.PRIO_PROCESS, tid)  # sched_setattr sets nice too: keep it
        attr = _SchedAttr(size=ctypes.sizeof(_SchedAttr), sched_policy=os.SCHED_OTHER,
                          sched_nice=nice, sched_runtime=ns)
        return 0 if libc.syscall(set_nr, tid, ctypes.byref(attr), 0) == 0 else ctypes.get_errno()

    def get_slice(tid: int) -> int:
        attr = _SchedAttr()
        if libc.syscall(get_nr, tid, ctypes.byref(attr), ctypes.sizeof(_SchedAttr), 0) != 0:
            return -1
        return int(attr.sched_runtime)

    return set_slice, get_slice


def set_fair_slice(slice_us: int, logger: Any) -> bool:
    """Ask the EEVDF scheduler for a `slice_us` time slice on every thread; True if granted.

    Why: at normal priority beside a CPU-bound process, a tick that wakes
    waits until the neighbour's slice (about 3 ms, longer the more CPUs)
    ends before it runs. A task whose own slice is shorter gets an earlier
    virtual deadline and, since Linux 6.12, preempts on wake-up; it gets no
    more CPU than before, only sooner, so an unprivileged user may ask. On
    older kernels the request is accepted and ignored: read back to know.
    """
    if slice_us <= 0:
        return False
    ns = max(slice_us, SLICE_MIN_US) * 1000
    calls = _sched_attr_calls()
    if calls is None:
        why = f"sched_slice_us {slice_us}: no sched_setattr on {os.uname().machine}"
    else:
        set_slice, get_slice = calls
        errors: list[int] = []
        refused = _each_thread(lambda tid: errors.append(set_slice(tid, ns)))
        failed = refused or next((e for e in errors if e), 0)
        if failed:
            why = f"sched_slice_us {slice_us}: refused ({os.strerror(failed) if isinstance(failed, int) else failed})"
        elif get_slice(0) != ns:
            why = (f"sched_slice_us {slice_us}: this kernel ({os.uname().release}) keeps its "
                   "default slice (custom slices need Linux >= 6.12)")
        else:
            logger.info(f"normal priority with a {ns // 1000} us EEVDF slice (sched_slice_us)")
            GOT["sched_got"] = f"normal, slice {ns // 1000} us"
            return True
    logger.warning(f"{why}; the kernel's default slice stays")
    GOT["sched_why"] = f"{GOT.get('sched_why', '')}; {why}".lstrip("; ")
    return False


def set_realtime_priority(priority: int, logger: Any) -> bool:
    """SCHED_FIFO at `priority` for the threads of this process (0: leave as is).

    Every thread but NORMAL_PRIORITY_THREADS: the tick and the middleware's
    receive and event threads. Measured here with two busy neighbours:
    realtime overruns 4-34 -> 0 in 3 s.
    """
    GOT["sched_asked"] = f"SCHED_FIFO {priority}" if priority > 0 else "normal"
    if priority <= 0:
        GOT["sched_got"] = "normal"
        why = fifo_permission(1)  # would any FIFO priority be granted here?
        GOT["sched_why"] = "sched_priority 0" + (f"; SCHED_FIFO not permitted: {why}"
                                                 if why else "")
        logger.info(f"normal scheduling ({GOT['sched_why']})")
        return False
    refused = _each_thread(
        lambda tid: os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority)),
        skip=NORMAL_PRIORITY_THREADS)
    if refused is not None:
        why = fifo_permission(priority) or str(refused)  # permitted, yet refused: the OS's
        logger.warning(f"sched_priority {priority}: SCHED_FIFO refused ({why}); running at "
                       "normal priority (docs/INSTALL.md, 'Realtime priority')")
        GOT["sched_got"], GOT["sched_why"] = "normal", why
        return False
    logger.info(f"running SCHED_FIFO at priority {priority}")
    GOT["sched_got"] = f"SCHED_FIFO {priority}"
    return True


__all__ = ["AFFINITY_ROLES", "AUTO_PINNED", "CPU_DMA_LATENCY", "DEFAULT_TIMER_SLACK_NS", "GOT",
           "NORMAL_PRIORITY_THREADS", "SETTINGS", "CpuWakeLatency", "affinity_cpu",
           "cpu_affinity_param", "cpu_wake_latency_param", "fifo_permission",
           "hold_cpu_wake_latency", "pin_process", "sched_priority_param", "sched_slice_param",
           "scheduling_values", "set_fair_slice", "set_realtime_priority", "set_timer_slack",
           "timer_slack_param", "wake_latency_wanted"]
