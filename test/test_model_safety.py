"""The input guard (model.safety) and the rig signal maps (model.rig), without ROS."""

from __future__ import annotations

import ast
import math
import sys
from pathlib import Path

import pytest

from pneumatic_suspension_ros.model import ControllerParams, PIDController
from pneumatic_suspension_ros.model.health import LatencyHistogram, RateMeter
from pneumatic_suspension_ros.model.params import ParameterError
from pneumatic_suspension_ros.model.rig import STANDARD_GRAVITY, RigMapping, RigSignalMap
from pneumatic_suspension_ros.model.safety import (
    GateLimits,
    SampleGate,
    StreamState,
    Verdict,
    failsafe_stamp_ns,
)

MS = 1_000_000  # ns
PACKAGE_DIR = Path(__file__).resolve().parent.parent / "pneumatic_suspension_ros"


def test_first_sample_resumes_then_accepts() -> None:
    g = SampleGate(GateLimits.symmetric(100.0), stale_after_ns=5 * MS)
    assert g.state is StreamState.WAITING and not g.stale
    assert g.offer(1.0, 0, at_ns=0) is Verdict.RESUMED
    assert g.offer(2.0, 1 * MS, at_ns=1 * MS) is Verdict.ACCEPTED
    assert g.state is StreamState.FRESH
    assert g.last_value == 2.0 and g.last_stamp_ns == 1 * MS
    assert g.accepted == 2 and g.rejected == 0


@pytest.mark.parametrize("value, verdict", [
    (math.nan, Verdict.NON_FINITE),
    (math.inf, Verdict.NON_FINITE),
    (-math.inf, Verdict.NON_FINITE),
    (1e12, Verdict.OUT_OF_RANGE),
    (-100.0000001, Verdict.OUT_OF_RANGE),
])
def test_bad_values_are_refused_and_change_nothing(value: float, verdict: Verdict) -> None:
    g = SampleGate(GateLimits.symmetric(100.0), stale_after_ns=5 * MS)
    g.offer(3.0, 0, at_ns=0)
    got = g.offer(value, 1 * MS, at_ns=1 * MS)
    assert got is verdict and got.bad_value and not got.accepted
    # the last good value and the freshness reference did not move
    assert g.last_value == 3.0 and g.last_accept_ns == 0
    assert g.counts[verdict] == 1 and g.rejected == 1
    # but the stamp is used up: each stamp is answered at most once
    assert g.last_stamp_ns == 1 * MS
    assert g.offer(4.0, 1 * MS, at_ns=1 * MS) is Verdict.DUPLICATE
    assert g.offer(4.0, 2 * MS, at_ns=2 * MS) is Verdict.ACCEPTED


def test_limits_are_inclusive() -> None:
    g = SampleGate(GateLimits(-1.0, 2.0))
    assert g.offer(2.0, 0, 0).accepted
    assert g.offer(-1.0, 1, 1).accepted
    assert g.offer(2.0000001, 2, 2) is Verdict.OUT_OF_RANGE


def test_duplicates_and_out_of_order_by_stamp() -> None:
    g = SampleGate(stale_after_ns=50 * MS)
    for k in range(5):
        assert g.offer(float(k), k * MS, at_ns=k * MS).accepted
    assert g.offer(99.0, 4 * MS, at_ns=5 * MS) is Verdict.DUPLICATE
    assert g.offer(99.0, 2 * MS, at_ns=5 * MS) is Verdict.OUT_OF_ORDER
    assert g.offer(99.0, 4 * MS - 1, at_ns=5 * MS) is Verdict.OUT_OF_ORDER
    assert g.last_value == 4.0
    assert g.offer(5.0, 5 * MS, at_ns=6 * MS) is Verdict.ACCEPTED
    s = g.summary("accel_")
    assert s["accel_rejected_duplicate"] == 1 and s["accel_rejected_out_of_order"] == 2
    assert s["accel_rejected"] == 3 and s["accel_accepted"] == 6


def test_duplicate_check_comes_before_the_value_check() -> None:
    """A repeated stamp carrying NaN is a duplicate: it would never be answered anyway."""
    g = SampleGate(GateLimits.symmetric(1.0))
    g.offer(0.5, 10, 10)
    assert g.offer(math.nan, 10, 11) is Verdict.DUPLICATE


