"""The quarter-car plant: equations, outputs, and refusal to go silently wrong."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import linalg

from pneumatic_suspension_ros.model import (
    AirSpringConstants,
    PlantDivergedError,
    QuarterCarPlant,
    VehicleParams,
)


@pytest.mark.parametrize("configuration", ["passive", "pneumatic", "integrated"])
def test_rest_stays_at_rest(configuration: str) -> None:
    plant = QuarterCarPlant(configuration)
    for _ in range(200):
        plant.step(0.0, 0.0)
    assert plant.state == [0.0] * 8
    s = plant.sample(0.0)
    assert s.t == pytest.approx(0.2)
    assert s.sprung_accel == 0.0


def test_passive_matches_the_exact_zoh_solution() -> None:
    """Linear passive car: RK4 at 1 ms must equal the matrix-exponential solution."""
    v = VehicleParams()
    a = np.array([
        [0, 1, 0, 0],
        [-v.K_pass / v.m1, -v.C / v.m1, v.K_pass / v.m1, v.C / v.m1],
        [0, 0, 0, 1],
        [v.K_pass / v.m2, v.C / v.m2, -(v.K_pass + v.KT) / v.m2, -v.C / v.m2],
    ])
    b = np.array([0, 0, 0, v.KT / v.m2])
    dt = 1e-3
    m = np.zeros((5, 5))
    m[:4, :4], m[:4, 4] = a * dt, b * dt
    e = linalg.expm(m)
    x = np.zeros(4)
    plant = QuarterCarPlant("passive", dt=dt)
    for k in range(2000):
        h = 0.05 * math.sin(7.0 * k * dt)
        x = e[:4, :4] @ x + e[:4, 4] * h
        plant.step(0.0, h)
    assert np.allclose(plant.state[:4], x, rtol=1e-6, atol=1e-9)


def test_internal_forces_cancel_only_the_tyre_acts_on_the_car() -> None:
    """m1 z1'' + m2 z2'' + ma za'' = F_KT: F_S, F_A and friends act on both ends.

    This is the correction of the paper's eq. 8 (it drops -F_S on the wheel).
    """
    plant = QuarterCarPlant("integrated")
    plant.reset([0.01, -0.2, 0.03, 0.4, 0.02, 0.7, 2.0e5, 1e-4])
    d = plant.derivatives(plant.state, 1.0, 0.02)
    ma = plant.gensys.ma
    total = plant.vehicle.m1 * d[1] + plant.vehicle.m2 * d[3] + ma * d[5]
    tyre = plant.vehicle.KT * (0.02 - 0.03)
    assert total == pytest.approx(tyre, rel=1e-9)


def test_outputs_are_consistent_with_the_state() -> None:
    plant = QuarterCarPlant("integrated")
    for k in range(300):
        plant.step(2.0, 0.03)
    s = plant.sample(0.03)
    a = plant.air_spring
    assert s.suspension_travel == s.unsprung_displacement - s.sprung_displacement
    assert s.tyre_force == pytest.approx(plant.vehicle.KT * (0.03 - s.unsprung_displacement))
    assert s.actuator_force == pytest.approx(plant.actuator.Sp * s.load_pressure)
    pb = a.p0 * (a.Vb0 / (a.Vb0 - a.Ae * s.suspension_travel)) ** a.n
    assert s.air_spring_pressure == pytest.approx(pb)
    assert s.pneumatic_force == pytest.approx((pb - a.p0) * a.Ae)
    assert s.valve_voltage == 2.0
    assert s.spool_position == pytest.approx(2.0e-3, rel=1e-3)  # settled k_sv * u


def test_valve_voltage_is_ignored_without_actuator() -> None:
    a, b = QuarterCarPlant("pneumatic"), QuarterCarPlant("pneumatic")
    for _ in range(100):
        a.step(5.0, 0.01)
        b.step(0.0, 0.01)
    assert a.state == b.state
    assert a.sample(0.01).actuator_force == 0.0


def test_actuator_pushes_the_body_up_for_positive_voltage() -> None:
    plant = QuarterCarPlant("integrated")
    for _ in range(50):
        plant.step(1.0, 0.0)
    s = plant.sample(0.0)
    assert s.load_pressure > 0 and s.actuator_force > 0 and s.sprung_accel > 0


def test_collapsed_bellows_is_an_error_not_a_nan() -> None:
    plant = QuarterCarPlant("pneumatic")
    plant.reset([0.0, 0.0, 4.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(PlantDivergedError, match="bellows volume collapsed"):
        plant.step(0.0, 0.0)


def test_divergence_is_an_error_naming_the_state() -> None:
    plant = QuarterCarPlant("passive", vehicle=VehicleParams(m2=1e-3), dt=1e-3)
    with pytest.raises(PlantDivergedError, match=r"state \w+ became"):
        for _ in range(10000):
            plant.step(0.0, 0.05)


def test_non_finite_inputs_are_refused() -> None:
    plant = QuarterCarPlant("integrated")
    with pytest.raises(ValueError, match="road_height=nan"):
        plant.step(0.0, math.nan)
    with pytest.raises(ValueError, match="valve_voltage=inf"):
        plant.step(math.inf, 0.0)
    assert plant.state == [0.0] * 8 and plant.k == 0


def test_air_spring_is_stiffer_in_compression() -> None:
    g = AirSpringConstants.from_params(QuarterCarPlant("pneumatic").air_spring)
    plant = QuarterCarPlant("pneumatic")
    plant.reset([0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    up = plant.sample(0.0).pneumatic_force
    plant.reset([0.0, 0.0, -0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    down = plant.sample(0.0).pneumatic_force
    assert up > -down > 0 and g.Ke > 0
