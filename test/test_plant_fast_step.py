"""The fast per-configuration RK4 of QuarterCarPlant.step is the documented equations.

`derivatives()` evaluates the readable `_rhs_*` equations (MODEL.md); a plain
RK4 built from it is the reference each fast stepper must reproduce.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

import pytest

from pneumatic_suspension_ros.model import PlantDivergedError, PlantSample, QuarterCarPlant

TICKS = 400


def reference_tick(plant: QuarterCarPlant, state: Sequence[float], u: float,
                   h: float) -> list[float]:
    """One tick of the textbook RK4 on derivatives(), the plant's sub-steps, u and h held."""
    u = u if plant.has_actuator else 0.0
    hs = plant.dt / plant.substeps
    half, sixth = 0.5 * hs, hs / 6.0
    x = list(state)
    for _ in range(plant.substeps):
        k1 = plant.derivatives(x, u, h)
        k2 = plant.derivatives([xi + half * di for xi, di in zip(x, k1)], u, h)
        k3 = plant.derivatives([xi + half * di for xi, di in zip(x, k2)], u, h)
        k4 = plant.derivatives([xi + hs * di for xi, di in zip(x, k3)], u, h)
        x = [xi + sixth * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]
    return x


def inputs(configuration: str, seed: int) -> list[tuple[float, float]]:
    """(valve voltage, road height): a held random road, and for I-Pn a valve
    driven to both signs hard enough to take dP to the supply (sqrt clamp)."""
    rng = random.Random(seed)
    out, h = [], 0.0
    for k in range(TICKS):
        if k % 20 == 0:
            h = rng.uniform(-0.05, 0.05)
        u = 3.0 * (1 if (k // 100) % 2 == 0 else -1) + rng.uniform(-0.5, 0.5)
        out.append((u, h))
    return out


@pytest.mark.parametrize("configuration", ["passive", "pneumatic", "integrated"])
@pytest.mark.parametrize("seed", [1, 2])
def test_fast_step_equals_rk4_on_the_reference_equations(configuration: str, seed: int) -> None:
    plant = QuarterCarPlant(configuration)
    start = [0.01, -0.1, 0.02, 0.3, 0.005, 0.2, 0.0, 0.0]
    if plant.has_actuator:   # start with the load pressure just below the supply: head ~ 0
        start[6:] = [plant.actuator.Ps * (1.0 - 1e-9), 1e-4]
    plant.reset(start)
    ref = list(start)
    Ps = plant.actuator.Ps
    trajectory_fast, trajectory_ref, heads, spools = [], [], [], []
    for u, h in inputs(configuration, seed):
        ref = reference_tick(plant, ref, u, h)
        plant.step(u, h)
        trajectory_fast.append(list(plant.state))
        trajectory_ref.append(ref)
        dp, x_sv = ref[6], ref[7]
        heads.append(Ps - math.copysign(1.0, x_sv) * dp if x_sv else Ps)
        spools.append(x_sv)
    assert plant.k == TICKS
    for i in range(8):
        scale = max(abs(x[i]) for x in trajectory_ref)
        for k, (fast, slow) in enumerate(zip(trajectory_fast, trajectory_ref)):
            assert math.isclose(fast[i], slow[i], rel_tol=1e-12, abs_tol=1e-12 * scale), (
                f"state {i} at tick {k}: fast {fast[i]!r} vs reference {slow[i]!r}")
    if plant.has_actuator:   # the run covered what makes eq. 18 tricky
        assert min(spools) < 0.0 < max(spools)
        assert any(hd <= 0.0 for hd in heads), "the sqrt clamp was never reached"
        assert any(0.0 < hd < 0.1 * Ps for hd in heads), "no head just above the clamp"
    else:
        assert all(x[6] == start[6] and x[7] == start[7] for x in trajectory_fast)


@pytest.mark.parametrize("configuration", ["passive", "pneumatic", "integrated"])
def test_sample_reports_the_reference_derivatives(configuration: str) -> None:
    plant = QuarterCarPlant(configuration)
    for u, h in inputs(configuration, 3)[:150]:
        plant.step(u, h)
    s = plant.sample(0.02)
    d = plant.derivatives(plant.state, plant.last_valve_voltage, 0.02)
    assert (s.sprung_accel, s.unsprung_accel) == (d[1], d[3])
    assert s.valve_voltage == plant.last_valve_voltage == (u if plant.has_actuator else 0.0)
    assert s.t == plant.time and s.road_height == 0.02
    assert list(PlantSample.field_names()) == list(vars(s))
    assert s.values() == [getattr(s, name) for name in PlantSample.field_names()]


def test_collapsed_bellows_in_the_integrated_step_leaves_the_state_alone() -> None:
    plant = QuarterCarPlant("integrated")
    state = [0.0, 0.0, 4.5, 0.0, 0.0, 0.0, 1e5, 1e-4]
    plant.reset(state)
    with pytest.raises(PlantDivergedError,
                       match=r"bellows volume collapsed: Vb0 - Ae\*\(z2-z1\) = -[0-9.e-]+ m\^3 "
                             r"at suspension travel 4.5 m"):
        plant.step(1.0, 0.0)
    assert plant.state == state and plant.k == 0 and plant.last_valve_voltage == 0.0


def test_a_non_finite_state_is_an_error_naming_it_and_the_tick() -> None:
    """An absurd spool opening floods dP within one sub-step; z1 is the first state lost."""
    plant = QuarterCarPlant("integrated", substeps=1)
    state = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e300]
    plant.reset(state)
    with pytest.raises(PlantDivergedError,
                       match=r"^state z1 became nan at t=0\.001000 s "
                             r"\(valve_voltage=0\.0 V, road_height=0\.0 m\)$"):
        plant.step(0.0, 0.0)
    assert plant.state == state and plant.k == 0
