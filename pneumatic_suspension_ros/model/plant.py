"""The quarter car of MODEL.md (paper eqs. 7-19), stepped by the 1 ms tick.

The valve voltage and the road height are held over each tick (zero-order
hold, as a sampled controller and a sampled road deliver them). Inside the tick
a classic RK4 takes a fixed number of sub-steps; the defaults below were chosen
by measured convergence against scipy's Radau at rtol=1e-10
(`pneumatic-suspension convergence`, test/test_plant_convergence.py).

Scalar Python floats, not numpy, because a 1 ms step of 8 states is far too
small for numpy's per-call overhead to pay off.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

from .air_spring import AirSpringConstants
from .params import ActuatorParams, AirSpringParams, Configuration, VehicleParams

#: sub-steps per tick by configuration: the smallest count whose max and RMS of
#: sprung displacement and acceleration stay within 0.05 % of the Radau
#: reference on all nine paper runs (see module docstring).
DEFAULT_SUBSTEPS = {
    Configuration.PASSIVE: 1,
    Configuration.PNEUMATIC: 1,
    Configuration.INTEGRATED: 4,
}

STATE_NAMES = ("z1", "z1_dot", "z2", "z2_dot", "za", "za_dot", "delta_p", "x_sv")


class PlantDivergedError(RuntimeError):
    """The model left its domain: a non-finite state or a collapsed bellows."""


@dataclass(frozen=True)
class PlantSample:
    """Everything the plant reports for one sample time, in SI units."""

    t: float
    sprung_displacement: float
    sprung_velocity: float
    sprung_accel: float
    unsprung_displacement: float
    unsprung_velocity: float
    unsprung_accel: float
    air_mass_displacement: float
    air_mass_velocity: float
    load_pressure: float
    spool_position: float
    air_spring_pressure: float
    pneumatic_force: float
    actuator_force: float
    suspension_travel: float
    tyre_force: float
    road_height: float
    valve_voltage: float

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def values(self) -> list[float]:
        return [getattr(self, name) for name in self.field_names()]


Rhs = Callable[..., tuple[float, ...]]


class QuarterCarPlant:
    """The quarter car in one of the paper's three configurations."""

    def __init__(self, configuration: Configuration | str,
                 vehicle: VehicleParams | None = None,
                 air_spring: AirSpringParams | None = None,
                 actuator: ActuatorParams | None = None,
                 dt: float = 1e-3, substeps: int | None = None) -> None:
        self.configuration = Configuration.parse(configuration)
        self.vehicle = vehicle or VehicleParams()
        self.air_spring = air_spring or AirSpringParams()
        self.actuator = actuator or ActuatorParams()
        self.gensys = AirSpringConstants.from_params(self.air_spring)
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt: {dt!r} must be a positive finite number")
        self.dt = dt
        self.substeps = substeps or DEFAULT_SUBSTEPS[self.configuration]
        if self.substeps < 1:
            raise ValueError(f"substeps: {self.substeps!r} must be at least 1")
        self._n_states = 4 if self.configuration is Configuration.PASSIVE else (
            6 if self.configuration is Configuration.PNEUMATIC else 8)
        self._rhs: Rhs = {
            Configuration.PASSIVE: self._rhs_passive,
            Configuration.PNEUMATIC: self._rhs_pneumatic,
            Configuration.INTEGRATED: self._rhs_integrated,
        }[self.configuration]
        self.reset()

    # -- state --------------------------------------------------------------
    def reset(self, state: Sequence[float] | None = None) -> None:
        self.state = [0.0] * 8 if state is None else [float(v) for v in state]
        if len(self.state) != 8:
            raise ValueError(f"state: {len(self.state)} values given, 8 expected")
        self.k = 0
        self.last_valve_voltage = 0.0

    @property
    def time(self) -> float:
        return self.k * self.dt

    @property
    def has_actuator(self) -> bool:
        return self.configuration is Configuration.INTEGRATED

    # -- equations of motion -------------------------------------------------
    def _bellows_ratio(self, travel: float) -> float:
        a = self.air_spring
        volume = a.Vb0 - a.Ae * travel
        if not volume > 0.0:
            raise PlantDivergedError(
                f"bellows volume collapsed: Vb0 - Ae*(z2-z1) = {volume!r} m^3 "
                f"at suspension travel {travel!r} m")
        return a.Vb0 / volume

    def _rhs_passive(self, z1: float, v1: float, z2: float, v2: float,
                     h: float, u: float) -> tuple[float, ...]:
        veh = self.vehicle
        F_C = veh.C * (v2 - v1)
        F_K = veh.K_pass * (z2 - z1)
        F_KT = veh.KT * (h - z2)
        return (v1, (F_C + F_K) / veh.m1,
                v2, (F_KT - F_C - F_K) / veh.m2)

    def _pneumatic_forces(self, z1: float, v1: float, z2: float, v2: float,
                          za: float, va: float) -> tuple[float, float, float, float]:
        """(F_C + F_Ke + F_S, F_Kv, F_Ca, F_S): eqs. 10-15 with MODEL.md's corrections."""
        veh, g, a = self.vehicle, self.gensys, self.air_spring
        travel = z2 - z1
        F_C = veh.C * (v2 - v1)                              # eq. 10
        F_Ke = g.Ke * travel                                 # eq. 11
        F_Kv = g.Kv * (za - z1)                              # eq. 12
        rel = v2 - va
        F_Ca = g.Ca * abs(rel) * rel                         # eq. 14, signed
        F_S = a.p0 * (self._bellows_ratio(travel) ** a.n - 1.0) * a.Ae   # eq. 15
        return F_C + F_Ke + F_S, F_Kv, F_Ca, F_S

    def _rhs_pneumatic(self, z1: float, v1: float, z2: float, v2: float,
                       za: float, va: float, h: float, u: float) -> tuple[float, ...]:
        veh, g = self.vehicle, self.gensys
        F_spring, F_Kv, F_Ca, _ = self._pneumatic_forces(z1, v1, z2, v2, za, va)
        F_KT = veh.KT * (h - z2)                             # eq. 16
        return (v1, (F_spring + F_Kv) / veh.m1,              # eq. 7
                v2, (F_KT - F_spring - F_Ca) / veh.m2,       # eq. 8 (+ -F_S)
                va, (F_Ca - F_Kv) / g.ma)                    # eq. 9

    def _rhs_integrated(self, z1: float, v1: float, z2: float, v2: float,
                        za: float, va: float, dp: float, x_sv: float,
                        h: float, u: float) -> tuple[float, ...]:
        veh, g, act = self.vehicle, self.gensys, self.actuator
        F_spring, F_Kv, F_Ca, _ = self._pneumatic_forces(z1, v1, z2, v2, za, va)
        F_KT = veh.KT * (h - z2)
        F_A = act.Sp * dp                                    # eq. 16
        sign = 1.0 if x_sv > 0.0 else (-1.0 if x_sv < 0.0 else 0.0)
        head = act.Ps - sign * dp
        flow = act.gamma3 * x_sv * math.sqrt(head if head > 0.0 else 0.0)  # gamma1*Q, eq. 18
        ddp = flow - act.gamma2 * dp - act.gamma1 * act.Sp * (v1 - v2)     # eq. 17
        dx_sv = (act.k_sv * u - x_sv) / act.tau                            # eq. 19
        return (v1, (F_spring + F_Kv + F_A) / veh.m1,
                v2, (F_KT - F_spring - F_Ca - F_A) / veh.m2,
                va, (F_Ca - F_Kv) / g.ma,
                ddp, dx_sv)

    def derivatives(self, state: Sequence[float], valve_voltage: float,
                    road_height: float) -> list[float]:
        """d(state)/dt of the full 8-state vector (zeros for unused states)."""
        n = self._n_states
        d = list(self._rhs(*state[:n], road_height, valve_voltage))
        return d + [0.0] * (8 - n)

    # -- stepping -------------------------------------------------------------
    def step(self, valve_voltage: float, road_height: float) -> None:
        """Advance one tick with u and h held (zero-order hold)."""
        u = float(valve_voltage) if self.has_actuator else 0.0
        h = float(road_height)
        if not (math.isfinite(u) and math.isfinite(h)):
            raise ValueError(f"non-finite input: valve_voltage={u!r}, road_height={h!r}")
        n = self._n_states
        x = self.state[:n]
        rhs = self._rhs
        hs = self.dt / self.substeps
        half = 0.5 * hs
        sixth = hs / 6.0
        for _ in range(self.substeps):
            k1 = rhs(*x, h, u)
            k2 = rhs(*[xi + half * di for xi, di in zip(x, k1)], h, u)
            k3 = rhs(*[xi + half * di for xi, di in zip(x, k2)], h, u)
            k4 = rhs(*[xi + hs * di for xi, di in zip(x, k3)], h, u)
            x = [xi + sixth * (a + 2.0 * b + 2.0 * c + d)
                 for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]
        for name, value in zip(STATE_NAMES, x):
            if not math.isfinite(value):
                raise PlantDivergedError(
                    f"state {name} became {value!r} at t={self.time + self.dt:.6f} s "
                    f"(valve_voltage={u!r} V, road_height={h!r} m)")
        self.state[:n] = x
        self.k += 1
        self.last_valve_voltage = u

    def sample(self, road_height: float) -> PlantSample:
        """The outputs at the current state; they do not advance time."""
        z1, v1, z2, v2, za, va, dp, x_sv = self.state
        h = float(road_height)
        d = self.derivatives(self.state, self.last_valve_voltage, h)
        travel = z2 - z1
        if self.configuration is Configuration.PASSIVE:
            pressure, F_S = 0.0, 0.0   # no air spring: reported as 0 Pa
        else:
            a = self.air_spring
            pressure = a.p0 * self._bellows_ratio(travel) ** a.n
            F_S = (pressure - a.p0) * a.Ae
        return PlantSample(
            t=self.time,
            sprung_displacement=z1, sprung_velocity=v1, sprung_accel=d[1],
            unsprung_displacement=z2, unsprung_velocity=v2, unsprung_accel=d[3],
            air_mass_displacement=za, air_mass_velocity=va,
            load_pressure=dp, spool_position=x_sv,
            air_spring_pressure=pressure, pneumatic_force=F_S,
            actuator_force=self.actuator.Sp * dp if self.has_actuator else 0.0,
            suspension_travel=travel, tyre_force=self.vehicle.KT * (h - z2),
            road_height=h, valve_voltage=self.last_valve_voltage,
        )
