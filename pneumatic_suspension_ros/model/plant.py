"""The quarter car of MODEL.md (paper eqs. 7-19), stepped by the 1 ms tick.

The valve voltage and the road height are held over each tick (zero-order
hold, as a sampled controller and a sampled road deliver them). Inside the tick
a classic RK4 takes a fixed number of sub-steps; the defaults below were chosen
by measured convergence against scipy's Radau at rtol=1e-10
(`pneumatic-suspension convergence`, test/test_model_convergence.py).

Scalar Python floats, not numpy, because a 1 ms step of 8 states is far too
small for numpy's per-call overhead to pay off.

Two codings of the same equations: the `_rhs_*` methods read like the paper
and MODEL.md and serve `derivatives()` and `sample()`; `step()` runs a
per-configuration RK4 with the right-hand side written out inline and the
parameters bound once (`_passive_stepper` and friends), because the method
calls, tuples and list comprehensions of a generic RK4 cost twice the
arithmetic. The inline code keeps the reference's operation order, so both give
the same floats bit for bit (test/test_plant_fast_step.py checks it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from operator import attrgetter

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
        return _SAMPLE_FIELDS

    def values(self) -> list[float]:
        """The fields in declaration order (one row of a recorded series)."""
        return list(_sample_values(self))


_SAMPLE_FIELDS = tuple(f.name for f in fields(PlantSample))
_sample_values = attrgetter(*_SAMPLE_FIELDS)

Rhs = Callable[..., tuple[float, ...]]
#: (state list, valve voltage, road height) -> the next tick's first n states
Stepper = Callable[[list, float, float], tuple[float, ...]]


def _collapsed_bellows(volume: float, travel: float) -> PlantDivergedError:
    return PlantDivergedError(
        f"bellows volume collapsed: Vb0 - Ae*(z2-z1) = {volume!r} m^3 "
        f"at suspension travel {travel!r} m")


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
        self._has_actuator = self.configuration is Configuration.INTEGRATED
        make = {
            Configuration.PASSIVE: _passive_stepper,
            Configuration.PNEUMATIC: _pneumatic_stepper,
            Configuration.INTEGRATED: _integrated_stepper,
        }[self.configuration]
        self._advance: Stepper = make(self, self.dt / self.substeps, self.substeps)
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
            raise _collapsed_bellows(volume, travel)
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
        u = float(valve_voltage) if self._has_actuator else 0.0
        h = float(road_height)
        if not (math.isfinite(u) and math.isfinite(h)):
            raise ValueError(f"non-finite input: valve_voltage={u!r}, road_height={h!r}")
        x = self._advance(self.state, u, h)
        if not math.isfinite(sum(x)):     # one test for all; a finite overflow passes below
            for name, value in zip(STATE_NAMES, x):
                if not math.isfinite(value):
                    raise PlantDivergedError(
                        f"state {name} became {value!r} at t={self.time + self.dt:.6f} s "
                        f"(valve_voltage={u!r} V, road_height={h!r} m)")
        self.state[:self._n_states] = x
        self.k += 1
        self.last_valve_voltage = u

    def sample(self, road_height: float) -> PlantSample:
        """The outputs at the current state; they do not advance time."""
        state = self.state
        z1, v1, z2, v2, za, va, dp, x_sv = state
        h = float(road_height)
        u = self.last_valve_voltage
        d = self._rhs(*state[:self._n_states], h, u)     # derivatives() without the padding
        travel = z2 - z1
        if self.configuration is Configuration.PASSIVE:
            pressure, F_S = 0.0, 0.0   # no air spring: reported as 0 Pa
        else:
            a = self.air_spring
            pressure = a.p0 * self._bellows_ratio(travel) ** a.n
            F_S = (pressure - a.p0) * a.Ae
        return PlantSample(
            self.k * self.dt,                                  # t
            z1, v1, d[1],                                      # sprung
            z2, v2, d[3],                                      # unsprung
            za, va,                                            # air mass
            dp, x_sv,                                          # load pressure, spool
            pressure, F_S,
            self.actuator.Sp * dp if self._has_actuator else 0.0,
            travel, self.vehicle.KT * (h - z2),                # travel, tyre force
            h, u,                                              # road height, valve voltage
        )


# -- the fast steppers ---------------------------------------------------------
# Each is the classic RK4 of step() for one configuration: x + h/6 (k1 + 2 k2 +
# 2 k3 + k4), with k_i from the `_rhs_*` equations written out with the same
# operations in the same order (so the floats are identical), the parameters
# bound to closure locals once, and every state its own local float. Stage
# variables: y* is the state where the stage is evaluated, k* its derivative
# (the derivative of a position is the stage's velocity y*), a* the running
# sum k1 + 2 k2 + 2 k3 + k4.

def _passive_stepper(plant: QuarterCarPlant, hs: float, substeps: int) -> Stepper:
    veh = plant.vehicle
    C, K, KT, m1, m2 = veh.C, veh.K_pass, veh.KT, veh.m1, veh.m2
    half, sixth = 0.5 * hs, hs / 6.0
    steps = range(substeps)

    def advance(state: list, u: float, h: float) -> tuple[float, ...]:
        z1, v1, z2, v2 = state[0], state[1], state[2], state[3]
        for _ in steps:
            # k1 at x
            F_C = C * (v2 - v1)
            F_K = K * (z2 - z1)
            kv1 = (F_C + F_K) / m1
            kv2 = (KT * (h - z2) - F_C - F_K) / m2
            az1, av1, az2, av2 = v1, kv1, v2, kv2
            yz1, yv1 = z1 + half * v1, v1 + half * kv1
            yz2, yv2 = z2 + half * v2, v2 + half * kv2
            # k2 at x + hs/2 k1
            F_C = C * (yv2 - yv1)
            F_K = K * (yz2 - yz1)
            kv1 = (F_C + F_K) / m1
            kv2 = (KT * (h - yz2) - F_C - F_K) / m2
            az1, av1 = az1 + 2.0 * yv1, av1 + 2.0 * kv1
            az2, av2 = az2 + 2.0 * yv2, av2 + 2.0 * kv2
            yz1, yv1 = z1 + half * yv1, v1 + half * kv1
            yz2, yv2 = z2 + half * yv2, v2 + half * kv2
            # k3 at x + hs/2 k2
            F_C = C * (yv2 - yv1)
            F_K = K * (yz2 - yz1)
            kv1 = (F_C + F_K) / m1
            kv2 = (KT * (h - yz2) - F_C - F_K) / m2
            az1, av1 = az1 + 2.0 * yv1, av1 + 2.0 * kv1
            az2, av2 = az2 + 2.0 * yv2, av2 + 2.0 * kv2
            yz1, yv1 = z1 + hs * yv1, v1 + hs * kv1
            yz2, yv2 = z2 + hs * yv2, v2 + hs * kv2
            # k4 at x + hs k3
            F_C = C * (yv2 - yv1)
            F_K = K * (yz2 - yz1)
            kv1 = (F_C + F_K) / m1
            kv2 = (KT * (h - yz2) - F_C - F_K) / m2
            z1, v1 = z1 + sixth * (az1 + yv1), v1 + sixth * (av1 + kv1)
            z2, v2 = z2 + sixth * (az2 + yv2), v2 + sixth * (av2 + kv2)
        return z1, v1, z2, v2

    return advance


def _pneumatic_stepper(plant: QuarterCarPlant, hs: float, substeps: int) -> Stepper:
    veh, g, a = plant.vehicle, plant.gensys, plant.air_spring
    C, KT, m1, m2 = veh.C, veh.KT, veh.m1, veh.m2
    Ke, Kv, Ca, ma = g.Ke, g.Kv, g.Ca, g.ma
    p0, n, Ae, Vb0 = a.p0, a.n, a.Ae, a.Vb0
    half, sixth = 0.5 * hs, hs / 6.0
    steps = range(substeps)

    def advance(state: list, u: float, h: float) -> tuple[float, ...]:
        z1, v1, z2, v2, za, va = state[0], state[1], state[2], state[3], state[4], state[5]
        for _ in steps:
            # k1 at x
            travel = z2 - z1
            volume = Vb0 - Ae * travel
            if not volume > 0.0:
                raise _collapsed_bellows(volume, travel)
            F_spring = C * (v2 - v1) + Ke * travel + p0 * ((Vb0 / volume) ** n - 1.0) * Ae
            F_Kv = Kv * (za - z1)
            rel = v2 - va
            F_Ca = Ca * abs(rel) * rel
            kv1 = (F_spring + F_Kv) / m1
            kv2 = (KT * (h - z2) - F_spring - F_Ca) / m2
            kva = (F_Ca - F_Kv) / ma
            az1, av1, az2, av2, aza, ava = v1, kv1, v2, kv2, va, kva
            yz1, yv1 = z1 + half * v1, v1 + half * kv1
            yz2, yv2 = z2 + half * v2, v2 + half * kv2
            yza, yva = za + half * va, va + half * kva
            # k2 at x + hs/2 k1
            travel = yz2 - yz1
            volume = Vb0 - Ae * travel
            if not volume > 0.0:
                raise _collapsed_bellows(volume, travel)
            F_spring = C * (yv2 - yv1) + Ke * travel + p0 * ((Vb0 / volume) ** n - 1.0) * Ae
            F_Kv = Kv * (yza - yz1)
            rel = yv2 - yva
            F_Ca = Ca * abs(rel) * rel
            kv1 = (F_spring + F_Kv) / m1
            kv2 = (KT * (h - yz2) - F_spring - F_Ca) / m2
            kva = (F_Ca - F_Kv) / ma
            az1, av1 = az1 + 2.0 * yv1, av1 + 2.0 * kv1
            az2, av2 = az2 + 2.0 * yv2, av2 + 2.0 * kv2
            aza, ava = aza + 2.0 * yva, ava + 2.0 * kva
            yz1, yv1 = z1 + half * yv1, v1 + half * kv1
            yz2, yv2 = z2 + half * yv2, v2 + half * kv2
            yza, yva = za + half * yva, va + half * kva
            # k3 at x + hs/2 k2
            travel = yz2 - yz1
            volume = Vb0 - Ae * travel
            if not volume > 0.0:
                raise _collapsed_bellows(volume, travel)
            F_spring = C * (yv2 - yv1) + Ke * travel + p0 * ((Vb0 / volume) ** n - 1.0) * Ae
            F_Kv = Kv * (yza - yz1)
            rel = yv2 - yva
            F_Ca = Ca * abs(rel) * rel
            kv1 = (F_spring + F_Kv) / m1
            kv2 = (KT * (h - yz2) - F_spring - F_Ca) / m2
            kva = (F_Ca - F_Kv) / ma
            az1, av1 = az1 + 2.0 * yv1, av1 + 2.0 * kv1
            az2, av2 = az2 + 2.0 * yv2, av2 + 2.0 * kv2
            aza, ava = aza + 2.0 * yva, ava + 2.0 * kva
            yz1, yv1 = z1 + hs * yv1, v1 + hs * kv1
            yz2, yv2 = z2 + hs * yv2, v2 + hs * kv2
            yza, yva = za + hs * yva, va + hs * kva
            # k4 at x + hs k3
            travel = yz2 - yz1
            volume = Vb0 - Ae * travel
            if not volume > 0.0:
                raise _collapsed_bellows(volume, travel)
            F_spring = C * (yv2 - yv1) + Ke * travel + p0 * ((Vb0 / volume) ** n - 1.0) * Ae
            F_Kv = Kv * (yza - yz1)
            rel = yv2 - yva
            F_Ca = Ca * abs(rel) * rel
            kv1 = (F_spring + F_Kv) / m1
            kv2 = (KT * (h - yz2) - F_spring - F_Ca) / m2
            kva = (F_Ca - F_Kv) / ma
            z1, v1 = z1 + sixth * (az1 + yv1), v1 + sixth * (av1 + kv1)
            z2, v2 = z2 + sixth * (az2 + yv2), v2 + sixth * (av2 + kv2)
            za, va = za + sixth * (aza + yva), va + sixth * (ava + kva)
        return z1, v1, z2, v2, za, va

    return advance


def _integrated_stepper(plant: QuarterCarPlant, hs: float, substeps: int) -> Stepper:
    veh, g, a, act = plant.vehicle, plant.gensys, plant.air_spring, plant.actuator
    C, KT, m1, m2 = veh.C, veh.KT, veh.m1, veh.m2
    Ke, Kv, Ca, ma = g.Ke, g.Kv, g.Ca, g.ma
    p0, n, Ae, Vb0 = a.p0, a.n, a.Ae, a.Vb0
    Sp, Ps, gamma2, gamma3, tau = act.Sp, act.Ps, act.gamma2, act.gamma3, act.tau
    k_sv, g1Sp = act.k_sv, act.gamma1 * act.Sp   # eq. 17 multiplies left to right
    sqrt = math.sqrt
    half, sixth = 0.5 * hs, hs / 6.0
    steps = range(substeps)

    # eq. 18's sign(x_sv) * dP as a branch: Ps - 1.0 dP, Ps - (-1.0) dP and Ps - 0.0 dP
    # are exactly Ps - dP, Ps + dP and Ps for every finite dP (a non-finite one
    # gives a non-finite state either way).
    def advance(state: list, u: float, h: float) -> tuple[float, ...]:
        z1, v1, z2, v2, za, va, dp, xs = state
        ksu = k_sv * u
        for _ in steps:
            # k1 at x
            travel = z2 - z1
            volume = Vb0 - Ae * travel
            if not volume > 0.0:
                raise _collapsed_bellows(volume, travel)
            F_spring = C * (v2 - v1) + Ke * travel + p0 * ((Vb0 / volume) ** n - 1.0) * Ae
            F_Kv = Kv * (za - z1)
            rel = v2 - va
            F_Ca = Ca * abs(rel) * rel
            F_A = Sp * dp
            head = Ps - dp if xs > 0.0 else (Ps + dp if xs < 0.0 else Ps)
            kdp = (gamma3 * xs * (sqrt(head) if head > 0.0 else 0.0)
                   - gamma2 * dp - g1Sp * (v1 - v2))
            kxs = (ksu - xs) / tau
            kv1 = (F_spring + F_Kv + F_A) / m1
            kv2 = (KT * (h - z2) - F_spring - F_Ca - F_A) / m2
            kva = (F_Ca - F_Kv) / ma
            az1, av1, az2, av2, aza, ava, adp, axs = v1, kv1, v2, kv2, va, kva, kdp, kxs
            yz1, yv1 = z1 + half * v1, v1 + half * kv1
            yz2, yv2 = z2 + half * v2, v2 + half * kv2
            yza, yva = za + half * va, va + half * kva
            ydp, yxs = dp + half * kdp, xs + half * kxs
            # k2 at x + hs/2 k1
            travel = yz2 - yz1
            volume = Vb0 - Ae * travel
            if not volume > 0.0:
                raise _collapsed_bellows(volume, travel)
            F_spring = C * (yv2 - yv1) + Ke * travel + p0 * ((Vb0 / volume) ** n - 1.0) * Ae
            F_Kv = Kv * (yza - yz1)
            rel = yv2 - yva
            F_Ca = Ca * abs(rel) * rel
            F_A = Sp * ydp
            head = Ps - ydp if yxs > 0.0 else (Ps + ydp if yxs < 0.0 else Ps)
            kdp = (gamma3 * yxs * (sqrt(head) if head > 0.0 else 0.0)
                   - gamma2 * ydp - g1Sp * (yv1 - yv2))
            kxs = (ksu - yxs) / tau
            kv1 = (F_spring + F_Kv + F_A) / m1
            kv2 = (KT * (h - yz2) - F_spring - F_Ca - F_A) / m2
            kva = (F_Ca - F_Kv) / ma
            az1, av1 = az1 + 2.0 * yv1, av1 + 2.0 * kv1
            az2, av2 = az2 + 2.0 * yv2, av2 + 2.0 * kv2
            aza, ava = aza + 2.0 * yva, ava + 2.0 * kva
            adp, axs = adp + 2.0 * kdp, axs + 2.0 * kxs
            yz1, yv1 = z1 + half * yv1, v1 + half * kv1
            yz2, yv2 = z2 + half * yv2, v2 + half * kv2
            yza, yva = za + half * yva, va + half * kva
            ydp, yxs = dp + half * kdp, xs + half * kxs
            # k3 at x + hs/2 k2
            travel = yz2 - yz1
            volume = Vb0 - Ae * travel
            if not volume > 0.0:
                raise _collapsed_bellows(volume, travel)
            F_spring = C * (yv2 - yv1) + Ke * travel + p0 * ((Vb0 / volume) ** n - 1.0) * Ae
            F_Kv = Kv * (yza - yz1)
            rel = yv2 - yva
            F_Ca = Ca * abs(rel) * rel
            F_A = Sp * ydp
            head = Ps - ydp if yxs > 0.0 else (Ps + ydp if yxs < 0.0 else Ps)
            kdp = (gamma3 * yxs * (sqrt(head) if head > 0.0 else 0.0)
                   - gamma2 * ydp - g1Sp * (yv1 - yv2))
            kxs = (ksu - yxs) / tau
            kv1 = (F_spring + F_Kv + F_A) / m1
            kv2 = (KT * (h - yz2) - F_spring - F_Ca - F_A) / m2
            kva = (F_Ca - F_Kv) / ma
            az1, av1 = az1 + 2.0 * yv1, av1 + 2.0 * kv1
            az2, av2 = az2 + 2.0 * yv2, av2 + 2.0 * kv2
            aza, ava = aza + 2.0 * yva, ava + 2.0 * kva
            adp, axs = adp + 2.0 * kdp, axs + 2.0 * kxs
            yz1, yv1 = z1 + hs * yv1, v1 + hs * kv1
            yz2, yv2 = z2 + hs * yv2, v2 + hs * kv2
            yza, yva = za + hs * yva, va + hs * kva
            ydp, yxs = dp + hs * kdp, xs + hs * kxs
            # k4 at x + hs k3
            travel = yz2 - yz1
            volume = Vb0 - Ae * travel
            if not volume > 0.0:
                raise _collapsed_bellows(volume, travel)
            F_spring = C * (yv2 - yv1) + Ke * travel + p0 * ((Vb0 / volume) ** n - 1.0) * Ae
            F_Kv = Kv * (yza - yz1)
            rel = yv2 - yva
            F_Ca = Ca * abs(rel) * rel
            F_A = Sp * ydp
            head = Ps - ydp if yxs > 0.0 else (Ps + ydp if yxs < 0.0 else Ps)
            kdp = (gamma3 * yxs * (sqrt(head) if head > 0.0 else 0.0)
                   - gamma2 * ydp - g1Sp * (yv1 - yv2))
            kxs = (ksu - yxs) / tau
            kv1 = (F_spring + F_Kv + F_A) / m1
            kv2 = (KT * (h - yz2) - F_spring - F_Ca - F_A) / m2
            kva = (F_Ca - F_Kv) / ma
            z1, v1 = z1 + sixth * (az1 + yv1), v1 + sixth * (av1 + kv1)
            z2, v2 = z2 + sixth * (az2 + yv2), v2 + sixth * (av2 + kv2)
            za, va = za + sixth * (aza + yva), va + sixth * (ava + kva)
            dp, xs = dp + sixth * (adp + kdp), xs + sixth * (axs + kxs)
        return z1, v1, z2, v2, za, va, dp, xs

    return advance
