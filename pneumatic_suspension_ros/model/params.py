"""Typed parameter sets of the quarter car (MODEL.md, Tables 1 and 2).

Each field carries its allowed range and unit as metadata so that the offline
loader and the ROS nodes (ParameterDescriptor ranges) validate against one
source of truth.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, TypeVar


class ParameterError(ValueError):
    """A parameter value, key or file that the model refuses."""


class Configuration(str, Enum):
    """The paper's three suspension cases."""

    PASSIVE = "passive"
    PNEUMATIC = "pneumatic"
    INTEGRATED = "integrated"

    @classmethod
    def parse(cls, value: str | Configuration) -> Configuration:
        try:
            return cls(value)
        except ValueError:
            allowed = ", ".join(c.value for c in cls)
            raise ParameterError(
                f"configuration: {value!r} is not one of {allowed}"
            ) from None


@dataclass(frozen=True)
class FieldSpec:
    """Allowed range (inclusive unless *_open) and unit of a numeric field."""

    lo: float = -math.inf
    hi: float = math.inf
    unit: str = ""
    doc: str = ""
    lo_open: bool = False
    choices: tuple[str, ...] = ()

    def check(self, owner: str, name: str, value: Any) -> Any:
        where = f"{owner}.{name}" if owner else name
        if self.choices:
            if not isinstance(value, str) or value not in self.choices:
                raise ParameterError(
                    f"{where}: {value!r} is not one of {', '.join(self.choices)}"
                )
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{where}: {value!r} is not a number")
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not (
                (value > 0 and self.hi == math.inf) or (value < 0 and self.lo == -math.inf))):
            raise ParameterError(f"{where}: {value!r} is not a finite number")
        low_ok = value > self.lo if self.lo_open else value >= self.lo
        if not low_ok or value > self.hi:
            raise ParameterError(f"{where}: {value!r} is outside {self.range_text()}")
        return value

    def range_text(self) -> str:
        left = "(" if self.lo_open else "["
        unit = f" {self.unit}" if self.unit else ""
        return f"{left}{self.lo:g}, {self.hi:g}]{unit}"


def spec(default: Any, lo: float = -math.inf, hi: float = math.inf, unit: str = "",
         doc: str = "", *, lo_open: bool = False,
         choices: tuple[str, ...] = ()) -> Any:
    """A dataclass field with its FieldSpec in metadata."""
    return field(default=default, metadata={
        "spec": FieldSpec(lo, hi, unit, doc, lo_open, choices)})


def positive(default: float, unit: str, doc: str, hi: float = math.inf) -> Any:
    return spec(default, 0.0, hi, unit, doc, lo_open=True)


T = TypeVar("T", bound="ParamSet")


