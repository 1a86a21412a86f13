"""Build the portable C controller (ecu/) and drive it from Python, beside its Python twin.

Why here: test_ecu_law.py compares the C library with the Python core sample by
sample; this module compiles it (any compiler, double or float), loads it with
ctypes, and gives both sides one interface:

  EcuController(lib, params)   the C library: step / poll / shutdown / set_gains
  PyController(params)         loop.controller_step.ControllerStep, the very class
                               nodes/pi_controller.py runs per sample (the gate,
                               the watchdog and the law), in the same interface

Both return Command tuples, so a test asserts `c == py` on whole answers.
"""

from __future__ import annotations

import ctypes
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from pneumatic_suspension_ros.loop.controller_step import ControllerStep, Outcome
from pneumatic_suspension_ros.loop.watchdog import Action
from pneumatic_suspension_ros.model.laws import make_law
from pneumatic_suspension_ros.model.params import CONTROL_LAWS, ControllerParams
from pneumatic_suspension_ros.model.safety import Verdict

REPO_ROOT = Path(__file__).resolve().parent.parent
ECU_DIR = REPO_ROOT / "ecu"
INCLUDE = ECU_DIR / "include"
SOURCES = sorted((ECU_DIR / "src").glob("*.c"))
#: the per-tick translation units: no call out of the library (no libm, no libc)
PER_TICK = ("psr_ecu_law.c", "psr_ecu_guard.c")
#: the flags the library promises to build clean with (docs/ECU.md)
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off", "-O2")
CPPCHECK = ("cppcheck", "--enable=warning,style,portability", "--error-exitcode=1",
            "--std=c99", "--quiet")

#: ControllerParams' fields in the order of psr_ecu_gains (law first)
GAIN_FIELDS = tuple(name for name in ControllerParams.__dataclass_fields__ if name != "law")
VERDICTS = (Verdict.ACCEPTED, Verdict.RESUMED, Verdict.NON_FINITE, Verdict.OUT_OF_RANGE,
            Verdict.DUPLICATE, Verdict.OUT_OF_ORDER)
ACTIONS = (Action.NONE, Action.TRIP, Action.REPEAT)


def build(out_dir: Path, cc: str, real: str, extra: tuple[str, ...] = ()) -> Path:
    """Compile the library into out_dir as a shared object; a warning is a CalledProcessError."""
    lib = out_dir / f"libpsr_ecu_{cc}_{real}.so"
    cmd = [cc, *CFLAGS, *extra, "-fPIC", "-shared", f"-DPSR_ECU_REAL={real}", f"-I{INCLUDE}",
           *map(str, SOURCES), "-lm", "-o", str(lib)]
    run_tool(cmd)
    return lib


def run_tool(cmd: list[str]) -> str:
    """Run a compiler or checker; its whole output in the failure if it says anything."""
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0 or proc.stderr.strip():
        raise AssertionError(f"{' '.join(cmd)}\nexit {proc.returncode}\n{proc.stdout}{proc.stderr}")
    return proc.stdout


# -- ctypes mirror of psr_ecu.h ---------------------------------------------------------
class Gains(ctypes.Structure):
    _fields_ = [("law", ctypes.c_int)] + [(name, ctypes.c_double) for name in GAIN_FIELDS]


class Params(ctypes.Structure):
    _fields_ = [("gains", Gains), ("dt", ctypes.c_double), ("max_abs_accel", ctypes.c_double),
                ("stale_ticks", ctypes.c_int64), ("failsafe_period", ctypes.c_double),
                ("judged", ctypes.c_int)]


class Error(ctypes.Structure):
    _fields_ = [("status", ctypes.c_int), ("reason", ctypes.c_int), ("value", ctypes.c_double)]


REASONS = ("none", "not_finite", "outside", "not_below", "not_one_of", "in_flight", "null")


