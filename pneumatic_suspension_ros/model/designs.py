"""The laws this project ships, and the I-Pn variants `reproduce` puts beside the paper.

The skyhook gains were found offline (scripts/design_laws.py: Nelder-Mead on
the three paper roads for d = 0, a grid on 60 s of the random road for the
rig law) under the margins tuning.py demands: gain margin >= 2 on the whole
law and stability with extra ticks of delay (one for the d = 0 law, two for
the rig law). docs/CONTROL.md gives the equations, the sensors
and what the actuator cannot do.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from .paper import CASES, DEFAULT_KP, DEFAULT_TI, PAPER_METRICS, RIG_VALVE_LIMIT, paper_suite_config
from .params import ControllerParams, SuiteConfig

#: the paper's PI on sprung acceleration (eq. 20), as reproduce has always run it
PAPER_PI = ControllerParams(law="pi", kp=DEFAULT_KP, Ti=DEFAULT_TI)

#: best comfort law for the paper's same-tick timing (d = 0)
COMFORT_D0 = ControllerParams(
    law="skyhook", sky_damping=4109.9, velocity_leak=0.99949, force_gain=1.1118e-3,
    travel_rate_gain=-6.9175, height_gain=0.31835, height_Ti=4.6569)

#: the rig law: d = 1 (a digital controller's answer acts the next tick), +-10 V,
#: stable with two more ticks of delay
RIG_D1 = ControllerParams(
    law="skyhook", sky_damping=1500.0, velocity_leak=1.0, force_gain=4.7e-4,
    travel_rate_gain=-6.333, height_gain=15.0, height_Ti=3.0,
    u_min=-RIG_VALVE_LIMIT, u_max=RIG_VALVE_LIMIT)

#: the PI that `tune --delay 1` chooses: the largest kp, then the shortest Ti,
#: with gain margin >= 2 and one extra tick of delay (0.45 k_th, 10 lambda T_th
#: of the d = 1 experiment); what config/rig_default.yaml runs
ROBUST_PI_D1 = ControllerParams(law="pi", kp=0.1933, Ti=0.09009,
                                u_min=-RIG_VALVE_LIMIT, u_max=RIG_VALVE_LIMIT)

#: that PI plus a slow ride-height loop
RIDE_HEIGHT_PI_D1 = ROBUST_PI_D1.replace(law="pi_ride_height", height_gain=10.0, height_Ti=10.0)


@dataclass(frozen=True)
class Variant:
    """One I-Pn row of reproduce's law table: a law, a delay and a valve limit."""

    label: str
    controller: ControllerParams
    delay_ticks: int
    valve_limit: float

    def config(self, case: str) -> SuiteConfig:
        cfg = paper_suite_config(case, "integrated")
        limits = {"u_min": -self.valve_limit, "u_max": self.valve_limit}
        return cfg.replace(run=cfg.run.replace(actuation_delay_ticks=self.delay_ticks),
                           controller=self.controller.replace(**limits))


VARIANTS = tuple(
    Variant(f"{name}, d = {d}, {'±10 V' if math.isfinite(limit) else 'unlimited'}",
            law, d, limit)
    for name, law, d in (("paper PI", PAPER_PI, 0), ("comfort", COMFORT_D0, 0),
                         ("robust PI", ROBUST_PI_D1, 1), ("ride-height PI", RIDE_HEIGHT_PI_D1, 1),
                         ("skyhook rig", RIG_D1, 1))
    for limit in (RIG_VALVE_LIMIT, math.inf))


def variant_runs() -> dict[tuple[str, str], SuiteConfig]:
    """(case, variant label) -> config, for model.batch.run_batch."""
    return {(case, v.label): v.config(case) for v in VARIANTS for case in CASES}


def wins(ours: Mapping[str, Mapping[str, float]],
         other: Mapping[str, Mapping[str, float]]) -> tuple[int, int]:
    """(cells where ours is lower, cells compared): max and RMS of z1 and z1'' per case."""
    cells = [(case, m) for case in CASES for m in PAPER_METRICS]
    return sum(ours[case][m] < other[case][m] for case, m in cells), len(cells)
