"""Valve-voltage laws on the signals a rig or a car has (docs/CONTROL.md).

Sensors, SI units, up positive, from static equilibrium:
  a   sprung acceleration z1'' (accelerometer on the body)
  s   suspension travel z2 - z1 (ride-height sensor; > 0: compressed)
  s'  its rate z2' - z1'
  F_A actuator force Sp dP (delta-P transducer times the piston area)

Laws (u in volts, clamped to [u_min, u_max]; integrators frozen while the
output is saturated in the direction they push, as in controller.py):
  pi              u = kp (e + I_e / Ti + Td e'),  e = a_ref - a,  I_e = sum e dt
  pi_ride_height  u = pi + k_h (s + I_s / Ti_h),  I_s = sum s dt
  skyhook         u = k_f (e_F + W_F / Ti_F) + k_r s' + h,  h = k_h (s + I_s / Ti_h)
                  e_F = -c_sky v - c_rel s' - F_A  (force error to the target force)
                  W_F,k = exp(-dt / T_F) W_F,k-1 + (e_F + h / k_f) dt  (leaky integral
                  of the whole force error, the ride-height force h / k_f included;
                  Ti_F = inf, the default, leaves the P force loop)
                  v_k = exp(-dt / T_v) v_{k-1} + (a_k - b_k) dt  (leaky body velocity)
                  b_k = m b_{k-1} + (1 - m) a_k, m = exp(-dt / T_b), b_0 = a_0
                  (the accelerometer's bias, read at rest at start and tracked slowly)

Why these: below its bandwidth the servo-valve actuator is a stiff velocity
source (about 0.098 m/s of travel rate per volt with the paper's numbers), so
with u = 0 it locks the suspension. PI on acceleration therefore acts as a
damper and holds no position; the ride-height term gives it one. The skyhook
law makes the actuator a force source instead: the travel-rate feedforward
k_r = -1/0.098 V/(m/s) lets the piston follow the wheel (the actuator gets out
of the way, which is Pn), the force loop k_f keeps F_A on the skyhook force
-c_sky v, and the ride-height PI removes what an accelerometer bias or the
leak leaves behind. The integral of the force loop (Ti_F) makes F_A follow the
target in the road's band whatever the loop gain, so a cancelling target
(c_rel > 0) stays a fixed force when the whole law is scaled (the gain margin),
which a proportional loop with k_r past -1/kv does not. Each law also gives its linear model (`linear_model`) so
tuning.py can compute margins of exactly the law that runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .controller import PIDController
from .params import ControllerParams, ParameterError

#: order of the sensor vector y of the linear models
SENSORS = ("sprung_accel", "suspension_travel", "travel_rate", "actuator_force")


@dataclass(frozen=True)
class SensorReading:
    """One sample of the law's inputs (SI units, see the module docstring)."""

    sprung_accel: float
    suspension_travel: float = 0.0
    travel_rate: float = 0.0
    actuator_force: float = 0.0

    def vector(self) -> tuple[float, float, float, float]:
        return (self.sprung_accel, self.suspension_travel, self.travel_rate,
                self.actuator_force)


LinearModel = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class ControlLaw:
    """Base: one instance per loop, update() once per sample."""

    name: ClassVar[str] = ""
    #: True when the law reads travel, travel rate or actuator force
    needs_actuator_state: ClassVar[bool] = False

    def __init__(self, params: ControllerParams, dt: float) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise ParameterError(f"dt: {dt!r} must be a positive finite number")
        self.params = params
        self.dt = dt
        self.output = 0.0
        self.saturated = False
        #: the valve limit acted on the last update (output clipped or an integrator
        #: held); while it never does, any wider limit gives the same floats
        self.limited = False
        self._held = False

    def reset(self) -> None:
        """Forget every internal state (after a stale input, say)."""
        self.output = 0.0
        self.saturated = False
        self.limited = False
        self._held = False

    def set_gains(self, **changes: Any) -> None:
        """Change gains in flight; validated like a parameter file."""
        if "law" in changes and changes["law"] != self.params.law:
            raise ParameterError(f"controller.law: {changes['law']!r} cannot change in flight")
        self.params = self.params.replace(**changes)

    def update(self, reading: SensorReading) -> float:
        raise NotImplementedError

    def linear_model(self) -> LinearModel:
        """(A, B, C, D): x_k = A x_{k-1} + B y_k, u_k = C x_{k-1} + D y_k, unsaturated."""
        raise NotImplementedError

    def _clamp(self, u: float) -> float:
        p = self.params
        self.saturated = not (p.u_min <= u <= p.u_max)
        self.limited, self._held = self.saturated or self._held, False
        self.output = min(max(u, p.u_min), p.u_max)
        return self.output

    def _may_integrate(self, u: float, push: float) -> bool:
        """Conditional integration: not while saturated and `push` drives u further out."""
        p = self.params
        if p.anti_windup < 0.5:
            return True
        if (u > p.u_max and push > 0.0) or (u < p.u_min and push < 0.0):
            self._held = True
            return False
        return True