def _real_structs(real: type[ctypes._SimpleCData]) -> tuple[type, type, type]:
    class Sample(ctypes.Structure):
        _fields_ = [("stamp_ns", ctypes.c_int64), ("sprung_accel", real),
                    ("suspension_travel", real), ("travel_rate", real),
                    ("actuator_force", real), ("has_actuator", ctypes.c_int)]

    class CCommand(ctypes.Structure):
        _fields_ = [("zero", ctypes.c_int), ("zero_stamp_ns", ctypes.c_int64),
                    ("action", ctypes.c_int), ("answer", ctypes.c_int),
                    ("stamp_ns", ctypes.c_int64), ("u", real), ("verdict", ctypes.c_int),
                    ("resumed", ctypes.c_int), ("saturated", ctypes.c_int)]

    class LawStatus(ctypes.Structure):
        _fields_ = [("output", real), ("saturated", ctypes.c_int), ("limited", ctypes.c_int),
                    ("accel_integral", real), ("travel_integral", real),
                    ("body_velocity", real), ("force_integral", real), ("accel_bias", real),
                    ("has_bias", ctypes.c_int), ("has_last_error", ctypes.c_int),
                    ("last_error", real)]

    return Sample, CCommand, LawStatus


class Counters(ctypes.Structure):
    _fields_ = [("answered", ctypes.c_uint64), ("held", ctypes.c_uint64),
                ("saturated", ctypes.c_uint64), ("zero_commands", ctypes.c_uint64),
                ("verdicts", ctypes.c_uint64 * len(VERDICTS)),
                ("gate_stale_events", ctypes.c_uint64), ("trips", ctypes.c_uint64),
                ("repeats", ctypes.c_uint64), ("ignored", ctypes.c_uint64),
                ("actuator_rejected", ctypes.c_uint64)]


class Library:
    """One compiled build of the library, with its prototypes declared."""

    def __init__(self, path: Path, real: str) -> None:
        self.path = path
        self.real = real
        self.ctype = ctypes.c_double if real == "double" else ctypes.c_float
        self.Sample, self.Command, self.LawStatus = _real_structs(self.ctype)
        lib = self.dll = ctypes.CDLL(str(path))
        P = ctypes.POINTER
        for name, res, args in (
                ("psr_ecu_state_size", ctypes.c_size_t, []),
                ("psr_ecu_params_default", None, [P(Params)]),
                ("psr_ecu_gains_default", None, [P(Gains)]),
                ("psr_ecu_check_gains", ctypes.c_int, [P(Gains), P(Error)]),
                ("psr_ecu_check_params", ctypes.c_int, [P(Params), P(Error)]),
                ("psr_ecu_init", ctypes.c_int, [ctypes.c_void_p, P(Params), P(Error)]),
                ("psr_ecu_set_gains", ctypes.c_int, [ctypes.c_void_p, P(Gains), P(Error)]),
                ("psr_ecu_step", None, [ctypes.c_void_p, P(self.Sample), ctypes.c_int64,
                                        P(self.Command)]),
                ("psr_ecu_judge", None, [ctypes.c_void_p, P(self.Sample), ctypes.c_int64,
                                         P(self.Command)]),
                ("psr_ecu_poll", None, [ctypes.c_void_p, ctypes.c_int64, P(self.Command)]),
                ("psr_ecu_next_deadline_ns", ctypes.c_int,
                 [ctypes.c_void_p, P(ctypes.c_int64)]),
                ("psr_ecu_shutdown", ctypes.c_int64, [ctypes.c_void_p, ctypes.c_int64]),
                ("psr_ecu_input_age_ns", ctypes.c_int,
                 [ctypes.c_void_p, ctypes.c_int64, P(ctypes.c_int64)]),
                ("psr_ecu_last_stamp_ns", ctypes.c_int, [ctypes.c_void_p, P(ctypes.c_int64)]),
                ("psr_ecu_failsafe", ctypes.c_int, [ctypes.c_void_p]),
                ("psr_ecu_get_counters", None, [ctypes.c_void_p, P(Counters)]),
                ("psr_ecu_get_law_status", None, [ctypes.c_void_p, P(self.LawStatus)]),
                ("psr_ecu_get_gains", None, [ctypes.c_void_p, P(Gains)]),
                ("psr_ecu_law_update", self.ctype, [ctypes.c_void_p] + [self.ctype] * 4),
                ("psr_ecu_law_reset", None, [ctypes.c_void_p]),
                ("psr_ecu_status_param", ctypes.c_char_p, [ctypes.c_int]),
                ("psr_ecu_status_range", ctypes.c_char_p, [ctypes.c_int]),
                ("psr_ecu_law_name", ctypes.c_char_p, [ctypes.c_int]),
                ("psr_ecu_law_parse", ctypes.c_int, [ctypes.c_char_p, P(ctypes.c_int)]),
                ("psr_ecu_law_needs_actuator_state", ctypes.c_int, [ctypes.c_int]),
                ("psr_ecu_verdict_name", ctypes.c_char_p, [ctypes.c_int])):
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = res, args

    def __repr__(self) -> str:
        return f"Library({self.path.name})"

    def gains(self, params: ControllerParams) -> Gains:
        g = Gains()
        g.law = CONTROL_LAWS.index(params.law)
        for name in GAIN_FIELDS:
            setattr(g, name, getattr(params, name))
        return g

    def message(self, err: Error, g: Gains | None = None) -> str:
        """The one-line refusal, worded as the Python core's ParameterError."""
        name = self.dll.psr_ecu_status_param(err.status).decode()
        why = REASONS[err.reason]
        if why == "not_finite":
            return f"{name}: {err.value!r} is not a finite number"
        if why == "outside":
            return f"{name}: {err.value!r} is outside {self.dll.psr_ecu_status_range(err.status).decode()}"
        if why == "not_below":
            assert g is not None
            return f"{name}: {g.u_min!r} must be below u_max {g.u_max!r}"
        if why == "in_flight":
            return f"{name}: {CONTROL_LAWS[int(err.value)]!r} cannot change in flight"
        return f"{name}: {why}"


