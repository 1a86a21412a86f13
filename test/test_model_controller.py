"""The discrete PI(D) law of eq. 20 with saturation and anti-windup."""

from __future__ import annotations

import math

import pytest

from pneumatic_suspension_ros.model import ControllerParams, ParameterError, PIDController


def test_pi_law_by_hand() -> None:
    c = PIDController(ControllerParams(kp=2.0, Ti=0.5), dt=1e-3)
    # e = -a; integral is the rectangular sum including this sample
    assert c.update(1.0) == pytest.approx(2.0 * (-1.0 + (-1e-3) / 0.5))
    assert c.update(1.0) == pytest.approx(2.0 * (-1.0 + (-2e-3) / 0.5))
    assert c.update(-3.0) == pytest.approx(2.0 * (3.0 + (1e-3) / 0.5))


def test_derivative_uses_backward_difference_and_none_on_first_sample() -> None:
    c = PIDController(ControllerParams(kp=1.0, Ti=math.inf, Td=0.01), dt=1e-3)
    assert c.update(0.0) == 0.0
    assert c.update(1.0) == pytest.approx(-1.0 + 0.01 * (-1.0 / 1e-3))


def test_saturation_with_anti_windup_freezes_the_integral() -> None:
    limited = PIDController(ControllerParams(kp=1.0, Ti=0.01, u_min=-10.0, u_max=10.0), 1e-3)
    for _ in range(1000):
        u = limited.update(-20.0)          # error +20 pushes up against +10 V
    assert u == 10.0 and limited.saturated
    frozen = limited.integral
    assert frozen < 0.05
    # the error reverses: with anti-windup the output leaves the limit at once
    assert limited.update(20.0) < 0.0

    windup = PIDController(ControllerParams(kp=1.0, Ti=0.01, u_min=-10.0, u_max=10.0,
                                            anti_windup=0.0), 1e-3)
    for _ in range(1000):
        windup.update(-20.0)
    assert windup.integral == pytest.approx(20.0)
    assert windup.update(20.0) == 10.0     # still wound up


def test_gains_change_in_flight_and_are_validated() -> None:
    c = PIDController(ControllerParams(kp=1.0), 1e-3)
    c.set_gains(kp=3.0, Ti=0.2)
    assert c.params.kp == 3.0 and c.params.Ti == 0.2
    with pytest.raises(ParameterError, match="controller.kp: -1.0"):
        c.set_gains(kp=-1.0)
    with pytest.raises(ParameterError, match="controller.Ti: 0.0"):
        c.set_gains(Ti=0.0)
    assert c.params.kp == 3.0


def test_non_finite_sample_never_reaches_the_integral() -> None:
    c = PIDController(ControllerParams(kp=1.0, Ti=0.1), 1e-3)
    c.update(1.0)
    before = c.integral
    with pytest.raises(ValueError, match="nan"):
        c.update(math.nan)
    assert c.integral == before
    c.reset()
    assert c.integral == 0.0 and c.output == 0.0
