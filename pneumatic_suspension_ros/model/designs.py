"""The laws this project ships, and the I-Pn variants `reproduce` puts beside the paper.

The skyhook gains were found offline (scripts/design_laws.py: Nelder-Mead on
the three paper roads for d = 0, a grid on 60 s of the random road for the
rig law) under margins on the linearized loop: gain margin >= 2 on the whole
law, stable at half gain, and for the rig law two extra ticks of delay (for
the d = 0 laws see COMFORT_D0, COMFORT_D0_10V and COMFORT_D0_LATE_SAFE). docs/CONTROL.md gives the equations, the sensors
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

#: best comfort law for the paper's same-tick timing (d = 0), searched unlimited with 20
#: RK4 sub-steps; it is also the best found at +-30 V (the valve then passes 2.94 m/s, about
#: Pn's 3.0 m/s peak travel rate on the random road). Gain margin >= 2 and stable at half
#: gain; d = 0 exists offline and in lockstep only, where no answer is ever late, so it is
#: not asked to survive an extra tick (it does not: see COMFORT_D0_LATE_SAFE). A P plus fast
#: I force loop (Ti_F 11 ms) on the skyhook target, with the travel-rate feedforward past
#: -1/kv (alpha = 1.49): the actuator cancels part of Pn's damper (docs/CONTROL.md)
COMFORT_D0 = ControllerParams(
    law="skyhook", sky_damping=918.2, velocity_leak=0.8717, force_gain=0.002057,
    travel_rate_gain=-15.25, height_gain=0.3804, height_Ti=0.5985, relative_damping=0.0775,
    force_Ti=0.01079, force_leak=0.5062)

#: best d = 0 comfort law under the margins of a default (gain margin >= 2 and one extra
#: tick of delay, tuning.MIN_EXTRA_TICKS): survives a late answer, at the cost of the
#: accelerations (docs/CONTROL.md: the bound on the actuator's damping)
COMFORT_D0_LATE_SAFE = ControllerParams(
    law="skyhook", sky_damping=3627.0, velocity_leak=2.302, force_gain=0.001223,
    travel_rate_gain=-7.053, height_gain=0.3808, height_Ti=4.769, relative_damping=-117.2,
    force_Ti=0.1065, force_leak=1.448)

#: best d = 0 comfort law at the rig's +-10 V (gain margin >= 2, stable at half gain; no
#: extra tick, as COMFORT_D0): scripts/design_laws.py comfort --limit 10 --cap 0.08, 180
#: Nelder-Mead evaluations from COMFORT_D0, then 170 from the best of those, 20 sub-steps.
#: The capped hinge stops the random road's accelerations (out of reach at +-10 V) from
#: outweighing the cells within reach. Wins 8 of 12 vs Pn at +-10 V with 20 and 100
#: sub-steps (every displacement and the sine's accelerations; thinnest: random RMS z1
#: 0.990), 9 at +-30 V and unlimited (the step's max acceleration too, 0.979); gain margin
#: 2.79. A firm skyhook on a barely leaky velocity estimate (c_sky 4 900 N*s/m, T_v 4 400 s),
#: a fast force integral (Ti_F 6.6 ms) and a fast ride-height integral (Ti_h 18 ms) trade
#: the random road's accelerations for its displacements (docs/CONTROL.md)
COMFORT_D0_10V = ControllerParams(
    law="skyhook", sky_damping=4911.0, velocity_leak=4351.0, force_gain=0.001335,
    travel_rate_gain=-11.11, height_gain=0.02251, height_Ti=0.01843, relative_damping=-643.6,
    force_Ti=0.006645, force_leak=0.4141)

#: the gain margin an independent search accepted ("thin": it found laws at ~1.3-1.5)
RELAXED_GAIN_MARGIN = 1.4

#: best d = 0 comfort law with gain margin >= 1.4 only (a 40 % gain error or one late
#: answer can make it diverge); for the comparison with that search, no default
COMFORT_D0_RELAXED = ControllerParams(
    law="skyhook", sky_damping=1975.0, velocity_leak=0.4207, force_gain=0.002629,
    travel_rate_gain=-14.2, height_gain=0.3267, height_Ti=1.234, relative_damping=304.5,
    force_Ti=0.1363, force_leak=0.3171)

#: the valve limits of reproduce's comfort rows: the rig's +-10 V, +-30 V and none
COMFORT_LIMITS = (RIG_VALVE_LIMIT, 3.0 * RIG_VALVE_LIMIT, math.inf)

#: RK4 sub-steps the laws that cancel the actuator's own flow (k_r past -1/kv, fast force
#: integral) are searched and reported with: with the default 4 their random and step
#: cells move by up to 19 %, from 20 to 100 by < 0.1 % (scripts/design_laws.py verify)
COMFORT_SUBSTEPS = 20

#: every d = 0 comfort design: (gains, least gain margin, extra ticks it must survive,
#: valve limit it was searched at); what scripts/design_laws.py verify checks
COMFORT_DESIGNS: dict[str, tuple[ControllerParams, float, int, float]] = {
    "COMFORT_D0": (COMFORT_D0, 2.0, 0, math.inf),
    "COMFORT_D0_LATE_SAFE": (COMFORT_D0_LATE_SAFE, 2.0, 1, math.inf),
    "COMFORT_D0_RELAXED": (COMFORT_D0_RELAXED, RELAXED_GAIN_MARGIN, 0, math.inf),
    "COMFORT_D0_10V": (COMFORT_D0_10V, 2.0, 0, RIG_VALVE_LIMIT),
}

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
    #: RK4 sub-steps per tick (0: the plant's default, 4)
    substeps: int = 0

    def config(self, case: str) -> SuiteConfig:
        cfg = paper_suite_config(case, "integrated")
        limits = {"u_min": -self.valve_limit, "u_max": self.valve_limit}
        return cfg.replace(run=cfg.run.replace(actuation_delay_ticks=self.delay_ticks,
                                               substeps=self.substeps),
                           controller=self.controller.replace(**limits))


def _limit_label(limit: float) -> str:
    return f"±{limit:g} V" if math.isfinite(limit) else "unlimited"


VARIANTS = tuple(
    Variant(f"{name}, d = {d}, {_limit_label(limit)}"
            + (f", {substeps} sub-steps" if substeps else ""), law, d, limit, substeps)
    for name, law, d, limits, substeps in (
        ("paper PI", PAPER_PI, 0, (RIG_VALVE_LIMIT, math.inf), 0),
        ("comfort", COMFORT_D0, 0, COMFORT_LIMITS, COMFORT_SUBSTEPS),
        ("comfort, ±10 V search", COMFORT_D0_10V, 0, COMFORT_LIMITS, COMFORT_SUBSTEPS),
        ("comfort, late-answer safe", COMFORT_D0_LATE_SAFE, 0, COMFORT_LIMITS, COMFORT_SUBSTEPS),
        (f"comfort, GM {RELAXED_GAIN_MARGIN:g} only", COMFORT_D0_RELAXED, 0, COMFORT_LIMITS,
         COMFORT_SUBSTEPS),
        ("robust PI", ROBUST_PI_D1, 1, (RIG_VALVE_LIMIT, math.inf), 0),
        ("ride-height PI", RIDE_HEIGHT_PI_D1, 1, (RIG_VALVE_LIMIT, math.inf), 0),
        ("skyhook rig", RIG_D1, 1, (RIG_VALVE_LIMIT, math.inf), 0))
    for limit in limits)


def variant_runs() -> dict[tuple[str, str], SuiteConfig]:
    """(case, variant label) -> config, for model.batch.run_batch."""
    return {(case, v.label): v.config(case) for v in VARIANTS for case in CASES}


def variant_ladders() -> list[list[tuple[tuple[str, str], SuiteConfig]]]:
    """variant_runs as model.batch.run_limit_ladders' ladders: per case, the variants
    that differ in their valve limit only, narrowest limit first."""
    groups: dict[tuple, list[Variant]] = {}
    for v in VARIANTS:
        groups.setdefault((v.controller, v.delay_ticks, v.substeps), []).append(v)
    return [[((case, v.label), v.config(case))
             for v in sorted(group, key=lambda v: v.valve_limit)]
            for group in groups.values() for case in CASES]


def wins(ours: Mapping[str, Mapping[str, float]],
         other: Mapping[str, Mapping[str, float]]) -> tuple[int, int]:
    """(cells where ours is lower, cells compared): max and RMS of z1 and z1'' per case."""
    cells = [(case, m) for case in CASES for m in PAPER_METRICS]
    return sum(ours[case][m] < other[case][m] for case, m in cells), len(cells)
