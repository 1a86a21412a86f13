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

`axis` may carry a sign: "-x" is the x component negated (the same as sign
-1). Write "+y", not "y", in parameters: YAML (and so `-p name:=y` and
params files) reads a bare y as the boolean true.

No ROS import: the node extracts the raw vector, this module does the math.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from .params import ParameterError

#: standard gravity [m/s^2] (ISO 80000-3), for rigs that report in g
STANDARD_GRAVITY = 9.80665
AXES = ("x", "y", "z")
#: what an axis parameter may say: x, y, z, optionally signed
AXIS_CHOICES = AXES + tuple(f"{s}{a}" for s in "+-" for a in AXES)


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


@dataclass(frozen=True)
class RigMapping:
    """The adapter's three signals (displacement is optional on a rig)."""

    accel: RigSignalMap = RigSignalMap()
    pressure: RigSignalMap = RigSignalMap()
    displacement: RigSignalMap = RigSignalMap()

    @classmethod
    def from_flat(cls, values: Mapping[str, Any]) -> RigMapping:
        """From flat node parameters: accel_scale, accel_axis, pressure_offset, ..."""
        groups: dict[str, dict[str, Any]] = {"accel": {}, "pressure": {}, "displacement": {}}
        for key, value in values.items():
            group, _, name = key.partition("_")
            if group not in groups or not name:
                raise ParameterError(f"{key}: not a rig mapping parameter")
            groups[group][name] = value
        return cls(**{g: RigSignalMap.from_mapping(v, f"{g}_") for g, v in groups.items()})


__all__ = ["AXES", "AXIS_CHOICES", "RigMapping", "RigSignalMap", "STANDARD_GRAVITY"]
