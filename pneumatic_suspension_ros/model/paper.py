"""The paper's Tables 3 and 4 (maximum and RMS values) and its road cases."""

from __future__ import annotations

from .params import RoadParams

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
