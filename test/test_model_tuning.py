"""Ziegler-Nichols on the sampled loop, and the margins of the laws on the linearized loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumatic_suspension_ros.model import ControllerParams, SuiteConfig, run_closed_loop
from pneumatic_suspension_ros.model.paper import DEFAULT_KP, DEFAULT_TI, paper_suite_config
from pneumatic_suspension_ros.model.params import RoadParams
from pneumatic_suspension_ros.model.tuning import (
    MIN_EXTRA_TICKS,
    MIN_GAIN_MARGIN,
    loop_growth,
    loop_margins,
    oscillation_growth,
    robust_pi,
    tune_gains,
)


def _delayed(cfg: SuiteConfig, d: int) -> SuiteConfig:
    return cfg.replace(run=cfg.run.replace(actuation_delay_ticks=d))


@pytest.fixture(scope="module")
def report():
    return tune_gains(paper_suite_config("random", "integrated"))


def test_critical_gain_separates_decay_from_growth(report) -> None:
    cfg = SuiteConfig()
    k_th = report.zn.k_th
    assert k_th == pytest.approx(1.703, rel=2e-3)
    assert oscillation_growth(cfg, 0.9 * k_th)[0] < 1.0 < oscillation_growth(cfg, 1.1 * k_th)[0]
    # the simulated experiment agrees with the linearized sampled loop
    assert loop_growth(cfg, 0.95 * k_th, math.inf) < 1.0 < loop_growth(cfg, 1.05 * k_th, math.inf)
    # ... and so does the gain margin of P-only control at k_th
    p_only = ControllerParams(kp=0.5 * k_th, Ti=math.inf)
    assert loop_margins(cfg, p_only).gain_margin == pytest.approx(2.0, rel=3e-3)
    # its oscillation: well below Nyquist but far above the body modes
    assert 100.0 < report.zn.ultimate_frequency < 250.0


def test_one_tick_of_delay_cuts_the_critical_gain_to_a_quarter() -> None:
    delayed = _delayed(SuiteConfig(), 1)
    zn = tune_gains(delayed).zn
    assert zn.k_th == pytest.approx(0.43, rel=0.02)
    assert 80.0 < zn.ultimate_frequency < 100.0
    assert oscillation_growth(delayed, 0.9 * zn.k_th)[0] < 1.0 < oscillation_growth(
        delayed, 1.1 * zn.k_th)[0]
    assert loop_growth(SuiteConfig(), 0.95 * zn.k_th, math.inf, delay=1) < 1.0 < loop_growth(
        SuiteConfig(), 1.05 * zn.k_th, math.inf, delay=1)


def test_the_linear_loop_predicts_the_simulated_decay() -> None:
    """The closed-loop poles are the loop's: a tiny kick decays at the rate of the slowest."""
    cfg = paper_suite_config("step", "integrated", Ti=0.0053)   # the classic ZN Ti
    cfg = cfg.replace(road=RoadParams(profile="step", amplitude=1e-5, start_time=0.0),
                      run=cfg.run.replace(duration=8.0))
    growth = loop_growth(cfg, cfg.controller.kp, cfg.controller.Ti)
    assert 0.998 < growth < 1.0          # stable, slowly: tau = -1 ms / ln|z| ~ 1 s
    a1 = run_closed_loop(cfg).series["sprung_accel"]
    # after the fast modes die, the envelope shrinks by |z|^1000 per second
    early, late = np.abs(a1[3000:4000]).max(), np.abs(a1[7000:8000]).max()
    assert late / early == pytest.approx(growth ** 4000, rel=0.25)


def test_the_papers_pi_has_gain_margin_two_but_no_delay_margin(report) -> None:
    assert report.zn.kp == pytest.approx(0.45 * report.zn.k_th)
    assert report.zn.Ti == pytest.approx(0.83 * report.zn.T_th)
    cfg = paper_suite_config("random", "integrated")
    assert (cfg.controller.kp, cfg.controller.Ti) == (DEFAULT_KP, DEFAULT_TI)
    paper = report.chosen
    assert paper.stable and paper.gain_margin > MIN_GAIN_MARGIN
    assert paper.extra_ticks_stable == 0            # one late answer: unstable
    assert not loop_margins(_delayed(cfg, 1)).stable


@pytest.mark.parametrize("d", [0, 1])
def test_robust_pi_meets_the_margins_it_claims(d: int) -> None:
    cfg = _delayed(paper_suite_config("random", "integrated"), d)
    params, margins = robust_pi(cfg)
    assert margins.meets(MIN_GAIN_MARGIN, MIN_EXTRA_TICKS)
    # claimed by the margins, checked on the poles: double gain and one tick more are stable
    assert loop_growth(cfg, 1.9 * params.kp, params.Ti, delay=d) < 1.0
    assert loop_growth(cfg, params.kp, params.Ti, delay=d + 1) < 1.0
    assert loop_growth(cfg, 2.5 * margins.gain_margin * params.kp, params.Ti, delay=d) > 1.0


def test_shipped_laws_meet_the_margins_they_are_documented_with() -> None:
    from pneumatic_suspension_ros.model.designs import COMFORT_DESIGNS, RIG_D1, ROBUST_PI_D1

    d1 = _delayed(paper_suite_config("random", "integrated"), 1)
    params, _ = robust_pi(d1)
    assert (params.kp, params.Ti) == (pytest.approx(ROBUST_PI_D1.kp, rel=1e-3),
                                      pytest.approx(ROBUST_PI_D1.Ti, rel=1e-3))
    rig = loop_margins(d1, RIG_D1)
    assert rig.stable and rig.gain_margin >= 1.99 and rig.extra_ticks_stable >= 2
    for name, (params, gain_margin, extra, _limit) in COMFORT_DESIGNS.items():
        d0 = loop_margins(paper_suite_config("random", "integrated"), params, delay=0)
        assert d0.stable and d0.gain_margin >= 0.995 * gain_margin, name
        assert d0.extra_ticks_stable >= extra, name
