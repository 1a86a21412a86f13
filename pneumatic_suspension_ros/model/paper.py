"""The paper's Tables 3 and 4 (maximum and RMS values) and its road cases."""

from __future__ import annotations

import math

from .params import (
    Configuration,
    ControllerParams,
    ParameterError,
    RoadParams,
    RunParams,
    SuiteConfig,
)

CASES = ("sine", "random", "step")
CONFIGS = ("passive", "pneumatic", "integrated")

#: MODEL.md "Road excitations": the three cases as inferred from the paper.
CASE_ROADS = {
    "sine": (RoadParams(profile="sine", amplitude=0.05, frequency=1.0), 20.0),
    "random": (RoadParams(profile="random", amplitude=0.05, hold_period=0.1, seed=1), 10.0),
    "step": (RoadParams(profile="step", amplitude=0.05, start_time=0.5), 1.0),
}

#: (case, configuration) -> {metric key: paper value}; displacement in mm
PAPER = {
    ("sine", "passive"): (50.10, 0.44, 34.69, 0.052),
    ("sine", "pneumatic"): (49.91, 0.37, 34.63, 0.043),
    ("sine", "integrated"): (27.55, 0.22, 20.79, 0.025),
    ("random", "passive"): (70.12, 25.51, 30.70, 6.53),
    ("random", "pneumatic"): (39.70, 23.12, 17.06, 6.18),
    ("random", "integrated"): (26.31, 15.72, 12.56, 3.78),
    ("step", "passive"): (73.42, 13.63, 32.30, 2.40),
    ("step", "pneumatic"): (49.53, 12.52, 28.89, 2.15),
    ("step", "integrated"): (32.82, 7.81, 18.83, 1.46),
}

PAPER_METRICS = ("sprung_displacement_max_mm", "sprung_accel_max",
                 "sprung_displacement_rms_mm", "sprung_accel_rms")


def paper_value(case: str, configuration: str, metric: str) -> float:
    return PAPER[(case, configuration)][PAPER_METRICS.index(metric)]


#: The paper configuration's PI: kp = 0.45 k_th of the Ziegler-Nichols
#: experiment on the sampled loop at d = 0 (k_th = 1.703 V/(m/s^2), T_th =
#: 6.40 ms); Ti = 0.1499 s, not the classic 0.83 T_th = 5.3 ms (stable but with
#: gain margin 1.23). Kept fixed so the paper's tables do not move; its margins
#: (gain 2.18, half a tick of delay) are in docs/CONTROL.md and
#: test/test_model_tuning.py.
DEFAULT_KP = 0.7665
DEFAULT_TI = 0.1499

#: Valve limit of configs meant for a rig (MODEL.md: paper configs have none).
RIG_VALVE_LIMIT = 10.0


def paper_suite_config(case: str, configuration: str, *, kp: float = DEFAULT_KP,
                       Ti: float = DEFAULT_TI, valve_limit: float = math.inf,
                       mode: str = "lockstep") -> SuiteConfig:
    """The SuiteConfig of one paper run (case x configuration)."""
    if case not in CASE_ROADS:
        raise ParameterError(f"case: {case!r} is not one of {', '.join(CASES)}")
    road, duration = CASE_ROADS[case]
    return SuiteConfig(
        run=RunParams(configuration=Configuration.parse(configuration).value,
                      duration=duration, mode=mode),
        road=road,
        controller=ControllerParams(kp=kp, Ti=Ti, u_min=-valve_limit, u_max=valve_limit),
    )


def paper_runs() -> dict[tuple[str, str], SuiteConfig]:
    """The runs behind `reproduce`'s tables: (case, configuration) -> config, in table order."""
    return {(case, c): paper_suite_config(case, c) for case in CASES for c in CONFIGS}


CASE_NUMBERS = {"1": "sine", "2": "random", "3": "step"}


def case_name(case: str) -> str:
    """'1' / 'case1' / 'sine' -> 'sine'."""
    key = case.lower().removeprefix("case")
    name = CASE_NUMBERS.get(key, key)
    if name not in CASES:
        raise ParameterError(f"case: {case!r} is not one of 1, 2, 3, {', '.join(CASES)}")
    return name


def config_file_name(case: str, configuration: str) -> str:
    number = {v: k for k, v in CASE_NUMBERS.items()}[case]
    return f"case{number}_{case}_{configuration}.yaml"