def test_unordered_gate_ignores_stamps() -> None:
    g = SampleGate(GateLimits.symmetric(1.0), ordered=False)
    assert g.offer(0.1, 5, 0).accepted
    assert g.offer(0.2, 5, 1).accepted
    assert g.offer(0.3, 1, 2).accepted
    assert g.offer(0.3, None, 3).accepted


def test_staleness_transition_reported_once_and_resume() -> None:
    g = SampleGate(stale_after_ns=5 * MS)
    assert not g.check(100 * MS)            # waiting is not stale
    g.offer(1.0, 0, at_ns=0)
    assert not g.check(5 * MS)              # exactly the timeout: not yet
    assert g.check(5 * MS + 1)              # longer than the timeout
    assert g.stale and not g.check(6 * MS)  # reported once
    assert g.age_ns(6 * MS) == 6 * MS
    assert g.offer(2.0, 10 * MS, at_ns=10 * MS) is Verdict.RESUMED
    assert g.state is StreamState.FRESH and g.stale_events == 1
    assert g.offer(3.0, 11 * MS, at_ns=11 * MS) is Verdict.ACCEPTED


def test_a_bad_value_stream_goes_stale() -> None:
    """NaN keeps arriving: the stream is still stale, bad data is no data."""
    g = SampleGate(stale_after_ns=5 * MS)
    g.offer(1.0, 0, 0)
    for k in range(1, 10):
        assert g.offer(math.nan, k * MS, k * MS) is Verdict.NON_FINITE
    assert g.stale and g.stale_events == 1


def test_gap_noticed_by_offer_counts_and_resumes() -> None:
    """The caller did not poll during the gap: offer() records it itself."""
    g = SampleGate(stale_after_ns=5 * MS)
    g.offer(1.0, 0, 0)
    assert g.offer(2.0, 20 * MS, at_ns=20 * MS) is Verdict.RESUMED
    assert g.stale_events == 1


def test_restarted_source_with_lower_stamps_is_accepted_after_a_gap() -> None:
    g = SampleGate(stale_after_ns=5 * MS)
    for k in range(100, 110):
        g.offer(1.0, k * MS, at_ns=k * MS)
    assert g.offer(1.0, 0, at_ns=109 * MS + 1) is Verdict.OUT_OF_ORDER  # still fresh
    assert g.check(200 * MS)
    assert g.offer(1.0, 0, at_ns=200 * MS) is Verdict.RESUMED          # new stream
    assert g.offer(1.0, 1 * MS, at_ns=201 * MS) is Verdict.ACCEPTED
    assert g.offer(1.0, 109 * MS, at_ns=201 * MS).accepted               # its stamps rule now


def test_max_jump_refuses_an_implausible_step_and_holds() -> None:
    g = SampleGate(ordered=False, max_jump=1.0)
    assert g.offer(500.0, None, 0).accepted          # the first value has no reference
    g = SampleGate(ordered=False, max_jump=1.0)
    assert g.offer(0.01, None, 0).accepted
    assert g.offer(0.02, None, 1).accepted
    got = g.offer(500.0, None, 2)
    assert got is Verdict.JUMP and got.bad_value
    assert g.last_value == 0.02
    assert g.offer(1.02, None, 3).accepted           # exactly max_jump is fine
    assert g.offer(0.5, None, 4).accepted            # backwards within the bound too
    assert g.summary()["rejected_jump"] == 1
    with pytest.raises(ValueError):
        SampleGate(max_jump=0.0)


def test_no_staleness_without_timeout() -> None:
    g = SampleGate()
    g.offer(1.0, 0, 0)
    assert not g.check(10**18) and not g.stale


def test_lockstep_staleness_on_sample_stamps_never_trips_while_waited_on() -> None:
    """Lockstep: samples are judged at their stamp, the clock is sim time.

    The plant advances sim time only after the controller answered sample k,
    so sim time never runs more than a tick past the last accepted stamp,
    however long the wall-clock wait.
    """
    dt = MS
    g = SampleGate(stale_after_ns=5 * dt)
    for k in range(1000):
        g.offer(0.1, k * dt, at_ns=k * dt)
        assert not g.check(k * dt + dt)      # /clock may already read k+1
    assert g.accepted == 1000 and g.stale_events == 0


