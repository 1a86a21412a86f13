"""Back to back: the portable C controller (ecu/) against the Python core, sample by sample.

The library is built here by gcc and by clang, in double and in float, with
warnings as errors, and loaded with ctypes (test/ecu_lib.py). Double must
equal the Python core to the last bit: every command, every counter, the
closed loop's every sample (`==`, never approx). Float is measured: the
largest command difference and the paper metrics' relative difference from
double are printed (the table at the end of the run) and bounded by 0.5 %.
"""

from __future__ import annotations

import copy
import ctypes
import math
import shutil
import subprocess
from collections.abc import Callable, Iterator
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ecu_lib import (
    CPPCHECK,
    CFLAGS,
    INCLUDE,
    PER_TICK,
    SOURCES,
    GAIN_FIELDS,
    Command,
    EcuController,
    Error,
    Gains,
    Library,
    Params,
    PyController,
    Setup,
    build,
    run_tool,
)
from pneumatic_suspension_ros.loop.managed import ValveStates
from pneumatic_suspension_ros.loop.watchdog import Action
from pneumatic_suspension_ros.model import designs, simulate
from pneumatic_suspension_ros.model.config_io import load_suite_config
from pneumatic_suspension_ros.model.laws import SensorReading
from pneumatic_suspension_ros.model.paper import CASES, PAPER_METRICS, paper_suite_config
from pneumatic_suspension_ros.model.params import (
    ControllerParams,
    ParameterError,
    RunParams,
    SuiteConfig,
    param_fields,
)
from pneumatic_suspension_ros.model.safety import Verdict

REPO = Path(__file__).resolve().parent.parent
COMPILERS = ("gcc", "clang")
REALS = ("double", "float")
#: the float build's bound on the paper metrics' relative difference from double
FLOAT_METRIC_BOUND = 5e-3
MS = 1_000_000


def _need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"{tool} not found: the ECU library must build with it "
                    f"(apt-get install {tool})")
    return path


@pytest.fixture(scope="session")
def libs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], Library]:
    """Every build: (compiler, number type) -> the loaded library."""
    out = tmp_path_factory.mktemp("ecu")
    built = {}
    for cc in COMPILERS:
        _need(cc)
        for real in REALS:
            built[cc, real] = Library(build(out, cc, real), real)
    return built


FloatReport = dict[tuple[str, str], dict[str, float]]


@pytest.fixture(scope="session")
def float_report(request: pytest.FixtureRequest) -> Iterator[FloatReport]:
    """(design, case) -> the float build's differences from double, printed at the end:
    open = largest |u| difference on the double loop's samples, closed = largest |u|
    difference with float driving the plant, metrics = the paper metrics' largest
    relative difference (closed loop)."""
    rows: FloatReport = {}
    yield rows
    if not rows:
        return
    plugins = request.config.pluginmanager
    tr, capman = plugins.getplugin("terminalreporter"), plugins.getplugin("capturemanager")
    write = tr.write_line if tr is not None else print
    with capman.global_and_fixture_disabled() if capman is not None else nullcontext():
        _write_float_report(write, rows)


def _write_float_report(write: Callable[[str], None], rows: FloatReport) -> None:
    cols = ("open", "closed", "metrics")
    write("")
    write("float build (-DPSR_ECU_REAL=float, gcc = clang) against double:")
    write(f"{'design, case':52s} {'open |du| V':>12s} {'closed |du| V':>14s} {'metrics rel':>12s}")
    for (design, case), row in rows.items():
        write(f"{design + ', ' + case:52s}"
              + "".join(f" {row[c]:{w}.3e}" if c in row else f" {'-':>{w}s}"
                        for c, w in zip(cols, (12, 14, 12))))
    for c in cols:
        values = [row[c] for row in rows.values() if c in row]
        if values:
            write(f"largest {c}: {max(values):.3e}")


# -- the build itself ----------------------------------------------------------------------
@pytest.mark.parametrize("cc", COMPILERS)
@pytest.mark.parametrize("real", REALS)
def test_builds_without_a_warning(cc: str, real: str, tmp_path: Path) -> None:
    """Every file by itself, -Werror plus shadowing and conversion warnings; float's
    per-tick files also with -Wdouble-promotion (no double arithmetic on a float FPU)."""
    _need(cc)
    for src in SOURCES:
        extra = ["-Wshadow", "-Wstrict-prototypes", "-Wmissing-prototypes", "-Wconversion"]
        if real == "float" and src.name in PER_TICK:
            extra.append("-Wdouble-promotion")
        run_tool([cc, *CFLAGS, *extra, f"-DPSR_ECU_REAL={real}", f"-I{INCLUDE}", "-c",
                  str(src), "-o", str(tmp_path / (src.stem + ".o"))])


@pytest.mark.parametrize("real", REALS)
def test_cppcheck_is_clean(real: str) -> None:
    _need("cppcheck")
    run_tool([*CPPCHECK, f"-DPSR_ECU_REAL={real}", f"-I{INCLUDE}",
              str(INCLUDE.parent / "src")])