@dataclass(frozen=True)
class ParamSet:
    """Base of the parameter groups: validation, mapping round trip."""

    group = ""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            checked = f.metadata["spec"].check(self.group, f.name, getattr(self, f.name))
            object.__setattr__(self, f.name, checked)

    @classmethod
    def from_mapping(cls: type[T], values: Mapping[str, Any] | None) -> T:
        values = dict(values or {})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ParameterError(
                f"{cls.group}: unknown key(s) {', '.join(unknown)}; "
                f"allowed: {', '.join(sorted(known))}")
        return cls(**values)

    def to_mapping(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def replace(self: T, **changes: Any) -> T:
        return dataclasses.replace(self, **changes)


def param_fields(cls: type[ParamSet]) -> Iterator[tuple[str, Any, FieldSpec]]:
    """(name, default, spec) of every field, for ROS parameter declaration."""
    for f in dataclasses.fields(cls):
        yield f.name, f.default, f.metadata["spec"]


@dataclass(frozen=True)
class VehicleParams(ParamSet):
    group = "vehicle"
    m1: float = positive(400.0, "kg", "sprung (body) mass", 1e5)
    m2: float = positive(40.0, "kg", "unsprung (wheel) mass", 1e4)
    C: float = spec(3000.0, 0.0, 1e6, "N*s/m", "suspension damper coefficient")
    KT: float = positive(180000.0, "N/m", "tyre stiffness", 1e8)
    K_pass: float = positive(35000.0, "N/m", "passive spring (Pa only; not in paper)", 1e8)


@dataclass(frozen=True)
class AirSpringParams(ParamSet):
    group = "air_spring"
    Ae: float = positive(0.002, "m^2", "effective area of the bellows", 1.0)
    As: float = positive(3e-4, "m^2", "cross-section of the surge pipe", 1.0)
    ls: float = positive(2.0, "m", "length of the surge pipe", 100.0)
    p_at: float = positive(1e5, "Pa", "atmospheric pressure", 1e7)
    p0: float = positive(4e5, "Pa", "static absolute pressure of the bellows", 1e8)
    Vr0: float = positive(0.004, "m^3", "reservoir volume", 10.0)
    Vb0: float = positive(0.008, "m^3", "bellows volume at equilibrium", 10.0)
    rho: float = positive(1.29, "kg/m^3", "air density", 1000.0)
    beta: float = spec(2.0, 0.0, 10.0, "", "exponent of the pipe flow damping (table 'Constant')")
    k: float = spec(3.5, 0.0, 1e6, "", "pipe loss coefficient")
    n: float = spec(1.4, 1.0, 2.0, "", "polytropic index")


@dataclass(frozen=True)
class ActuatorParams(ParamSet):
    group = "actuator"
    gamma1: float = positive(4.5e13, "N/m^5", "hydraulic compliance coefficient", 1e20)
    gamma2: float = spec(1.0, 0.0, 1e6, "1/s", "leakage coefficient")
    gamma3: float = positive(1.5e9, "N/(kg^0.5 m^2.5)", "valve flow coefficient", 1e20)
    tau: float = positive(2.5e-3, "s", "servo-valve time constant", 10.0)
    Sp: float = positive(3.5e-4, "m^2", "piston area", 1.0)
    Ps: float = positive(1056240.0, "Pa", "supply pressure", 1e9)
    k_sv: float = positive(1e-3, "m/V", "servo-valve spool gain", 1.0)


CONTROL_LAWS = ("pi", "pi_ride_height", "skyhook")


@dataclass(frozen=True)
class ControllerParams(ParamSet):
    """The valve-voltage law (model/laws.py); u limits of +-inf mean no saturation.

    `law` picks the equations; each law reads only the gains it names
    (docs/CONTROL.md): pi = the paper's PI(D) of eq. 20 on sprung acceleration;
    pi_ride_height = that PI plus a slow PI on suspension travel; skyhook = a
    force loop on the actuator that tracks a skyhook force, with travel-rate
    feedforward and the same ride-height loop.
    """

    group = "controller"
    law: str = spec("pi", choices=CONTROL_LAWS, doc="pi, pi_ride_height or skyhook")
    kp: float = spec(0.0, 0.0, 1e9, "V/(m/s^2)", "proportional gain")
    Ti: float = positive(1.0, "s", "integral time (inf disables the I term)")
    Td: float = spec(0.0, 0.0, 1e3, "s", "derivative time (0 for PI)")
    a_ref: float = spec(0.0, -1e3, 1e3, "m/s^2", "reference sprung acceleration")
    u_min: float = spec(-math.inf, -math.inf, 0.0, "V", "lower valve-voltage limit")
    u_max: float = spec(math.inf, 0.0, math.inf, "V", "upper valve-voltage limit")
    anti_windup: float = spec(1.0, 0.0, 1.0, "", "1: freeze the integrator while saturated")
    height_gain: float = spec(0.0, -1e6, 1e6, "V/m",
                              "ride height: volts per metre of suspension travel z2-z1")
    height_Ti: float = positive(5.0, "s", "ride height: integral time of the travel loop")
    sky_damping: float = spec(0.0, 0.0, 1e7, "N*s/m", "skyhook: force per m/s of body velocity")
    velocity_leak: float = positive(1.0, "s", "skyhook: leak time of the body-velocity estimate",
                                    1e4)
    accel_bias_time: float = positive(10.0, "s", "skyhook: time constant of the accelerometer "
                                      "bias estimate (read at rest at start)", math.inf)
    force_gain: float = spec(0.0, 0.0, 1.0, "V/N", "skyhook: actuator force loop gain")
    travel_rate_gain: float = spec(0.0, -1e4, 1e4, "V/(m/s)",
                                   "skyhook: volts per m/s of travel rate (feedforward)")
    relative_damping: float = spec(0.0, -1e7, 1e7, "N*s/m",
                                   "skyhook: force target -c_rel * travel rate (> 0 cancels "
                                   "part of the passive damper)")
    force_Ti: float = positive(math.inf, "s", "skyhook: integral time of the force loop "
                               "(inf: P only)")
    force_leak: float = positive(math.inf, "s", "skyhook: leak time of the force-loop integral "
                                 "(inf: no leak)")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.u_min >= self.u_max:
            raise ParameterError(
                f"controller.u_min: {self.u_min!r} must be below u_max {self.u_max!r}")


ROAD_PROFILES = ("sine", "random", "step", "bump", "iso8608", "csv")
ISO_CLASSES = ("A", "B", "C", "D", "E", "F", "G", "H")


@dataclass(frozen=True)
class RoadParams(ParamSet):
    """Road excitation under the tyre; which fields matter depends on profile."""

    group = "road"
    profile: str = spec("random", choices=ROAD_PROFILES, doc="road profile kind")
    amplitude: float = spec(0.05, 0.0, 1.0, "m", "sine/random amplitude, step/bump height")
    frequency: float = spec(1.0, 0.0, 1e4, "rad/s", "sine angular frequency")
    hold_period: float = positive(0.1, "s", "random: a new value every hold_period", 100.0)
    seed: float = spec(1.0, 0.0, 2.0**32 - 1, "", "random/iso8608 seed")
    start_time: float = spec(0.5, 0.0, 1e6, "s", "step/bump start")
    bump_length: float = positive(0.5, "m", "bump length along the road", 100.0)
    speed: float = positive(20.0, "m/s", "vehicle speed (bump, iso8608)", 200.0)
    iso_class: str = spec("C", choices=ISO_CLASSES, doc="ISO 8608 road class")
    csv_path: str = spec("", doc="csv: file with columns time [s], height [m]")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "csv_path":
                if not isinstance(value, str):
                    raise ParameterError(f"road.csv_path: {value!r} is not a string")
                continue
            object.__setattr__(self, f.name, f.metadata["spec"].check(self.group, f.name, value))
        if self.seed != int(self.seed):
            raise ParameterError(f"road.seed: {self.seed!r} is not a whole number")
        if self.profile == "csv" and not self.csv_path:
            raise ParameterError("road.csv_path: '' must name a file when road.profile is csv")


@dataclass(frozen=True)
class RunParams(ParamSet):
    """What is shared by every node of a run (the `/**` section)."""

    group = ""
    configuration: str = spec("integrated", choices=tuple(c.value for c in Configuration),
                              doc="passive, pneumatic or integrated")
    duration: float = positive(10.0, "s", "simulated duration", 1e6)
    dt: float = spec(1e-3, 1e-5, 0.1, "s", "plant and controller sample period")
    substeps: float = spec(0.0, 0.0, 1000.0, "", "integrator sub-steps per tick (0: default)")
    mode: str = spec("lockstep", choices=("lockstep", "realtime"),
                     doc="lockstep: advance on the controller's answer; realtime: wall clock")
    actuation_delay_ticks: float = spec(
        -1.0, -1.0, 100.0, "ticks",
        "d: tick k applies the answer to sample k-d (-1: 0 in lockstep, 1 in realtime)")

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("substeps", "actuation_delay_ticks"):
            value = getattr(self, name)
            if value != int(value):
                raise ParameterError(f"{name}: {value!r} is not a whole number")

    @property
    def delay_ticks(self) -> int:
        """d resolved: a realtime controller answers during the tick, so its
        command can act only from the next one (d = 1); lockstep and the offline
        core default to the paper's same-tick hold (d = 0)."""
        if self.actuation_delay_ticks >= 0:
            return int(self.actuation_delay_ticks)
        return 1 if self.mode == "realtime" else 0


@dataclass(frozen=True)
class SuiteConfig:
    """Everything one run needs; the offline runner and the nodes share it."""

    run: RunParams = field(default_factory=RunParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    air_spring: AirSpringParams = field(default_factory=AirSpringParams)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    road: RoadParams = field(default_factory=RoadParams)

    @property
    def configuration(self) -> Configuration:
        return Configuration(self.run.configuration)

    @property
    def n_steps(self) -> int:
        return int(round(self.run.duration / self.run.dt))

    def replace(self, **groups: Any) -> SuiteConfig:
        return dataclasses.replace(self, **groups)