@dataclass(frozen=True)
class Setup:
    """What both controllers are built from: pi_controller's parameters."""

    controller: ControllerParams
    dt: float = 1e-3
    max_abs_accel: float = 500.0
    stale_ticks: int = 10
    failsafe_period: float = 0.1
    judged: bool = True

    @property
    def dt_ns(self) -> int:
        return int(round(self.dt * 1e9))


class Command(NamedTuple):
    """What one step or poll asks the node to publish (psr_ecu_command), and why."""

    zero: bool
    zero_stamp_ns: int
    action: Action
    answer: bool
    stamp_ns: int
    u: float
    verdict: Verdict | None
    resumed: bool
    saturated: bool


Reading = tuple[int, float, tuple[float, float, float] | None]  # stamp, accel, actuator


class EcuController:
    """The C library's state and calls, in Python types."""

    def __init__(self, lib: Library, setup: Setup) -> None:
        self.lib, self.dll = lib, lib.dll
        self.state = ctypes.create_string_buffer(self.dll.psr_ecu_state_size())
        p = Params()
        p.gains = lib.gains(setup.controller)
        p.dt, p.max_abs_accel = setup.dt, setup.max_abs_accel
        p.stale_ticks, p.failsafe_period, p.judged = setup.stale_ticks, setup.failsafe_period, \
            int(setup.judged)
        err = Error()
        status = self.dll.psr_ecu_init(self.state, ctypes.byref(p), ctypes.byref(err))
        if status:
            raise ValueError(lib.message(err, p.gains))
        self._sample = lib.Sample()
        self._cmd = lib.Command()

    def _command(self) -> Command:
        c = self._cmd
        return Command(bool(c.zero), c.zero_stamp_ns if c.zero else 0, ACTIONS[c.action],
                       bool(c.answer), c.stamp_ns if c.answer else 0, c.u,
                       VERDICTS[c.verdict] if c.verdict < len(VERDICTS) else None,
                       bool(c.resumed), bool(c.saturated))

    def _fill(self, stamp_ns: int, accel: float,
              actuator: tuple[float, float, float] | None) -> Any:
        s = self._sample
        s.stamp_ns, s.sprung_accel = stamp_ns, accel
        if actuator is None:
            s.has_actuator = 0
            s.suspension_travel = s.travel_rate = s.actuator_force = 0.0
        else:
            s.has_actuator = 1
            s.suspension_travel, s.travel_rate, s.actuator_force = actuator
        return ctypes.byref(s)

    def step(self, stamp_ns: int, accel: float, actuator: tuple[float, float, float] | None,
             now_ns: int) -> Command:
        self.dll.psr_ecu_step(self.state, self._fill(stamp_ns, accel, actuator), now_ns,
                              ctypes.byref(self._cmd))
        return self._command()

    def judge(self, stamp_ns: int, accel: float, actuator: tuple[float, float, float] | None,
              now_ns: int) -> Command:
        """psr_ecu_judge: the gate and the watchdog, the law not run (not engaged)."""
        self.dll.psr_ecu_judge(self.state, self._fill(stamp_ns, accel, actuator), now_ns,
                               ctypes.byref(self._cmd))
        return self._command()

    def reset_law(self) -> None:
        """What activate and deactivate do to the law (psr_ecu_law_reset)."""
        self.dll.psr_ecu_law_reset(self.state)

    def poll(self, now_ns: int) -> Command:
        self.dll.psr_ecu_poll(self.state, now_ns, ctypes.byref(self._cmd))
        return self._command()

    def shutdown(self, now_ns: int) -> int:
        return self.dll.psr_ecu_shutdown(self.state, now_ns)

    def next_deadline_ns(self) -> int | None:
        out = ctypes.c_int64()
        return out.value if self.dll.psr_ecu_next_deadline_ns(self.state, ctypes.byref(out)) \
            else None

    def input_age_ns(self, now_ns: int) -> int | None:
        out = ctypes.c_int64()
        return out.value if self.dll.psr_ecu_input_age_ns(self.state, now_ns, ctypes.byref(out)) \
            else None

    def set_gains(self, **changes: Any) -> str | None:
        """None, or the refusal's message (the gains then stay as they were)."""
        g = Gains()
        self.dll.psr_ecu_get_gains(self.state, ctypes.byref(g))
        for name, value in changes.items():
            setattr(g, name, CONTROL_LAWS.index(value) if name == "law" else value)
        err = Error()
        if self.dll.psr_ecu_set_gains(self.state, ctypes.byref(g), ctypes.byref(err)):
            return self.lib.message(err, g)
        return None

    def last_stamp_ns(self) -> int | None:
        out = ctypes.c_int64()
        return out.value if self.dll.psr_ecu_last_stamp_ns(self.state, ctypes.byref(out)) \
            else None

    @property
    def failsafe(self) -> bool:
        return bool(self.dll.psr_ecu_failsafe(self.state))

    def counters(self) -> dict[str, Any]:
        c = Counters()
        self.dll.psr_ecu_get_counters(self.state, ctypes.byref(c))
        out = {name: getattr(c, name) for name, _ in Counters._fields_ if name != "verdicts"}
        out["verdicts"] = tuple(c.verdicts)
        return out

    def law_status(self) -> dict[str, Any]:
        s = self.lib.LawStatus()
        self.dll.psr_ecu_get_law_status(self.state, ctypes.byref(s))
        return {name: getattr(s, name) for name, _ in s._fields_}