@pytest.mark.parametrize("cc", COMPILERS)
def test_per_tick_code_calls_nothing_outside_the_library(cc: str, tmp_path: Path) -> None:
    """step, poll and the laws: no libm, no libc (only init and set_gains may call exp)."""
    _need(cc)
    for src in SOURCES:
        if src.name not in PER_TICK:
            continue
        obj = tmp_path / (src.stem + ".o")
        run_tool([cc, *CFLAGS, f"-I{INCLUDE}", "-c", str(src), "-o", str(obj)])
        undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True,
                                   check=True).stdout.split()
        foreign = [s for s in undefined if s != "U" and not s.startswith("psr_ecu_")]
        assert not foreign, f"{src.name} calls {foreign}"


def test_header_builds_as_cxx_and_with_a_custom_real(tmp_path: Path) -> None:
    """A C++ node or an ECU project may include the header and link the C objects
    (extern "C"), here with psr_real float."""
    _need("g++")
    objs = []
    for src in SOURCES:
        objs.append(str(tmp_path / (src.stem + ".o")))
        run_tool(["gcc", *CFLAGS, "-DPSR_ECU_REAL=float", f"-I{INCLUDE}", "-c", str(src),
                  "-o", objs[-1]])
    use = tmp_path / "use.cpp"
    use.write_text('#include "psr_ecu.h"\n'
                   "int main() {\n"
                   "    psr_ecu_params p; psr_ecu_state st; psr_ecu_command cmd;\n"
                   "    psr_ecu_sample s = {1000000, 0.5f, 0.0f, 0.0f, 0.0f, 0};\n"
                   "    psr_ecu_params_default(&p);\n"
                   "    p.gains.kp = 1.0;\n"
                   "    if (psr_ecu_init(&st, &p, 0) != PSR_ECU_OK) return 2;\n"
                   "    psr_ecu_step(&st, &s, 1000000, &cmd);\n"
                   "    return sizeof cmd.u == sizeof(float) && cmd.answer && cmd.u == -0.5f"
                   " + -0.5f * 0.001f ? 0 : 1;\n"
                   "}\n")
    run_tool(["g++", "-Wall", "-Wextra", "-Werror", "-DPSR_ECU_REAL=float", f"-I{INCLUDE}",
              str(use), *objs, "-lm", "-o", str(tmp_path / "use")])
    assert subprocess.run([str(tmp_path / "use")], check=False).returncode == 0


# -- parameters: the same ranges, the same one-line refusals ------------------------------------
def _bad_values(lo: float, hi: float, lo_open: bool) -> list[float]:
    values = [math.nan]
    if math.isfinite(lo):
        values += [lo if lo_open else lo - abs(lo) * 1e-9 - 1e-12, -math.inf]
    if math.isfinite(hi):
        values += [hi + abs(hi) * 1e-9 + 1e-12, math.inf]
    return values


def _python_refusal(build_it: Callable[[], Any]) -> str | None:
    try:
        build_it()
    except ParameterError as exc:
        return str(exc)
    return None


def test_gain_ranges_and_refusals_equal_the_python_core(libs: dict) -> None:
    lib = libs["gcc", "double"]
    for status, (name, default, spec) in enumerate(
            (f for f in param_fields(ControllerParams) if f[0] != "law"), start=2):
        assert lib.dll.psr_ecu_status_param(status).decode() == f"controller.{name}"
        assert lib.dll.psr_ecu_status_range(status).decode() == spec.range_text()
        for value in _bad_values(spec.lo, spec.hi, spec.lo_open):
            expected = _python_refusal(lambda: ControllerParams(**{name: value}))
            g = lib.gains(ControllerParams())
            setattr(g, name, value)
            err = Error()
            got = lib.dll.psr_ecu_check_gains(g, err)
            assert (got != 0) == (expected is not None), (name, value)
            if expected is not None:
                assert got == status and lib.message(err, g) == expected
        # the boundaries themselves are allowed where the range is closed
        for value in (spec.lo, spec.hi):
            if math.isfinite(value) and not (value == spec.lo and spec.lo_open):
                g = lib.gains(ControllerParams())
                setattr(g, name, value)
                ok = _python_refusal(lambda: ControllerParams(**{name: value})) is None
                assert (lib.dll.psr_ecu_check_gains(g, None) == 0) == ok, (name, value)
    g, err = lib.gains(ControllerParams()), Error()
    g.u_min, g.u_max = 0.0, 0.0
    assert lib.dll.psr_ecu_check_gains(g, err) != 0
    assert lib.message(err, g) == _python_refusal(lambda: ControllerParams(u_min=0.0, u_max=0.0))
    g.law = 7
    assert lib.dll.psr_ecu_status_param(lib.dll.psr_ecu_check_gains(g, err)) == b"controller.law"