def _inv(ti: float) -> float:
    return 0.0 if math.isinf(ti) else 1.0 / ti


class PILaw(ControlLaw):
    """The paper's PI(D) on sprung acceleration, exactly controller.PIDController."""

    name = "pi"

    def __init__(self, params: ControllerParams, dt: float) -> None:
        super().__init__(params, dt)
        self.pid = PIDController(params, dt)

    def reset(self) -> None:
        super().reset()
        self.pid.reset()

    def set_gains(self, **changes: Any) -> None:
        super().set_gains(**changes)
        self.pid.params = self.params

    def update(self, reading: SensorReading) -> float:
        self.output = self.pid.update(reading.sprung_accel)
        # the PID's flag is set before its anti-windup: whenever the limit could act
        self.saturated = self.limited = self.pid.saturated
        return self.output

    def linear_model(self) -> LinearModel:
        p, dt = self.params, self.dt
        ki = _inv(p.Ti)
        # x = (I_e, e); e = -a (a_ref is a constant offset, not dynamics)
        a = np.array([[1.0, 0.0], [0.0, 0.0]])
        b = np.zeros((2, 4))
        b[0, 0], b[1, 0] = -dt, -1.0
        c = np.array([[p.kp * ki, -p.kp * p.Td / dt]])
        d = np.zeros((1, 4))
        d[0, 0] = -p.kp * (1.0 + ki * dt + p.Td / dt)
        return a, b, c, d


class PIRideHeightLaw(ControlLaw):
    """The paper's PI plus a slow PI on suspension travel (holds ride height)."""

    name = "pi_ride_height"
    needs_actuator_state = True

    def __init__(self, params: ControllerParams, dt: float) -> None:
        super().__init__(params, dt)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.accel_integral = 0.0
        self.travel_integral = 0.0
        self._last_error: float | None = None

    def update(self, reading: SensorReading) -> float:
        if not math.isfinite(reading.sprung_accel) or not math.isfinite(
                reading.suspension_travel):
            raise ValueError(f"sensor reading: {reading!r} is not finite")
        p, dt = self.params, self.dt
        e = p.a_ref - reading.sprung_accel
        de = 0.0 if self._last_error is None else (e - self._last_error) / dt
        self._last_error = e
        s = reading.suspension_travel
        i_e = self.accel_integral + e * dt
        i_s = self.travel_integral + s * dt
        u = p.kp * (e + _inv(p.Ti) * i_e + p.Td * de) \
            + p.height_gain * (s + _inv(p.height_Ti) * i_s)
        if not self._may_integrate(u, e):
            u -= p.kp * _inv(p.Ti) * e * dt
            i_e = self.accel_integral
        if not self._may_integrate(u, p.height_gain * s):
            u -= p.height_gain * _inv(p.height_Ti) * s * dt
            i_s = self.travel_integral
        self.accel_integral, self.travel_integral = i_e, i_s
        return self._clamp(u)

    def linear_model(self) -> LinearModel:
        p, dt = self.params, self.dt
        a_pi, b_pi, c_pi, d_pi = PILaw(p, dt).linear_model()
        kh = _inv(p.height_Ti)
        a = np.zeros((3, 3))
        a[:2, :2], a[2, 2] = a_pi, 1.0
        b = np.zeros((3, 4))
        b[:2], b[2, 1] = b_pi, dt
        c = np.zeros((1, 3))
        c[0, :2], c[0, 2] = c_pi[0], p.height_gain * kh
        d = d_pi.copy()
        d[0, 1] = p.height_gain * (1.0 + kh * dt)
        return a, b, c, d


