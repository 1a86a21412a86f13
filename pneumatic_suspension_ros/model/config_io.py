"""Suite configs as ROS 2 parameter files (`ros__parameters` layout).

One file drives both the offline runner and the nodes:

    /**:                 # every node: the run settings
      ros__parameters: {configuration: integrated, duration: 10.0, dt: 0.001, ...}
    road_profile:
      ros__parameters: {road: {profile: random, ...}}
    plant:
      ros__parameters: {vehicle: {...}, air_spring: {...}, actuator: {...}}
    pi_controller:
      ros__parameters: {controller: {kp: ..., Ti: ...}}

Nested mappings are what `--params-file` turns into dotted names
(`vehicle.m1`). Keys a node owns that the core does not model (its QoS,
timeouts, ...) are listed in NODE_PARAMETERS; anything else is refused.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from .params import (
    ActuatorParams,
    AirSpringParams,
    ControllerParams,
    ParameterError,
    ParamSet,
    RoadParams,
    RunParams,
    SuiteConfig,
    VehicleParams,
)

ALL_NODES = "/**"

#: core group -> (node section that owns it, class)
GROUPS: dict[str, tuple[str, type[ParamSet]]] = {
    "road": ("road_profile", RoadParams),
    "vehicle": ("plant", VehicleParams),
    "air_spring": ("plant", AirSpringParams),
    "actuator": ("plant", ActuatorParams),
    "controller": ("pi_controller", ControllerParams),
}

#: node-level parameters that nodes declare themselves (not part of the model).
#: A node that adds a parameter lists it here so config files may set it.
NODE_PARAMETERS: dict[str, set[str]] = {
    ALL_NODES: {"use_sim_time"},
    # names owned by nodes/road_profile.py, plant.py, pi_controller.py, rms_metrics.py
    "road_profile": {"lookahead", "wait_subscribers", "exit_on_complete", "frame_id",
                     "sched_priority", "sched_slice_us", "max_clock_jump", "autostart"},
    "plant": {"commander_node",  # loop/commander.py
              "clock_every", "wait_state_subscribers", "wait_accel_subscribers",
              "wait_displacement_subscribers", "wait_pressure_subscribers",
              "wait_actuator_subscribers", "wait_valve_publishers",
              "wait_timeout", "stall_timeout", "stats_path", "frame_id", "sched_priority",
              "sched_slice_us", "answer_window", "settle_time", "max_abs_valve_voltage",
              "max_abs_road_height", "cpu_affinity", "cpu_wake_latency", "timer_slack_ns",
              "tick_spin_us", "autostart"},
    # the input guards (docs/HIL.md)
    "pi_controller": {"sched_priority", "sched_slice_us", "cpu_affinity", "cpu_wake_latency",
                      "timer_slack_ns", "stale_ticks",
                      "max_abs_accel", "failsafe_period", "wait_valve_subscribers", "start_timeout",
                      "idle_timeout", "actuator_pairing", "actuator_max_age_ticks", "autostart"},
    "rms_metrics": {"source", "summary_path", "label", "publish_period", "exit_on_complete",
                    "take_period",
                    "start_timeout", "idle_timeout"},
    # nodes/bag_recorder.py, bag_player.py
    "bag_recorder": {"output", "topics", "exclude", "exclude_regex", "include_hidden",
                     "discovery_period", "queue_depth", "chunk_size", "flush_period",
                     "compression", "custom_data", "poll_period", "drain_after",
                     "diagnostics_period"},
    "bag_player": {"bag", "rate", "topics", "remap", "start_offset", "loop", "clock",
                   "clock_frequency", "delay", "wait_for_subscribers", "wait_timeout",
                   "queue_depth", "allow_command_topics", "command_check_time"},
    # nodes/rig_adapter.py: si = sign * scale * raw[axis] + offset per signal
    "rig_adapter": {f"{signal}_{key}" for signal in ("accel", "pressure", "displacement",
                                                     "ride_height", "delta_p")
                    for key in ("scale", "offset", "sign", "axis")}
    - {"pressure_axis", "delta_p_axis"}
    | {"actuator_enabled", "piston_area", "travel_rate_time_constant"}  # actuator_state
    | {"displacement_enabled", "rebase_stamps", "stale_timeout", "frame_id", "start_timeout",
       "idle_timeout"}
    | {"valve_relay", "commander_node"}  # the valve relay's one commander (loop/commander.py)
    | {"autostart"},  # managed (nodes/lifecycle.py)
}


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ParameterError(f"config file {str(path)!r}: cannot read: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f"config file {str(path)!r}: not valid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ParameterError(f"config file {str(path)!r}: top level must be a mapping of nodes")
    return data


def split_sections(data: Mapping[str, Any], source: str = "config") -> dict[str, dict[str, Any]]:
    """node name -> its ros__parameters mapping, checked for layout."""
    sections: dict[str, dict[str, Any]] = {}
    for node, body in data.items():
        if not isinstance(body, dict) or set(body) != {"ros__parameters"}:
            raise ParameterError(
                f"{source}: section {node!r} must hold exactly one key 'ros__parameters'")
        params = body["ros__parameters"] or {}
        if not isinstance(params, dict):
            raise ParameterError(f"{source}: {node}.ros__parameters must be a mapping")
        name = str(node).lstrip("/") if node != ALL_NODES else ALL_NODES
        sections[name] = params
    return sections


def suite_config_from_mapping(data: Mapping[str, Any], source: str = "config") -> SuiteConfig:
    """Validate a parameter-file mapping into a SuiteConfig."""
    sections = split_sections(data, source)
    run_values: dict[str, Any] = {}
    groups: dict[str, Mapping[str, Any]] = {}
    run_keys = set(RunParams.__dataclass_fields__)
    for node, params in sections.items():
        if node not in NODE_PARAMETERS:
            raise ParameterError(
                f"{source}: unknown node section {node!r}; known: "
                f"{', '.join(sorted(NODE_PARAMETERS))}")
        for key, value in params.items():
            if key in GROUPS:
                owner = GROUPS[key][0]
                if node not in (owner, ALL_NODES):
                    raise ParameterError(
                        f"{source}: group {key!r} belongs in section {owner!r}, not {node!r}")
                if not isinstance(value, dict):
                    raise ParameterError(f"{source}: {node}.{key} must be a mapping")
                groups[key] = value
            elif key in run_keys:
                if node != ALL_NODES:
                    raise ParameterError(
                        f"{source}: {key!r} is a run setting; put it under '/**', not {node!r}")
                run_values[key] = value
            elif key not in NODE_PARAMETERS[node] | NODE_PARAMETERS[ALL_NODES]:
                raise ParameterError(f"{source}: {node}.{key}: unknown parameter")
    try:
        return SuiteConfig(
            run=RunParams.from_mapping(run_values),
            **{g: cls.from_mapping(groups.get(g)) for g, (_, cls) in GROUPS.items()},
        )
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None


def node_parameters(data: Mapping[str, Any], node: str) -> dict[str, Any]:
    """The node-level (non-model) parameters a file sets for `node`."""
    sections = split_sections(data)
    merged = dict(sections.get(ALL_NODES, {}))
    merged.update(sections.get(node, {}))
    return {k: v for k, v in merged.items() if k in NODE_PARAMETERS.get(node, set())}


def load_suite_config(path: str | Path) -> SuiteConfig:
    return suite_config_from_mapping(_read_yaml(Path(path)), source=str(path))


def load_yaml(path: str | Path) -> dict[str, Any]:
    return _read_yaml(Path(path))


def suite_config_to_mapping(cfg: SuiteConfig) -> dict[str, Any]:
    out: dict[str, Any] = {ALL_NODES: {"ros__parameters": cfg.run.to_mapping()}}
    for group, (node, _) in GROUPS.items():
        out.setdefault(node, {"ros__parameters": {}})
        out[node]["ros__parameters"][group] = getattr(cfg, group).to_mapping()
    out.setdefault("rms_metrics", {"ros__parameters": {}})
    return out


def _represent_float(dumper: yaml.SafeDumper, value: float) -> yaml.ScalarNode:
    if math.isinf(value):
        return dumper.represent_scalar("tag:yaml.org,2002:float", ".inf" if value > 0 else "-.inf")
    text = repr(value)
    if "." not in text and "e" not in text and "inf" not in text and "nan" not in text:
        text += ".0"  # stay a double for the ROS parameter parser
    return dumper.represent_scalar("tag:yaml.org,2002:float", text)


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(float, _represent_float)


def dump_suite_config(cfg: SuiteConfig, header: str = "") -> str:
    body = yaml.dump(suite_config_to_mapping(cfg), Dumper=_Dumper, sort_keys=False)
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return comment + body


def save_suite_config(cfg: SuiteConfig, path: str | Path, header: str = "") -> None:
    Path(path).write_text(dump_suite_config(cfg, header))
