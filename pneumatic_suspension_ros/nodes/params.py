"""The node parameter schema: NodeParam, and descriptors built from the core's FieldSpec.

Why one schema: a range is written once, in the core's dataclass metadata
(model/params.py) or in a NodeParam, and the same FieldSpec validates the
offline runner's files, the nodes' overrides and fills the
ParameterDescriptor that `ros2 param describe` shows. A ROS-free core's
settings dataclass (loop/plant_run.PlantSettings) states its fields that way
too, and node_params turns them into NodeParams. Every executable
declares its parameters this way (nodes/suspension_node.py ParamNode);
config files may set a node parameter once model/config_io.NODE_PARAMETERS
lists its name.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection, Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter

from ..model.params import FieldSpec, ParameterError


class NodeParam:
    """A node-level parameter (not part of the model): name, default, range, doc.

    The default's type is the parameter's type: bool, int, float, str (one of
    `choices` when given) or a tuple of str (a string array; rclpy cannot
    infer that type from an empty list, so it is declared explicitly).
    """

    def __init__(self, name: str, default: Any, doc: str, lo: float = -math.inf,
                 hi: float = math.inf, unit: str = "", read_only: bool = True,
                 choices: tuple[str, ...] = (), lo_open: bool = False) -> None:
        if isinstance(default, list):
            raise TypeError(f"{name}: give a string-array default as a tuple, not {default!r}")
        self.name = name
        self.default = default
        self.read_only = read_only
        self.spec = FieldSpec(lo, hi, unit, doc, lo_open, choices)

    @property
    def is_string_array(self) -> bool:
        return isinstance(self.default, tuple)

    def check(self, value: Any) -> Any:
        """`value` validated (ParameterError naming the parameter and the value otherwise)."""
        d = self.default
        if isinstance(d, bool):
            if not isinstance(value, bool):
                raise ParameterError(f"{self.name}: {value!r} is not true/false")
            return value
        if isinstance(d, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(f"{self.name}: {value!r} is not an integer")
            self.spec.check("", self.name, value)
            return value
        if isinstance(d, tuple):
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                raise ParameterError(f"{self.name}: {value!r} is not a list of strings")
            return list(value)
        if isinstance(d, str) and not self.spec.choices:
            if not isinstance(value, str):
                raise ParameterError(f"{self.name}: {value!r} is not a string")
            return value
        return self.spec.check("", self.name, value)

    def ros_value(self, value: Any) -> Any:
        """What declare_parameter takes for the checked `value`.

        An empty string array is declared by its type (rclpy would infer a
        byte array from []); its value then reads as not set.
        """
        if self.is_string_array:
            return list(value) if value else Parameter.Type.STRING_ARRAY
        return float(value) if isinstance(self.default, float) else value

    def descriptor(self) -> ParameterDescriptor:
        return descriptor(self.name, self.default, self.spec, self.read_only)


def node_params(settings: type) -> tuple[NodeParam, ...]:
    """The NodeParams of a settings dataclass whose fields are model.params.spec(...).

    Why: a core's settings state default, range, unit and doc once, where the
    core reads them; the node declares them as they are, in field order.
    """
    if not dataclasses.is_dataclass(settings):
        raise TypeError(f"{settings!r} is not a dataclass")
    out = []
    for f in dataclasses.fields(settings):
        s = f.metadata.get("spec")
        if s is None or f.default is dataclasses.MISSING:
            raise TypeError(f"{settings.__name__}.{f.name}: not a spec(default, ...) field")
        out.append(NodeParam(f.name, f.default, s.doc, s.lo, s.hi, s.unit,
                             choices=s.choices, lo_open=s.lo_open))
    return tuple(out)


def descriptor(name: str, default: Any, spec: FieldSpec, read_only: bool) -> ParameterDescriptor:
    """ParameterDescriptor carrying the doc, unit and range of `spec`."""
    unit = f" [{spec.unit}]" if spec.unit else ""
    text = f"{spec.doc}{unit}"
    if spec.choices:
        text += f"; one of {', '.join(spec.choices)}"
    elif not isinstance(default, (str, bool, tuple)):
        text += f"; range {spec.range_text()}"
    desc = ParameterDescriptor(name=name, description=text, read_only=read_only)
    if isinstance(default, (bool, str, tuple)):
        return desc
    if isinstance(default, int):
        if math.isfinite(spec.lo) and math.isfinite(spec.hi):
            desc.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi),
                                               step=1)]
        return desc
    if math.isfinite(spec.lo) or math.isfinite(spec.hi):
        # rclpy checks ranges inclusively; an open lower bound is the core's check
        desc.floating_point_range = [FloatingPointRange(
            from_value=float(spec.lo), to_value=float(spec.hi), step=0.0)]
    return desc


def override_value(overrides: dict[str, Parameter], name: str, default: Any) -> Any:
    """The override's Python value, else `default`.

    An integer for a double is promoted (YAML `2` for 2.0), in `overrides`
    too, so that rclpy's own type check accepts it at declaration.
    """
    if name not in overrides:
        return default
    value = overrides[name].value
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
        overrides[name] = Parameter(name, Parameter.Type.DOUBLE, value)
    return value


def check_known(node: str, overrides: Mapping[str, Any], allowed: Collection[str],
                ignored: Collection[str] = ()) -> None:
    """Refuse an override no schema entry declares (rclpy would drop it silently)."""
    for name in sorted(overrides):
        if name in allowed or name in ignored or name.startswith("qos_overrides."):
            continue
        raise ParameterError(f"{node}.{name}: unknown parameter")


__all__ = ["NodeParam", "check_known", "descriptor", "node_params", "override_value"]