def test_gate_refuses_bad_configuration() -> None:
    with pytest.raises(ValueError):
        SampleGate(stale_after_ns=0)
    with pytest.raises(ValueError):
        GateLimits(1.0, 1.0)
    with pytest.raises(ValueError):
        GateLimits(math.nan, 1.0)
    with pytest.raises(ValueError):
        GateLimits.symmetric(-1.0)


def test_guarded_pi_equals_the_pi_fed_only_good_samples() -> None:
    """What the controller node does: bad samples never reach the integrator, the last
    answer is held instead."""
    params = ControllerParams(kp=0.8, Ti=0.15, u_min=-10.0, u_max=10.0)
    guarded = PIDController(params)
    gate = SampleGate(GateLimits.symmetric(500.0), stale_after_ns=5 * MS)
    stream = [0.5, 1.0, math.nan, 2.0, math.inf, 1e9, -3.0, -math.inf, 0.25]
    good = [0.5, 1.0, 2.0, -3.0, 0.25]  # known here, not taken from the gate's verdicts
    reference = PIDController(params)
    answers = iter([reference.update(a) for a in good])
    expected, held = [], 0.0
    for a in stream:
        if a in good:
            held = next(answers)
        expected.append(held)
    outputs, held = [], 0.0
    for k, a in enumerate(stream):
        if gate.offer(a, k * MS, at_ns=k * MS).accepted:
            held = guarded.update(a)
        outputs.append(held)
    assert outputs == expected
    assert guarded.integral == reference.integral != 0.0
    assert gate.rejected == 4


@pytest.mark.parametrize("last, elapsed, expected", [
    (None, 0, 0),                 # nothing seen: sample 0
    (7 * MS, 0, 8 * MS),          # at least one tick on
    (7 * MS, 500_000, 8 * MS),
    (7 * MS, 12 * MS + 3, 19 * MS),
    (7 * MS, -5, 8 * MS),         # a clock that went backwards still moves on
])
def test_failsafe_stamp_is_newer_than_every_answer(last, elapsed, expected) -> None:
    assert failsafe_stamp_ns(last, elapsed, MS) == expected


def test_rate_meter() -> None:
    r = RateMeter()
    assert math.isnan(r.rate(0, 0))
    assert r.rate(1000, 1_000_000_000) == pytest.approx(1000.0)
    assert r.rate(1500, 1_500_000_000) == pytest.approx(1000.0)
    assert math.isnan(r.rate(1600, 1_500_000_000))


def test_latency_histogram_matches_exact_percentiles_to_one_bin() -> None:
    import random

    rng = random.Random(7)
    values = [rng.lognormvariate(math.log(4e-4), 0.6) for _ in range(20000)] + [2.5]
    h = LatencyHistogram(resolution=1e-5, limit=1.0)
    for v in values:
        h.add(v)
    h.add(math.nan)                                  # ignored
    data = sorted(values)
    assert len(h) == len(values) and h.max == 2.5 and h.last == 2.5
    assert h.mean == pytest.approx(sum(values) / len(values))
    p50, p99, p100 = h.percentiles([50, 99, 100])
    for got, q in ((p50, 0.50), (p99, 0.99)):
        exact = data[math.ceil(q * len(data)) - 1]
        assert exact <= got <= exact + 1e-5
    assert p100 == 2.5                               # the overflow bin reads as the max
    assert all(math.isnan(v) for v in LatencyHistogram().percentiles([50, 99]))


def test_latency_histogram_has_a_fixed_footprint() -> None:
    h = LatencyHistogram()
    size = len(h.bins)
    for i in range(100000):
        h.add(i * 1e-6)
    assert len(h.bins) == size


# -- rig maps ------------------------------------------------------------------

def test_specific_force_in_g_along_minus_x_back_to_sprung_accel() -> None:
    """An IMU mounted x-down reports specific force in g: f_x = -(a_z + g) / g."""
    m = RigSignalMap(scale=STANDARD_GRAVITY, offset=-STANDARD_GRAVITY, axis="x", sign=-1)
    for a in (0.0, 1.5, -12.25, 24.0):
        raw = (-(a + STANDARD_GRAVITY) / STANDARD_GRAVITY, 0.3, -0.1)
        assert m.apply_vector(raw) == pytest.approx(a, abs=1e-12)