def test_guard_parameters_have_pi_controllers_ranges(libs: dict) -> None:
    from pneumatic_suspension_ros.nodes.pi_controller import PiControllerNode
    lib = libs["clang", "double"]
    node = {p.name: p.spec for p in PiControllerNode.NODE_PARAMS}
    dt_spec = next(s for n, _, s in param_fields(RunParams) if n == "dt")
    for field, spec in (("dt", dt_spec), ("max_abs_accel", node["max_abs_accel"]),
                        ("stale_ticks", node["stale_ticks"]),
                        ("failsafe_period", node["failsafe_period"])):
        for value in (spec.lo, spec.hi, *_bad_values(spec.lo, spec.hi, spec.lo_open)):
            if field == "stale_ticks":
                if not math.isfinite(value):
                    continue
                value = int(math.floor(value)) if value < spec.lo else int(math.ceil(value))
            p, err = Params(), Error()
            lib.dll.psr_ecu_params_default(p)
            setattr(p, field, value)
            try:
                spec.check(field, "", value)
                expected_ok = True
            except ParameterError:
                expected_ok = False
            status = lib.dll.psr_ecu_check_params(p, err)
            assert (status == 0) == expected_ok, (field, value)
            if status:
                assert lib.dll.psr_ecu_status_param(status).decode() == field
                assert lib.dll.psr_ecu_status_range(status).decode() == spec.range_text()


def test_defaults_equal_the_python_defaults(libs: dict) -> None:
    lib = libs["gcc", "float"]
    g = Gains()
    lib.dll.psr_ecu_gains_default(g)
    assert g.law == 0
    assert {n: getattr(g, n) for n in GAIN_FIELDS} == \
        {n: getattr(ControllerParams(), n) for n in GAIN_FIELDS}
    for name in ("pi", "pi_ride_height", "skyhook"):
        law = ctypes.c_int()
        assert lib.dll.psr_ecu_law_parse(name.encode(), law) == 0
        assert lib.dll.psr_ecu_law_name(law.value).decode() == name
    assert lib.dll.psr_ecu_law_parse(b"pid", ctypes.c_int()) != 0


# -- scripted faults: the gate, the watchdog and the laws, event by event --------------------------
#: gains per law, with limits the scripts reach (anti-windup acts)
SCRIPT_GAINS = {
    "pi": ControllerParams(law="pi", kp=0.7, Ti=0.15, Td=0.002, u_min=-1.5, u_max=2.0),
    "pi_ride_height": ControllerParams(law="pi_ride_height", kp=0.5, Ti=0.2, height_gain=20.0,
                                       height_Ti=3.0, u_min=-1.0, u_max=1.2),
    "skyhook": designs.COMFORT_D0.replace(u_min=-0.8, u_max=0.6),
    "skyhook_p": designs.RIG_D1.replace(u_min=-0.5, u_max=0.5),
}


class _Planned(list):
    """The script's events, each applied to a Python controller as it is written, so that
    a sample can be aimed at the law's state at that point (_edge)."""

    def __init__(self, setup: Setup) -> None:
        super().__init__()
        self.py = PyController(setup)
        self.edges = 0

    def append(self, event: tuple) -> None:
        super().append(event)
        _apply(self.py, event)


