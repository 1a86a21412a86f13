"""benchmarks.knobs: how a variant is written down and turned into the params file a run gets."""

from __future__ import annotations

import pytest
import yaml

from benchmarks import knobs
from pneumatic_suspension_ros.model.config_io import load_suite_config


def test_a_variant_is_a_name_and_node_parameters_with_yaml_values() -> None:
    assert knobs.parse_variant("base=") == ("base", {})
    name, sets = knobs.parse_variant(
        "fast = plant.tick_spin_us:200, plant.cpu_affinity:off,pi_controller.timer_slack_ns:1")
    assert name == "fast"
    assert sets == {"plant": {"tick_spin_us": 200, "cpu_affinity": "off"},
                    "pi_controller": {"timer_slack_ns": 1}}
    assert knobs.describe(sets) == ("plant.tick_spin_us 200, plant.cpu_affinity off, "
                                    "pi_controller.timer_slack_ns 1")
    assert knobs.describe({}) == "defaults"
    for bad in ("nameless", "=plant.x:1", "a=plant:1", "a=tick_spin_us:1", "a=plant.x"):
        with pytest.raises(ValueError, match="variant"):
            knobs.parse_variant(bad)
    assert [knobs.parse_variant(v)[0] for v in knobs.DEFAULT_VARIANTS] == [
        "base", "slack1", "spin100", "spin300"]


def test_a_variant_s_params_file_is_the_base_with_its_settings(tmp_path) -> None:
    _, sets = knobs.parse_variant("s=plant.tick_spin_us:300,pi_controller.timer_slack_ns:1")
    path = knobs.variant_params(knobs.DEFAULT_PARAMS, sets, tmp_path / "s.yaml")
    doc, base = yaml.safe_load(path.read_text()), yaml.safe_load(knobs.DEFAULT_PARAMS.read_text())
    assert doc["plant"]["ros__parameters"]["tick_spin_us"] == 300
    assert doc["pi_controller"]["ros__parameters"]["timer_slack_ns"] == 1
    doc["plant"]["ros__parameters"].pop("tick_spin_us")
    doc["pi_controller"]["ros__parameters"].pop("timer_slack_ns")
    assert doc == base   # nothing else changed
    assert load_suite_config(path).run.mode == "realtime"


def test_an_unknown_parameter_is_refused_before_any_run(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit):
        knobs.main(["--variant", "x=plant.tick_spinn_us:1", "--out", str(tmp_path)])
    assert "variant 'x'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        knobs.main(["--variant", "a=", "--variant", "a=plant.tick_spin_us:1",
                    "--out", str(tmp_path)])
    assert "must be unique" in capsys.readouterr().err