class SkyhookLaw(ControlLaw):
    """Force loop (P or leaky PI) on a skyhook target, travel-rate feedforward, ride-height PI."""

    name = "skyhook"
    needs_actuator_state = True

    def __init__(self, params: ControllerParams, dt: float) -> None:
        super().__init__(params, dt)
        self.accel_bias: float | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the control states; the bias estimate is the sensor's, so it stays."""
        super().reset()
        self.body_velocity = 0.0
        self.travel_integral = 0.0
        self.force_integral = 0.0

    def update(self, reading: SensorReading) -> float:
        for value in reading.vector():
            if not math.isfinite(value):
                raise ValueError(f"sensor reading: {reading!r} is not finite")
        p, dt = self.params, self.dt
        a = reading.sprung_accel
        if self.accel_bias is None:
            self.accel_bias = a
        else:
            keep = math.exp(-dt / p.accel_bias_time)
            self.accel_bias = keep * self.accel_bias + (1.0 - keep) * a
        leak = math.exp(-dt / p.velocity_leak)
        v = leak * self.body_velocity + (a - self.accel_bias) * dt
        self.body_velocity = v
        s = reading.suspension_travel
        error = -p.sky_damping * v - p.relative_damping * reading.travel_rate \
            - reading.actuator_force
        ki_f = p.force_gain * _inv(p.force_Ti)
        ki_h = p.height_gain * _inv(p.height_Ti)
        base = p.force_gain * error + p.travel_rate_gain * reading.travel_rate \
            + p.height_gain * s

        def output(travel: float) -> tuple[float, float, float]:
            """(u, W_F, its input) with the travel integral `travel`."""
            if not ki_f:
                return base + ki_h * travel, 0.0, 0.0
            total = error + (p.height_gain * s + ki_h * travel) / p.force_gain
            w = math.exp(-dt / p.force_leak) * self.force_integral + total * dt
            return base + ki_h * travel + ki_f * w, w, total

        integral = self.travel_integral + s * dt
        u, force_integral, total = output(integral)
        if not self._may_integrate(u, ki_h * s):
            integral = self.travel_integral
            u, force_integral, total = output(integral)
        if ki_f and not self._may_integrate(u, ki_f * total):
            u -= ki_f * (force_integral - self.force_integral)
            force_integral = self.force_integral
        self.travel_integral, self.force_integral = integral, force_integral
        return self._clamp(u)

    def linear_model(self) -> LinearModel:
        p, dt = self.params, self.dt
        leak = math.exp(-dt / p.velocity_leak)
        # x = (v, I_s, b[, W_F]), from rest with the bias read (b_0 = a_0 = 0)
        m = math.exp(-dt / p.accel_bias_time)
        kh = _inv(p.height_Ti)
        ki_f = p.force_gain * _inv(p.force_Ti)
        # e_F = ex . x_{k-1} + ey . y_k (v_k substituted)
        ex = np.array([-p.sky_damping * leak, 0.0, p.sky_damping * dt * m])
        ey = np.array([-p.sky_damping * dt * m, 0.0, -p.relative_damping, -1.0])
        a = np.array([[leak, 0.0, -dt * m], [0.0, 1.0, 0.0], [0.0, 0.0, m]])
        b = np.zeros((3, 4))
        b[0, 0], b[1, 1], b[2, 0] = dt * m, dt, 1.0 - m
        # h = hx . x_{k-1} + hy . y_k (I_s,k substituted)
        hx = np.array([0.0, p.height_gain * kh, 0.0])
        hy = np.array([0.0, p.height_gain * (1.0 + kh * dt), 0.0, 0.0])
        c = p.force_gain * ex + hx
        d = p.force_gain * ey + hy + np.array([0.0, 0.0, p.travel_rate_gain, 0.0])
        if ki_f:
            lf = math.exp(-dt / p.force_leak)
            wx, wy = ex + hx / p.force_gain, ey + hy / p.force_gain
            a = np.block([[a, np.zeros((3, 1))], [dt * wx[None, :], np.array([[lf]])]])
            b = np.vstack([b, dt * wy[None, :]])
            c = np.append(c + ki_f * dt * wx, ki_f * lf)
            d = d + ki_f * dt * wy
        return a, b, c[None, :], d[None, :]


LAWS: dict[str, type[ControlLaw]] = {
    law.name: law for law in (PILaw, PIRideHeightLaw, SkyhookLaw)}


def make_law(params: ControllerParams | None = None, dt: float = 1e-3) -> ControlLaw:
    """The law `params.law` names, with its gains."""
    params = params or ControllerParams()
    try:
        cls = LAWS[params.law]
    except KeyError:
        raise ParameterError(
            f"controller.law: {params.law!r} is not one of {', '.join(LAWS)}") from None
    return cls(params, dt)