class PyController:
    """The Python core the C is held to: pi_controller's own per-sample class.

    loop.controller_step.ControllerStep built from a Setup as pi_controller's
    configure builds it, its Outcome turned into a Command; nothing of the
    node's logic is repeated here. The staleness clock is the caller's now_ns.
    """

    def __init__(self, setup: Setup) -> None:
        self.dt_ns = setup.dt_ns
        self.core = ControllerStep(
            make_law(setup.controller, setup.dt), self.dt_ns,
            max_abs_accel=setup.max_abs_accel, stale_ns=setup.stale_ticks * self.dt_ns,
            repeat_ns=max(int(setup.failsafe_period * 1e9), 1), judged=setup.judged)
        self.law, self.pairing = self.core.law, self.core.pairing
        self.gate, self.watchdog, self.counts = self.core.gate, self.core.watchdog, \
            self.core.counts

    def step(self, t: int, a: float, actuator: tuple[float, float, float] | None,
             now: int) -> Command:
        """pi_controller's _answer while active (the node pairs actuator_state only for a
        law that reads it)."""
        return self._command(self.core.offer(t, a, actuator if self.pairing else None, now))

    def judge(self, t: int, a: float, actuator: tuple[float, float, float] | None,
              now: int) -> Command:
        """_answer while inactive: judged and fed, the law not run."""
        return self._command(self.core.offer(t, a, actuator if self.pairing else None, now,
                                             drives=False))

    def reset_law(self) -> None:
        """on_activate, on_deactivate: the law from a reset state."""
        self.law.reset()

    def poll(self, now: int) -> Command:
        """_watch, on a wake-up without a sample."""
        return self._command(self.core.poll(now))

    @staticmethod
    def _command(out: Outcome) -> Command:
        return Command(out.zero, out.zero_stamp_ns if out.zero else 0,
                       out.action if out.zero else Action.NONE, out.answer,
                       out.stamp_ns if out.answer else 0, out.u if out.answer else 0.0,
                       out.verdict, out.resumed, out.saturated)

    def shutdown(self, now: int) -> int:
        """on_shutdown: the final 0 V's stamp."""
        return self.core.shutdown(now)

    def set_gains(self, **changes: Any) -> str | None:
        """_on_set_parameters: None, or the refusal's message."""
        try:
            self.law.set_gains(**changes)
        except ValueError as exc:
            return str(exc)
        return None

    @property
    def failsafe(self) -> bool:
        return self.core.failsafe

    def next_deadline_ns(self) -> int | None:
        return self.core.next_deadline_ns()

    def last_stamp_ns(self) -> int | None:
        """_failsafe_zero's log line: the watchdog's last fed stamp."""
        return self.core.last_stamp_ns()

    def input_age_ns(self, now: int) -> int | None:
        """_status's input_age."""
        return self.core.input_age_ns(now)

    def counters(self) -> dict[str, Any]:
        """What psr_ecu_counters holds, from the Python objects."""
        g, wd, n = self.gate, self.watchdog, self.counts
        return {"answered": n.answered, "held": n.held, "saturated": n.saturated,
                "zero_commands": n.failsafe_zeros,
                "verdicts": tuple(g.counts[v] for v in VERDICTS),
                "gate_stale_events": g.stale_events,
                "trips": 0 if wd is None else wd.trips,
                "repeats": 0 if wd is None else wd.repeats,
                "ignored": 0 if wd is None else wd.ignored,
                "actuator_rejected": n.actuator_rejected}

    def law_status(self) -> dict[str, Any]:
        """psr_ecu_law_status from the Python law's attributes (each law keeps its own)."""
        law = self.law
        out = {"output": law.output, "saturated": int(law.saturated),
               "limited": int(law.limited)}
        pid = getattr(law, "pid", None)
        if pid is not None:  # pi: the PIDController
            out.update(accel_integral=pid.integral,
                       has_last_error=int(pid._last_error is not None),
                       last_error=pid._last_error or 0.0)
        if hasattr(law, "accel_integral"):  # pi_ride_height
            out.update(accel_integral=law.accel_integral, travel_integral=law.travel_integral,
                       has_last_error=int(law._last_error is not None),
                       last_error=law._last_error or 0.0)
        if hasattr(law, "body_velocity"):  # skyhook
            out.update(travel_integral=law.travel_integral, body_velocity=law.body_velocity,
                       force_integral=law.force_integral, accel_bias=law.accel_bias or 0.0,
                       has_bias=int(law.accel_bias is not None))
        return out
