"""Parameter sets and config files: what is accepted and what is refused, by name."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from pneumatic_suspension_ros.model import (
    AirSpringConstants,
    AirSpringParams,
    ControllerParams,
    ParameterError,
    RoadParams,
    SuiteConfig,
    VehicleParams,
)
from pneumatic_suspension_ros.model.config_io import (
    dump_suite_config,
    load_suite_config,
    suite_config_from_mapping,
)
from pneumatic_suspension_ros.model.paper import CASES, CONFIGS, config_file_name

CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"


def plant_section(**groups: dict) -> dict:
    return {"plant": {"ros__parameters": groups}}


def test_gensys_constants_match_model_md() -> None:
    g = AirSpringConstants.from_params(AirSpringParams())
    assert g.Ke == pytest.approx(186.7, rel=1e-3)
    assert g.Kv == pytest.approx(93.3, rel=1e-3)
    assert g.ma == pytest.approx(3.82e-3, rel=1e-3)
    assert g.Ca == pytest.approx(7.43e-3, rel=1e-3)
    assert g.r == pytest.approx((0.002 / 3e-4) * 0.004 / 0.012)


@pytest.mark.parametrize("data, words", [
    (plant_section(vehicle={"m1": -400.0}), ["vehicle.m1", "-400.0", "(0, 100000] kg"]),
    (plant_section(air_spring={"Vb0": 0.0}), ["air_spring.Vb0", "0.0", "(0, 10] m^3"]),
    (plant_section(air_spring={"Vb0": -1e-3}), ["air_spring.Vb0", "-0.001"]),
    (plant_section(vehicle={"KT": math.nan}), ["vehicle.KT", "nan", "not a finite"]),
    (plant_section(vehicle={"m2": math.inf}), ["vehicle.m2", "inf", "not a finite"]),
    (plant_section(vehicle={"m2": "heavy"}), ["vehicle.m2", "'heavy'", "not a number"]),
    (plant_section(vehicle={"mass": 400.0}), ["vehicle", "unknown key", "mass"]),
    (plant_section(actuator={"tau": 0.0}), ["actuator.tau", "0.0"]),
    ({"plant": {"ros__parameters": {"colour": "red"}}}, ["plant.colour", "unknown parameter"]),
    ({"planet": {"ros__parameters": {}}}, ["unknown node section", "'planet'"]),
    ({"plant": {"ros__parameters": {"controller": {"kp": 1.0}}}},
     ["'controller'", "belongs in section 'pi_controller'"]),
    ({"plant": {"params": {}}}, ["'plant'", "ros__parameters"]),
    ({"/**": {"ros__parameters": {"configuration": "hydraulic"}}},
     ["configuration", "'hydraulic'", "passive, pneumatic, integrated"]),
    ({"/**": {"ros__parameters": {"duration": -1.0}}}, ["duration", "-1.0"]),
    ({"road_profile": {"ros__parameters": {"road": {"profile": "csv"}}}},
     ["road.csv_path", "must name a file"]),
    ({"road_profile": {"ros__parameters": {"road": {"iso_class": "Z"}}}},
     ["road.iso_class", "'Z'", "A, B"]),
    ({"pi_controller": {"ros__parameters": {"controller": {"u_min": 1.0}}}},
     ["controller.u_min", "1.0", "[-inf, 0]"]),
])
def test_bad_config_is_refused_with_name_value_and_range(data: dict, words: list[str]) -> None:
    with pytest.raises(ParameterError) as err:
        suite_config_from_mapping(data, source="bad.yaml")
    message = str(err.value)
    assert message.startswith("bad.yaml")
    for word in words:
        assert word in message, message


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="cannot read"):
        load_suite_config(tmp_path / "missing.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("plant: [unclosed\n")
    with pytest.raises(ParameterError, match="not valid YAML"):
        load_suite_config(broken)
    listy = tmp_path / "list.yaml"
    listy.write_text("- 1\n- 2\n")
    with pytest.raises(ParameterError, match="top level must be a mapping"):
        load_suite_config(listy)


def test_round_trip_keeps_every_value_including_infinite_limits() -> None:
    cfg = SuiteConfig(vehicle=VehicleParams(m1=350.5), controller=ControllerParams(kp=0.5, Ti=math.inf),
                      road=RoadParams(profile="iso8608", iso_class="D"))
    text = dump_suite_config(cfg, header="a comment")
    assert text.startswith("# a comment\n")
    assert suite_config_from_mapping(yaml.safe_load(text)) == cfg


def test_integers_are_written_as_doubles_for_ros() -> None:
    text = dump_suite_config(SuiteConfig())
    assert "seed: 1.0" in text and "m1: 400.0" in text


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("configuration", CONFIGS)
def test_shipped_paper_configs_load_and_match_the_case(case: str, configuration: str) -> None:
    cfg = load_suite_config(CONFIG_DIR / config_file_name(case, configuration))
    assert cfg.run.configuration == configuration
    assert cfg.road.profile == case
    assert math.isinf(cfg.controller.u_max)  # paper configs: no binding valve limit


def test_rig_configs_limit_the_valve_and_run_laws_made_for_d1() -> None:
    from pneumatic_suspension_ros.model.designs import RIG_D1, ROBUST_PI_D1

    for name, law in (("rig_default.yaml", RIG_D1), ("rig_accel_only.yaml", ROBUST_PI_D1)):
        cfg = load_suite_config(CONFIG_DIR / name)
        assert (cfg.controller.u_min, cfg.controller.u_max) == (-10.0, 10.0), name
        assert cfg.run.mode == "realtime" and cfg.run.delay_ticks == 1, name
        assert cfg.controller == law, name


@pytest.mark.parametrize("case", CASES)
def test_realtime_integrated_configs_run_the_d1_rig_law(case: str) -> None:
    """run_suite --mode realtime --config integrated picks these: d = 1, where the
    paper PI diverges, so they must carry the rig law, not the paper's gains."""
    from pneumatic_suspension_ros.model.designs import RIG_D1

    name = config_file_name(case, "integrated").replace(".yaml", "_realtime.yaml")
    cfg = load_suite_config(CONFIG_DIR / name)
    assert cfg.road.profile == case and cfg.run.configuration == "integrated"
    assert cfg.run.mode == "realtime" and cfg.run.delay_ticks == 1
    assert cfg.controller == RIG_D1