def test_signed_axis_is_the_same_as_sign() -> None:
    raw = (1.0, 2.0, 3.0)
    assert RigSignalMap(axis="-y", scale=2.0).apply_vector(raw) == -4.0
    assert RigSignalMap(axis="+y", scale=2.0).apply_vector(raw) == 4.0
    assert RigSignalMap(axis="-y", sign=-1.0).apply_vector(raw) == 2.0
    assert RigSignalMap(axis="-z", offset=1.0).describe("m") == "-1 * raw.z + 1 [m]"
    with pytest.raises(ParameterError, match="write \\+y"):
        RigSignalMap(axis=True)  # what YAML makes of a bare y


def test_gauge_kpa_to_absolute_pa() -> None:
    m = RigSignalMap(scale=1000.0, offset=1e5)
    assert m.apply(300.0) == pytest.approx(4e5)


@pytest.mark.parametrize("kwargs, needle", [
    ({"scale": 0.0}, "scale"),
    ({"scale": math.nan}, "scale"),
    ({"offset": math.inf}, "offset"),
    ({"sign": 0.5}, "sign"),
    ({"axis": "w"}, "axis"),
    ({"scale": "1"}, "scale"),
    ({"sign": True}, "sign"),
])
def test_bad_maps_are_refused(kwargs, needle) -> None:
    with pytest.raises(ParameterError, match=needle):
        RigSignalMap(**kwargs)


def test_mapping_from_flat_parameters() -> None:
    m = RigMapping.from_flat({"accel_scale": 9.80665, "accel_axis": "x", "accel_sign": -1.0,
                              "pressure_scale": 1000.0, "pressure_offset": 1e5,
                              "displacement_scale": 1e-3})
    assert m.accel.axis == "x" and m.accel.sign == -1.0
    assert m.pressure.apply(1.0) == 1.01e5
    assert m.displacement.apply(5.0) == pytest.approx(5e-3)
    with pytest.raises(ParameterError, match="accel_sign"):
        RigMapping.from_flat({"accel_sign": 2.0})
    with pytest.raises(ParameterError, match="unknown"):
        RigMapping.from_flat({"accel_gain": 2.0})
    with pytest.raises(ParameterError, match="not a rig"):
        RigMapping.from_flat({"voltage_scale": 2.0})


def _imports(path: Path) -> tuple[set[str], set[Path]]:
    """A module's absolute imports (top names) and the package files it imports."""
    package = PACKAGE_DIR.parent
    tops, files = set(), set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module or ""]
        elif isinstance(node, ast.ImportFrom):  # relative: resolve against the package
            base = path.parent
            for _ in range(node.level - 1):
                base = base.parent
            parts = node.module.split(".") if node.module else []
            names = [".".join(base.joinpath(*parts).relative_to(package).parts)]
        else:
            continue
        for name in names:
            if name.split(".")[0] != PACKAGE_DIR.name:
                tops.add(name.split(".")[0])
                continue
            target = package.joinpath(*name.split("."))
            for prefix in [target.parents[i] for i in range(len(name.split(".")) - 1)]:
                files.add(prefix / "__init__.py")  # importing a.b.c runs a and a.b
            files.add(target / "__init__.py" if target.is_dir() else target.with_suffix(".py"))
    return tops, files


def test_safety_and_rig_stay_ros_free() -> None:
    """The three modules import only the standard library, and what they import of the
    package (relative imports, the packages' __init__ files) imports no ROS either."""
    model = PACKAGE_DIR / "model"
    stdlib = {"__future__", "math", "dataclasses", "enum", "collections", "typing", "array"}
    todo = [model / name for name in ("safety.py", "rig.py", "health.py")]
    for path in todo:
        tops, _ = _imports(path)
        assert tops <= stdlib, (path.name, sorted(tops - stdlib))
    seen: set[Path] = set()
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        tops, files = _imports(path)
        assert path.parent in (model, PACKAGE_DIR), f"{path} is outside model/"
        assert tops <= set(sys.stdlib_module_names) | {"numpy", "scipy", "yaml"}, (
            path.name, sorted(tops - set(sys.stdlib_module_names)))
        todo += sorted(files - seen)
    assert model / "params.py" in seen  # rig.py's relative import was followed
