"""From what a test rig publishes to the suite's SI signals (nodes/rig_adapter.py).

A rig's accelerometer rarely reports "sprung acceleration along z in m/s^2,
gravity excluded": it may report in g, along another (or inverted) axis, as
specific force (reading +1 g at rest), or with a bias. A pressure transducer
may report gauge pressure, or kPa. One linear map per signal covers all of
these:

    si = sign * scale * raw[axis] + offset

`offset` is in the suite's SI unit and added last, so it is the number you
read off the sensor's datasheet or off a rest measurement *after* scaling:

| rig reports | axis | sign | scale | offset |
|---|---|---|---|---|
| specific force in g, x axis pointing down | x | -1 | 9.80665 | -9.80665 |
| m/s^2 along z, gravity included | z | +1 | 1 | -9.80665 |
| gauge pressure in kPa | - | +1 | 1000 | 100000 (the model's p_at) |
| displacement in mm along y | +y | +1 | 0.001 | 0 |
| ride height in mm on x, 250 at rest, growing as the suspension extends | -x | +1 | 0.001 | 0.25 |
| delta-P in bar | - | +1 | 1e5 | 0 |

`axis` may carry a sign: "-x" is the x component negated (the same as sign
-1). Write "+y", not "y", in parameters: YAML (and so `-p name:=y` and
params files) reads a bare y as the boolean true.

The actuator channel (actuator_state, for the laws that read travel, travel
rate and actuator force) has two more maps: a ride-height sensor (string pot,
LVDT) whose SI value is the suspension travel z2 - z1 in m (> 0: compressed),
and a delta-P transducer whose SI value is the actuator's pressure difference
in Pa; the force is `piston_area * dP`. A rig has no travel-rate sensor, so
`TravelRateEstimator` derives it from successive ride-height samples, and
`ActuatorChannel` pairs each ride-height sample with the newest dP reading.

No ROS import: the node extracts the raw vector, this module does the math.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from .params import ActuatorParams, ParameterError

#: standard gravity [m/s^2] (ISO 80000-3), for rigs that report in g
STANDARD_GRAVITY = 9.80665
AXES = ("x", "y", "z")
#: what an axis parameter may say: x, y, z, optionally signed
AXIS_CHOICES = AXES + tuple(f"{s}{a}" for s in "+-" for a in AXES)
#: the paper's piston area Sp [m^2], the default for force = piston_area * dP
PAPER_PISTON_AREA = ActuatorParams().Sp


@dataclass(frozen=True)
class RigSignalMap:
    """si = sign * scale * raw[axis] + offset, validated on construction."""

    scale: float = 1.0
    offset: float = 0.0
    axis: str = "z"
    sign: float = 1.0

    def __post_init__(self) -> None:
        for name in ("scale", "offset", "sign"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"{name}: {value!r} is not a number")
            if not math.isfinite(value):
                raise ParameterError(f"{name}: {value!r} is not a finite number")
            object.__setattr__(self, name, float(value))
        if self.scale == 0.0:
            raise ParameterError("scale: 0.0 would map every reading to the offset")
        if self.sign not in (-1.0, 1.0):
            raise ParameterError(f"sign: {self.sign!r} is not one of -1, 1")
        if self.axis not in AXIS_CHOICES:
            hint = " (a bare y reads as true in YAML: write +y)" if self.axis is True else ""
            raise ParameterError(
                f"axis: {self.axis!r} is not one of {', '.join(AXIS_CHOICES)}{hint}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], where: str = "") -> RigSignalMap:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ParameterError(f"{where}unknown key(s) {', '.join(unknown)}")
        try:
            return cls(**values)
        except ParameterError as exc:
            raise ParameterError(f"{where}{exc}") from None

    @property
    def axis_index(self) -> int:
        return AXES.index(self.axis[-1])

    @property
    def axis_sign(self) -> float:
        return -1.0 if self.axis.startswith("-") else 1.0

    def apply(self, raw: float) -> float:
        """The SI value of one raw reading."""
        return self.sign * self.scale * raw + self.offset

    def apply_vector(self, raw: Sequence[float]) -> float:
        """The SI value of the selected component of a raw (x, y, z) reading."""
        return self.apply(self.axis_sign * raw[self.axis_index])

    def describe(self, unit: str, vector: bool = True) -> str:
        negative = self.sign * (self.axis_sign if vector else 1.0) < 0
        raw = f"raw.{self.axis[-1]}" if vector else "raw"
        return f"{'-' if negative else ''}{self.scale:g} * {raw} + {self.offset:g} [{unit}]"


#: the signals of RigMapping, in the order of its fields (also the parameter prefixes)
SIGNALS = ("accel", "pressure", "displacement", "ride_height", "delta_p")


@dataclass(frozen=True)
class RigMapping:
    """The adapter's signals (displacement and the actuator pair are optional on a rig).

    ride_height maps to the suspension travel z2 - z1 [m] (> 0: compressed),
    delta_p to the actuator's pressure difference [Pa].
    """

    accel: RigSignalMap = RigSignalMap()
    pressure: RigSignalMap = RigSignalMap()
    displacement: RigSignalMap = RigSignalMap()
    ride_height: RigSignalMap = RigSignalMap()
    delta_p: RigSignalMap = RigSignalMap()

    @classmethod
    def from_flat(cls, values: Mapping[str, Any]) -> RigMapping:
        """From flat node parameters: accel_scale, accel_axis, ride_height_offset, ..."""
        groups: dict[str, dict[str, Any]] = {g: {} for g in SIGNALS}
        for key, value in values.items():
            group = next((g for g in SIGNALS if key.startswith(g + "_")), None)
            if group is None:
                raise ParameterError(f"{key}: not a rig mapping parameter")
            groups[group][key[len(group) + 1:]] = value
        return cls(**{g: RigSignalMap.from_mapping(v, f"{g}_") for g, v in groups.items()})


def _finite(name: str, value: Any, lo: float, lo_inclusive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise ParameterError(f"{name}: {value!r} is not a finite number")
    if value < lo or (value == lo and not lo_inclusive):
        raise ParameterError(f"{name}: {value!r} must be {'>=' if lo_inclusive else '>'} {lo:g}")
    return float(value)


class TravelRateEstimator:
    """Travel rate [m/s] from successive ride-height samples: a filtered backward difference.

        r_k = (s_k - s_j) / (t_k - t_j)          j: the previous sample taken
        v_k = v_j + (1 - exp(-(t_k - t_j) / tau)) (r_k - v_j),   v_0 = 0

    i.e. a first-order lag of time constant `tau` (exact for r held over the
    interval) on the backward difference; tau = 0 is the bare difference.
    Why the stamps' dt and not the nominal one: a sample lost (or dropped as
    non-finite) doubles the interval, and the difference over it is still
    right. The difference lags the true rate by dt/2, the filter by tau more
    (2.5 ms at 1 kHz with the default 2 ms), and it cuts the sensor's
    quantisation noise, amplified 1/dt by differencing, above 1/(2 pi tau).

    Robustness: a repeated stamp changes nothing (the rate is returned
    unchanged, counted); an older stamp within `max_gap_ns` is a late
    delivery, ignored (counted); a gap longer than `max_gap_ns` either way (a
    stale input, a restarted rig whose stamps start over) restarts the
    estimate: that sample is a first one, rate 0 (counted).
    """

    def __init__(self, time_constant: float = 0.002, max_gap_ns: int = 50_000_000) -> None:
        self.time_constant = _finite("travel_rate_time_constant", time_constant, 0.0, True)
        if isinstance(max_gap_ns, bool) or not isinstance(max_gap_ns, int) or max_gap_ns <= 0:
            raise ParameterError(f"max_gap_ns: {max_gap_ns!r} must be a positive integer")
        self.max_gap_ns = max_gap_ns
        self.rate = 0.0
        self.last_ns: int | None = None
        self.last_travel = 0.0
        self.duplicates = 0
        self.late = 0
        self.restarts = 0

    def reset(self) -> None:
        self.rate = 0.0
        self.last_ns = None

    def update(self, stamp_ns: int, travel: float) -> float:
        """The rate estimate after the ride-height sample (stamp_ns, travel [m])."""
        if not math.isfinite(travel):
            raise ValueError(f"ride height: {travel!r} is not finite (drop it before)")
        last = self.last_ns
        if last is not None:
            gap = stamp_ns - last
            if gap == 0:
                self.duplicates += 1
                return self.rate
            if -self.max_gap_ns <= gap < 0:
                self.late += 1
                return self.rate
            if abs(gap) > self.max_gap_ns:
                self.restarts += 1
                last = None
        if last is None:
            self.rate = 0.0
        else:
            dt = (stamp_ns - last) * 1e-9
            raw = (travel - self.last_travel) / dt
            tau = self.time_constant
            gain = 1.0 if tau == 0.0 else -math.expm1(-dt / tau)
            self.rate += gain * (raw - self.rate)
        self.last_ns = stamp_ns
        self.last_travel = travel
        return self.rate


@dataclass(frozen=True)
class ActuatorSample:
    """One actuator_state sample: SI values, and how old the dP reading in it is."""

    stamp_ns: int
    travel: float
    travel_rate: float
    force: float
    delta_p_age_ns: int


class ActuatorChannel:
    """Ride-height samples + the newest dP reading -> actuator_state samples.

    Each ride-height sample gives one sample, with the newest dP reading
    taken so far (a rig's transducers need not sample together, or at the
    same rate). How much older that reading is than the ride-height sample
    is counted (`stale`, `max_age_ns`): in a loop where both come from one
    sample of the rig it should be 0. No sample before the first dP reading
    (a force of 0 would be a made-up value); those are counted in
    `waiting_for_delta_p`. Values must be finite: the node drops the others.
    """

    def __init__(self, piston_area: float = PAPER_PISTON_AREA, time_constant: float = 0.002,
                 max_gap_ns: int = 50_000_000) -> None:
        self.piston_area = _finite("piston_area", piston_area, 0.0, False)
        self.rate = TravelRateEstimator(time_constant, max_gap_ns)
        self.delta_p: float | None = None
        self.delta_p_ns = 0
        self.samples = 0
        self.stale = 0
        self.max_age_ns = 0
        self.waiting_for_delta_p = 0

    def take_delta_p(self, stamp_ns: int, delta_p: float) -> None:
        """A dP reading [Pa]; the newest by stamp is kept."""
        if self.delta_p is None or stamp_ns >= self.delta_p_ns:
            self.delta_p, self.delta_p_ns = delta_p, stamp_ns

    def take_ride_height(self, stamp_ns: int, travel: float) -> ActuatorSample | None:
        """The actuator_state sample of this ride-height sample [m]; None before any dP."""
        rate = self.rate.update(stamp_ns, travel)
        if self.delta_p is None:
            self.waiting_for_delta_p += 1
            return None
        age = max(stamp_ns - self.delta_p_ns, 0)
        if age > 0:
            self.stale += 1
            self.max_age_ns = max(self.max_age_ns, age)
        self.samples += 1
        return ActuatorSample(stamp_ns, travel, rate, self.piston_area * self.delta_p, age)


__all__ = ["AXES", "AXIS_CHOICES", "PAPER_PISTON_AREA", "SIGNALS", "ActuatorChannel",
           "ActuatorSample", "RigMapping", "RigSignalMap", "STANDARD_GRAVITY", "TravelRateEstimator"]