def _edge_directions(p: ControllerParams) -> tuple[tuple[float, ...], ...]:
    """The input directions along which each of the law's integrators is aimed at."""
    accel, travel, force = (1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    if p.law == "pi":
        return (accel,)
    if p.law == "pi_ride_height":
        return (accel, travel)
    return (travel, force) if math.isfinite(p.force_Ti) else (travel,)  # force: W_F


def _edge(law: Any, direction: tuple[float, ...]) -> tuple[float, ...] | None:
    """An input along `direction` whose unlimited output lands just past a limit, so that
    the held integrator's correction alone decides the answer (anti-windup observable)."""
    def run(values: tuple[float, ...], **gains: float) -> float:
        probe = copy.deepcopy(law)
        if gains:
            probe.set_gains(**gains)
        return probe.update(SensorReading(*values))

    def along(lam: float) -> tuple[float, ...]:
        return tuple(lam * d for d in direction)

    u0 = run(along(0.0), u_min=-math.inf, u_max=math.inf)
    u1 = run(along(1.0), u_min=-math.inf, u_max=math.inf)
    p = law.params
    for limit in (p.u_max, p.u_min):
        target = limit + math.copysign(1e-9 * max(1.0, abs(limit)), limit)
        values = along((target - u0) / (u1 - u0))
        if abs(values[0]) < 400.0 and run(values) != run(values, anti_windup=0.0):
            return values
    return None


def _script(setup: Setup, seed: int, aim: bool = True) -> _Planned:
    """Samples with every fault the gate and the watchdog know, gaps, and gain changes.

    Events: ('s', stamp, accel, actuator or None, now), ('p', now), ('g', changes),
    ('x', now): shutdown. Lockstep-like: now is the stamp plus a jitter; the
    timeouts are hit exactly, one ns early and one ns late; with `aim` each
    integrator's hold is met where its correction alone decides the answer.
    """
    law = setup.controller
    stale = setup.stale_ticks * setup.dt_ns
    period = max(int(setup.failsafe_period * 1e9), 1)
    rng = np.random.default_rng(seed)
    ev = _Planned(setup)
    t = 0

    def noise(n: int, scale: float = 1.0) -> None:
        nonlocal t
        for _ in range(n):
            t += MS
            a, s, r, f = rng.normal(size=4) * np.array([4.0, 0.02, 0.3, 600.0]) * scale
            ev.append(("s", t, float(a), (float(s), float(r), float(f)),
                       t + int(rng.integers(0, 200_000))))
            if rng.random() < 0.3:
                ev.append(("p", t + 500_000))

    def exact(a: float, actuator: tuple[float, float, float] | None = (0.0, 0.0, 0.0),
              late: int = 0) -> None:
        nonlocal t
        t += MS
        ev.append(("s", t, a, actuator, t + late))

    noise(60)
    for bad in (math.nan, math.inf, -math.inf, 600.0, -500.5):
        exact(bad, (0.01, 0.0, 0.0))
        noise(3)
    exact(500.0)                                                # the bound itself is possible
    ev.append(("s", t, 1.0, (0.0, 0.0, 0.0), t + 10))          # duplicate stamp
    ev.append(("s", t - 3 * MS, 1.0, (0.0, 0.0, 0.0), t + 20))  # older stamp
    noise(5)
    for actuator in (None, (math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf)):
        exact(0.5, actuator)                                    # no / a bad actuator_state
    noise(40, 8.0)                                              # saturates: anti-windup
    # each input alone drives the output out both ways (the other inputs at 0)
    for a, actuator in ((-50.0, (0.0, 0.0, 0.0)), (0.0, (0.5, 0.0, 0.0)), (50.0, (0.0, 0.0, 0.0)),
                        (0.0, (-0.5, 0.0, 0.0)), (0.0, (0.0, 0.0, -2000.0)),
                        (0.0, (0.0, 0.0, 2000.0))):
        exact(a, actuator)
        noise(2)
    # each integrator's hold aimed at, where its correction alone decides the answer
    for direction in _edge_directions(law) if aim else ():
        noise(3)
        values = _edge(ev.py.law, direction)
        if values is not None:
            ev.edges += 1
            exact(values[0], values[1:])
    # exactly at the timeout the stream is still fresh: an older stamp is out of order
    exact(0.2)
    ev.append(("s", t - MS // 2, 0.2, (0.0, 0.0, 0.0), t + stale))
    ev.append(("p", t + stale))
    noise(5)
    ev.append(("g", {"kp": law.kp * 1.5 if law.kp else 0.0, "height_gain": law.height_gain * 0.5}))
    noise(30, 6.0)
    ev.append(("g", {"u_max": math.inf, "u_min": -math.inf, "Ti": math.inf}))
    noise(20, 6.0)
    ev.append(("g", {"kp": -1.0}))                              # refused: nothing changes
    ev.append(("g", {"law": "skyhook" if law.law != "skyhook" else "pi"}))  # refused
    ev.append(("g", {"force_leak": 0.05, "sky_damping": 100.0, "accel_bias_time": math.inf}))
    noise(20, 6.0)
    # a stale gap, polled: the trip 1 ns past the timeout, repeats on the period (a late
    # one moves the next), a bad sample while tripped (repeat, held 0 V)
    exact(0.1)
    trip = t + stale + 1
    for now in (t + stale // 2, t + stale, trip, trip + 1, trip + period - 1, trip + period,
                trip + period + period // 2, trip + 2 * period + 7, trip + 3 * period + 6):
        ev.append(("p", now))
    gap_end = trip + 3 * period + 7
    ev.append(("s", t + 400 * MS, math.nan, (0.0, 0.0, 0.0), gap_end))
    ev.append(("s", t - 20 * MS, 1.0, (0.001, 0.0, 0.0), gap_end + 1))  # a restarted source
    t -= 20 * MS
    noise(30)
    # a gap nobody polled for: tripped by the next feed, resumes at once
    exact(0.3, late=0)
    ev.append(("s", t + MS, 0.3, (0.0, 0.0, 0.0), t + stale + 1))
    t += MS
    noise(20)
    exact(0.3)
    ev.append(("p", t + stale + 1))                             # trip
    ev.append(("s", t + MS, math.inf, (0.0, 0.0, 0.0), t + stale + 1 + period))  # repeat, held
    t += MS
    noise(20)
    ev.append(("x", t + 3 * MS))                                # shutdown: the final 0 V
    return ev


def _apply(ctl: EcuController | PyController, e: tuple) -> list[Any]:
    """One script event; everything the controller says and holds after it.

    ('j', ...) is a sample while not engaged (judge), ('r',) activate's or
    deactivate's law reset."""
    if e[0] in "sj":
        offer = ctl.step if e[0] == "s" else ctl.judge
        out = [offer(e[1], e[2], e[3], e[4]),
               (ctl.counters(), ctl.next_deadline_ns(), ctl.input_age_ns(e[4]),
                ctl.last_stamp_ns(), ctl.failsafe)]
    elif e[0] == "r":
        out = [ctl.reset_law()]
    elif e[0] == "p":
        out = [ctl.poll(e[1]), (ctl.next_deadline_ns(), ctl.failsafe)]
    elif e[0] == "g":
        out = [ctl.set_gains(**e[1])]
    else:
        out = [ctl.shutdown(e[1]), (ctl.counters(), ctl.failsafe)]
    return out + [ctl.law_status()]


def _run_script(ctl: EcuController | PyController, events: list[tuple]) -> list[Any]:
    return [x for e in events for x in _apply(ctl, e)]


def _comparable(c_state: dict, py_state: dict) -> dict:
    return {k: c_state[k] for k in py_state}


def _c_double_equals(libs: dict, setup: Setup, events: list[tuple], expected: list[Any]) -> None:
    """gcc and clang double say and hold after every event what the Python twin did."""
    for cc in COMPILERS:
        got = _run_script(EcuController(libs[cc, "double"], setup), events)
        assert len(got) == len(expected)
        for i, (g, e) in enumerate(zip(got, expected)):
            if isinstance(e, dict):
                g = _comparable(g, e)
            assert g == e, f"{cc}: output {i} of the script differs"


SETUPS = {
    "judged": {},
    "not_judged": {"judged": False},
    "slow_repeat": {"stale_ticks": 3, "failsafe_period": 0.0333},
}


@pytest.mark.parametrize("setup_name", sorted(SETUPS))
@pytest.mark.parametrize("name", sorted(SCRIPT_GAINS))
def test_scripted_faults_equal_in_double(libs: dict, name: str, setup_name: str) -> None:
    setup = Setup(SCRIPT_GAINS[name], **SETUPS[setup_name])
    events = _script(setup, seed=len(name) + len(setup_name))
    assert events.edges == len(_edge_directions(setup.controller))
    expected = _run_script(PyController(setup), events)
    kinds = {type(x).__name__ for x in expected}
    assert {"Command", "tuple", "dict"} <= kinds
    py_commands = [x for x in expected if isinstance(x, Command)]
    verdicts = {c.verdict for c in py_commands}
    assert set(Verdict) - {Verdict.JUMP} <= verdicts  # the script reaches every verdict
    if setup.judged:
        assert {c.action for c in py_commands} == set(Action)
        assert any(c.resumed for c in py_commands[1:])
    assert any(c.saturated for c in py_commands)
    _c_double_equals(libs, setup, events, expected)


@pytest.mark.parametrize("name", sorted(SCRIPT_GAINS))
def test_scripted_faults_in_float_decide_the_same(libs: dict, name: str) -> None:
    """Float: every verdict, 0 V, stamp and counter as double; the voltages within 1e-4 V."""
    setup = Setup(SCRIPT_GAINS[name])
    events = _script(setup, seed=11, aim=False)  # aimed holds are decided by rounding
    expected = [x for x in _run_script(PyController(setup), events) if isinstance(x, Command)]
    worst = 0.0
    for cc in COMPILERS:
        got = [x for x in _run_script(EcuController(libs[cc, "float"], setup), events)
               if isinstance(x, Command)]
        assert [g._replace(u=0.0, saturated=False) for g in got] == \
            [e._replace(u=0.0, saturated=False) for e in expected]
        worst = max(worst, max(abs(g.u - e.u) for g, e in zip(got, expected)))
    assert worst < 1e-4, f"float answers differ by up to {worst:.3g} V"
    print(f"{name}: float scripted answers within {worst:.3e} V of double")


def _engaged_and_not(events: list[tuple], every: int = 97) -> list[tuple]:
    """The script as a managed node lives it: inactive from the start (configure), then
    active and inactive in turn every `every` samples; an inactive sample is judged only
    ('j') and each transition resets the law ('r'), as activate and deactivate do."""
    out: list[tuple] = []
    active, n = False, 0
    for e in events:
        if e[0] == "s":
            n += 1
            if n % every == 0:
                active = not active
                out.append(("r",))
            e = ("s" if active else "j", *e[1:])
        out.append(e)
    return out


@pytest.mark.parametrize("setup_name", sorted(SETUPS))
@pytest.mark.parametrize("name", sorted(SCRIPT_GAINS))
def test_inactive_then_active_equals_in_double(libs: dict, name: str, setup_name: str) -> None:
    """psr_ecu_judge against pi_controller's inactive answer (ControllerStep.offer with
    drives=False) over the fault script cut into inactive and active stretches: every
    command, counter and law state equal, and no inactive sample reaches the law (an
    activate starts from a law that saw none: the skyhook's bias estimate included)."""
    setup = Setup(SCRIPT_GAINS[name], **SETUPS[setup_name])
    events = _engaged_and_not(list(_script(setup, seed=3, aim=False)))
    assert {e[0] for e in events} >= {"s", "j", "r"}
    py = PyController(setup)
    fresh = py.law_status()
    expected, judged = [], []
    for e in events:
        out = _apply(py, e)
        expected += out
        if e[0] == "j":
            judged.append(out[0])
            if len(judged) < 97:  # the first inactive stretch: faults, trips, never the law
                assert out[-1] == fresh, f"event {e}"
    assert len(judged) > 150 and not any(c.saturated for c in judged)
    if setup.judged:
        assert any(c.zero for c in judged) and any(c.resumed for c in judged)
    _c_double_equals(libs, setup, events, expected)


def test_a_refused_init_names_the_parameter(libs: dict) -> None:
    for lib in libs.values():
        with pytest.raises(ValueError, match=r"^controller.Ti: 0.0 is outside \(0, inf\] s$"):
            EcuController(lib, Setup(_unchecked(Ti=0.0)))


def _unchecked(**changes: float) -> ControllerParams:
    """ControllerParams past its own validation (to hand the C side a bad value)."""
    p = ControllerParams()
    for k, v in changes.items():
        object.__setattr__(p, k, v)
    return p


# -- the closed loop: the paper cases with every shipped design ------------------------------------
def _yaml(name: str) -> SuiteConfig:
    return load_suite_config(REPO / "config" / name)


#: label -> (gains, actuation delay d); config/*.yaml first, then model/designs.py
DESIGNS: dict[str, tuple[ControllerParams, int]] = {
    "config case*_integrated.yaml (paper PI), d=0": (_yaml("case2_random_integrated.yaml")
                                                     .controller, 0),
    "paper PI at +-10 V, d=0": (designs.PAPER_PI.replace(u_min=-10.0, u_max=10.0), 0),
    "config rig_accel_only.yaml (ROBUST_PI_D1), d=1": (_yaml("rig_accel_only.yaml").controller,
                                                       1),
    "RIDE_HEIGHT_PI_D1, d=1": (designs.RIDE_HEIGHT_PI_D1, 1),
    "config rig_default.yaml (RIG_D1 skyhook), d=1": (_yaml("rig_default.yaml").controller, 1),
    "COMFORT_D0 skyhook, d=0": (designs.COMFORT_D0, 0),
    "COMFORT_D0_10V skyhook at +-10 V, d=0": (designs.COMFORT_D0_10V.replace(u_min=-10.0,
                                                                              u_max=10.0), 0),
    "COMFORT_D0_LATE_SAFE skyhook, d=1": (designs.COMFORT_D0_LATE_SAFE, 1),
}


def _config(case: str, design: str) -> SuiteConfig:
    gains, d = DESIGNS[design]
    cfg = paper_suite_config(case, "integrated")
    return cfg.replace(run=cfg.run.replace(actuation_delay_ticks=d), controller=gains)


class _InLoop:
    """A ControlLaw for simulate.run_closed_loop whose answers come from C.

    Every reading goes to each controller; `check(answers)` judges them per
    tick; the first controller's answer drives the plant. Stamps and the
    staleness clock are k * dt (lockstep). `limited` (the run's limited_ticks)
    is the Python law's when one is in the loop.
    """

    needs_actuator_state = False

    def __init__(self, ctls: list, check: Callable[[list[Command]], None], dt_ns: int,
                 pairing: bool) -> None:
        self.ctls, self.check, self.dt_ns, self.pairing = ctls, check, dt_ns, pairing
        self.k = 0
        self.limited = False
        self.py = next((c for c in ctls if isinstance(c, PyController)), None)
        self.voltages: list[float] = []

    def update(self, reading: SensorReading) -> float:
        t = self.k * self.dt_ns
        self.k += 1
        actuator = (reading.suspension_travel, reading.travel_rate, reading.actuator_force) \
            if self.pairing else None
        answers = [c.step(t, reading.sprung_accel, actuator, t) for c in self.ctls]
        self.check(answers)
        if self.py is not None:
            self.limited = self.py.law.limited
        return answers[0].u


def _run_in_loop(monkeypatch: pytest.MonkeyPatch, cfg: SuiteConfig, loop: _InLoop
                 ) -> simulate.SimulationResult:
    with monkeypatch.context() as m:
        m.setattr(simulate, "make_law", lambda params, dt: loop)
        return simulate.run_closed_loop(cfg)


@pytest.fixture(scope="module")
def references() -> dict[tuple[str, str], simulate.SimulationResult]:
    """The pure-Python closed loop of each run, computed once."""
    return {}


def _reference(refs: dict, case: str, design: str) -> simulate.SimulationResult:
    key = (case, design)
    if key not in refs:
        refs[key] = simulate.run_closed_loop(_config(case, design))
    return refs[key]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("design", list(DESIGNS))
def test_closed_loop_equals_python_to_the_last_bit(libs: dict, references: dict,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   float_report: list, case: str,
                                                   design: str) -> None:
    """gcc double drives the plant; clang double, the Python node core and both float
    builds hear the same samples. Double: every answer and the whole run equal to the
    bit; gcc float equal to clang float."""
    cfg = _config(case, design)
    setup = Setup(cfg.controller, dt=cfg.run.dt)
    py = PyController(setup)
    ctls = [EcuController(libs["gcc", "double"], setup),
            EcuController(libs["clang", "double"], setup), py,
            EcuController(libs["gcc", "float"], setup),
            EcuController(libs["clang", "float"], setup)]
    worst_float = [0.0]

    def check(answers: list[Command]) -> None:
        gcc, clang, ref, flt, clang_flt = answers
        if not (gcc == ref and clang == ref):
            raise AssertionError(f"tick {loop.k - 1}: gcc {gcc}, clang {clang}, python {ref}")
        if flt != clang_flt:
            raise AssertionError(f"tick {loop.k - 1}: gcc float {flt}, clang float {clang_flt}")
        worst_float[0] = max(worst_float[0], abs(flt.u - ref.u))

    loop = _InLoop(ctls, check, setup.dt_ns, py.pairing)
    got = _run_in_loop(monkeypatch, cfg, loop)
    ref = _reference(references, case, design)
    assert got.metrics == ref.metrics
    assert got.limited_ticks == ref.limited_ticks
    for name, series in ref.series.items():
        assert np.array_equal(got.series[name], series), name
    state = ctls[0].law_status()
    assert {k: state[k] for k in py.law_status()} == py.law_status()
    assert ctls[0].counters() == py.counters()
    assert py.counters()["verdicts"][0] == cfg.n_steps  # every sample accepted (one resumed)
    float_report.setdefault((design, case), {})["open"] = worst_float[0]
    # the float test needs only these of the reference
    references[case, design] = simulate.SimulationResult(
        ref.config, {"valve_voltage": ref.series["valve_voltage"]}, ref.metrics,
        ref.limited_ticks)


@pytest.mark.parametrize("design", list(DESIGNS))
def test_float_closed_loop_metrics_within_half_a_percent(libs: dict, references: dict,
                                                          monkeypatch: pytest.MonkeyPatch,
                                                          float_report: list,
                                                          design: str) -> None:
    """gcc float drives the plant; the paper metrics against the double run's (clang
    float equals gcc float answer for answer: the test above)."""
    for case in CASES:
        cfg = _config(case, design)
        setup = Setup(cfg.controller, dt=cfg.run.dt)

        loop = _InLoop([EcuController(libs["gcc", "float"], setup)], lambda answers: None,
                       setup.dt_ns, PyController(setup).pairing)
        got = _run_in_loop(monkeypatch, cfg, loop)
        ref = _reference(references, case, design)
        du = float(np.max(np.abs(got.series["valve_voltage"] - ref.series["valve_voltage"])))
        rel = max(abs(got.metrics[m] / ref.metrics[m] - 1.0) for m in PAPER_METRICS)
        float_report.setdefault((design, case), {}).update(closed=du, metrics=rel)
        print(f"{design}, {case}: float max |du| {du:.3e} V, paper metrics within {rel:.3e}")
        assert rel < FLOAT_METRIC_BOUND, f"{design}, {case}: float metrics differ by {rel:.3%}"


#: gains changed while the loop runs: (tick, changes), per law; the limits narrowed so
#: that the holds act, then widened again
GAIN_CHANGES = {
    "pi": ((300, {"kp": 0.4, "u_min": -2.0, "u_max": 2.0}), (650, {"Ti": 0.05, "u_max": 8.0})),
    "pi_ride_height": ((300, {"height_gain": 30.0, "u_min": -1.0, "u_max": 1.0}),
                       (650, {"kp": 0.3, "u_min": -math.inf, "u_max": math.inf})),
    "skyhook": ((300, {"force_gain": 1e-3, "u_min": -1.0, "u_max": 1.0}),
                (650, {"sky_damping": 800.0, "force_leak": 0.1, "u_min": -5.0})),
}


@pytest.mark.parametrize("design", ["config case*_integrated.yaml (paper PI), d=0",
                                    "RIDE_HEIGHT_PI_D1, d=1",
                                    "COMFORT_D0_10V skyhook at +-10 V, d=0"])
def test_gain_changes_in_the_closed_loop_equal_in_double(libs: dict,
                                                        monkeypatch: pytest.MonkeyPatch,
                                                        design: str) -> None:
    """The step road with the gains changed twice while running (psr_ecu_set_gains vs
    law.set_gains, integrals kept): every answer equal, and the changes take effect."""
    cfg = _config("step", design)
    setup = Setup(cfg.controller, dt=cfg.run.dt)
    py = PyController(setup)
    ctls = [EcuController(libs["gcc", "double"], setup),
            EcuController(libs["clang", "double"], setup), py]
    changes = dict(GAIN_CHANGES[setup.controller.law])
    saturated = []

    def check(answers: list[Command]) -> None:
        if not all(a == answers[2] for a in answers[:2]):
            raise AssertionError(f"tick {loop.k - 1}: {answers}")
        saturated.append(answers[2].saturated)
        if loop.k in changes:
            results = [c.set_gains(**changes[loop.k]) for c in ctls]
            assert results == [None, None, None]

    loop = _InLoop(ctls, check, setup.dt_ns, py.pairing)
    got = _run_in_loop(monkeypatch, cfg, loop)
    assert any(saturated[300:650]), "the narrowed limits were never reached"
    state = ctls[0].law_status()
    assert {k: state[k] for k in py.law_status()} == py.law_status()
    unchanged = simulate.run_closed_loop(cfg)
    assert not np.array_equal(got.series["valve_voltage"], unchanged.series["valve_voltage"])


class _Recorder:
    """What pi_controller's per-sample methods touch besides the core: publisher,
    encoder, logger, diagnostics, run end. Records the published (stamp, volts)."""

    def __init__(self) -> None:
        self.sent: list[tuple[int, float]] = []

    def encode(self, sec: int, nanosec: int, u: float) -> tuple[int, float]:
        return sec * 1_000_000_000 + nanosec, u

    def publish(self, data: Any = None) -> None:
        if data is not None:
            self.sent.append(data)

    def wait_for_all_acked(self, _timeout: Any) -> bool:
        return True

    def sample(self, _now: int) -> None:
        pass

    def __getattr__(self, name: str) -> Callable[..., None]:  # logger.info/error/warning
        return lambda *args, **kwargs: None


@pytest.mark.parametrize("name", sorted(SCRIPT_GAINS))
def test_pi_controller_publishes_what_the_twin_decides(monkeypatch: pytest.MonkeyPatch,
                                                       name: str) -> None:
    """PyController is the ControllerStep that pi_controller runs; this holds the node's
    wiring around it (_answer, _watch, _failsafe_zero, _publish_zero, on_shutdown), run on
    a stand-in node (no rclpy) with the script's clock: the same (stamp, volts) published,
    0 V before the answer, and the same counts."""
    from pneumatic_suspension_ros.nodes import pi_controller as node_module
    cls = node_module.PiControllerNode
    setup = Setup(SCRIPT_GAINS[name])
    events = _script(setup, seed=5)

    class StandIn:
        _answer, _watch, _failsafe_zero = cls._answer, cls._watch, cls._failsafe_zero
        _publish_zero, _recovered, on_shutdown = cls._publish_zero, cls._recovered, \
            cls.on_shutdown
        _on_fault = cls._on_fault

    node: Any = StandIn()
    valve = ValveStates(setup.dt_ns, setup.dt_ns * 100)  # engaged, as run_suite leaves it
    valve.configure()
    valve.activate()
    core = PyController(setup).core  # the gate, watchdog and law as pi_controller builds them
    rec = _Recorder()
    node.__dict__.update(
        valve=valve, core=core, counts=core.counts, pairing=core.pairing, realtime=True,
        failsafe_sent_ms=math.nan, zero_commands=0, dt_ns=setup.dt_ns,
        stale_ns=setup.stale_ticks * setup.dt_ns, run_end=rec, encoder=rec, pub=rec,
        diagnostics=rec, _await_readers=0, unpaired={"sprung_accel": 0, "actuator_state": 0},
        pairs=type("Pairs", (), {"exact": True, "age_counts": [0] * 4})())
    clock = [0]
    node.get_logger = lambda: rec
    node._now_ns = lambda: clock[0]
    monkeypatch.setattr(node_module.time, "monotonic_ns", lambda: clock[0])
    twin = PyController(setup)
    expected: list[tuple[int, float]] = []
    for e in events:
        if e[0] == "s":
            clock[0] = e[4]
            sec, nanosec = divmod(e[1], 1_000_000_000)
            node._answer(sec, nanosec, e[1], e[2], e[3] if node.pairing else None)
            c = twin.step(*e[1:])
        elif e[0] == "p":
            clock[0] = e[1]
            node._watch()
            c = twin.poll(e[1])
        elif e[0] == "g":
            try:
                node.core.law.set_gains(**e[1])
            except ParameterError:
                pass
            twin.set_gains(**e[1])
            continue
        else:
            clock[0] = e[1]
            node.on_shutdown()
            expected.append((twin.shutdown(e[1]), 0.0))
            continue
        expected += [(c.zero_stamp_ns, 0.0)] * c.zero + [(c.stamp_ns, c.u)] * c.answer
    assert rec.sent == expected
    assert node.counts == twin.counts and node.core.failsafe == twin.failsafe
    assert node.zero_commands == twin.counts.failsafe_zeros
    assert len(expected) > 300 and twin.counts.failsafe_zeros >= 5  # trips, repeats, final 0 V
