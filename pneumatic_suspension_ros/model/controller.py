"""The discrete PI(D) law of paper eq. 20, sampled at the tick, ZOH output.

e = a_ref - z1_ddot; u = kp (e + (1/Ti) * integral(e) + Td de/dt). The integral
is the rectangular (backward Euler) sum, the derivative a backward difference.
With output limits, conditional integration is the anti-windup: the integral
does not grow while the output is saturated in the direction the error pushes.
"""

from __future__ import annotations

import math

from .params import ControllerParams, ParameterError


class PIDController:
    """One controller instance per loop; update() once per sample."""

    def __init__(self, params: ControllerParams | None = None, dt: float = 1e-3) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise ParameterError(f"dt: {dt!r} must be a positive finite number")
        self.params = params or ControllerParams()
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        """Forget the integral and the last error (after a stale input, say)."""
        self.integral = 0.0
        self._last_error: float | None = None
        self.saturated = False
        self.output = 0.0

    def set_gains(self, kp: float | None = None, Ti: float | None = None,
                  Td: float | None = None) -> None:
        """Change gains in flight; validated like a parameter file."""
        changes = {k: v for k, v in (("kp", kp), ("Ti", Ti), ("Td", Td)) if v is not None}
        self.params = self.params.replace(**changes)

    def update(self, sprung_accel: float) -> float:
        """The valve voltage for this sample of sprung acceleration."""
        if not math.isfinite(sprung_accel):
            raise ValueError(f"sprung_accel: {sprung_accel!r} is not finite")
        p = self.params
        error = p.a_ref - sprung_accel
        derivative = 0.0 if self._last_error is None else (error - self._last_error) / self.dt
        self._last_error = error
        inv_ti = 0.0 if math.isinf(p.Ti) else 1.0 / p.Ti
        integral = self.integral + error * self.dt
        u = p.kp * (error + inv_ti * integral + p.Td * derivative)
        self.saturated = not (p.u_min <= u <= p.u_max)
        if self.saturated and p.anti_windup >= 0.5:
            pushing_out = (u > p.u_max and error > 0.0) or (u < p.u_min and error < 0.0)
            if pushing_out:
                integral = self.integral
                u = p.kp * (error + inv_ti * integral + p.Td * derivative)
        self.integral = integral
        self.output = min(max(u, p.u_min), p.u_max)
        return self.output
