"""nodes.params.node_params: a core's settings dataclass declared as the node's parameters.

Why: the plant's parameters are loop/plant_run.PlantSettings' fields (default,
range, unit, doc written once); a field without them, or one changed on the
way, would be a parameter `ros2 param describe` shows differently from what
the core was written for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from pneumatic_suspension_ros.loop.plant_run import PlantSettings
from pneumatic_suspension_ros.model.params import ParameterError, spec
from pneumatic_suspension_ros.nodes.params import node_params


@dataclass(frozen=True)
class Settings:
    ticks: int = spec(3, 1, 9, "ticks", "how many ticks")
    gain: float = spec(0.5, 0.0, 2.0, "V", "how much", lo_open=True)
    name: str = spec("a", doc="which one")
    mode: str = spec("x", doc="how", choices=("x", "y"))


def test_each_field_becomes_a_node_param_with_its_default_range_and_doc() -> None:
    ticks, gain, name, mode = node_params(Settings)
    assert [p.name for p in (ticks, gain, name, mode)] == ["ticks", "gain", "name", "mode"]
    assert (ticks.default, ticks.spec.lo, ticks.spec.hi, ticks.spec.unit) == (3, 1, 9, "ticks")
    assert ticks.check(9) == 9
    with pytest.raises(ParameterError, match="ticks: 10.0 is outside"):
        ticks.check(10)
    with pytest.raises(ParameterError, match=r"gain: 0.0 is outside \(0, 2\] V"):
        gain.check(0.0)  # the open lower bound is kept
    assert name.check("b") == "b" and mode.check("y") == "y"
    with pytest.raises(ParameterError, match="mode: 'z' is not one of x, y"):
        mode.check("z")
    desc = ticks.descriptor()
    assert desc.description == "how many ticks [ticks]; range [1, 9] ticks"
    assert (desc.integer_range[0].from_value, desc.integer_range[0].to_value) == (1, 9)
    assert desc.read_only


def test_a_field_without_a_spec_or_a_default_is_refused_by_name() -> None:
    @dataclass(frozen=True)
    class Bare:
        ok: int = spec(1, 0, 2, doc="fine")
        plain: int = 2

    @dataclass(frozen=True)
    class NoDefault:
        required: int = field(metadata={"spec": spec(0).metadata["spec"]})

    with pytest.raises(TypeError, match="Bare.plain: not a spec"):
        node_params(Bare)
    with pytest.raises(TypeError, match="NoDefault.required: not a spec"):
        node_params(NoDefault)
    with pytest.raises(TypeError, match="is not a dataclass"):
        node_params(int)


def test_the_plant_declares_every_setting_with_its_bounds() -> None:
    params = {p.name: p for p in node_params(PlantSettings)}
    assert list(params) == list(PlantSettings.__dataclass_fields__)
    assert params["wait_accel_subscribers"].spec.lo == -1
    assert params["max_abs_valve_voltage"].spec.hi == 1e9
    assert params["stats_path"].default == "" and math.isinf(params["stats_path"].spec.hi)
    assert PlantSettings(**{n: p.default for n, p in params.items()}) == PlantSettings()
