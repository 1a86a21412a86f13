"""Ziegler-Nichols on the sampled loop, and why its classic Ti is detuned."""

from __future__ import annotations

import math

import pytest

from pneumatic_suspension_ros.model import SuiteConfig
from pneumatic_suspension_ros.model.paper import DEFAULT_KP, DEFAULT_TI, paper_suite_config
from pneumatic_suspension_ros.model.tuning import (
    loop_growth,
    oscillation_growth,
    tune_gains,
)


@pytest.fixture(scope="module")
def report():
    return tune_gains(paper_suite_config("random", "integrated"))


def test_critical_gain_separates_decay_from_growth(report) -> None:
    cfg = SuiteConfig()
    k_th = report.zn.k_th
    assert oscillation_growth(cfg, 0.9 * k_th)[0] < 1.0 < oscillation_growth(cfg, 1.1 * k_th)[0]
    # the simulated experiment agrees with the linearized sampled loop
    assert loop_growth(cfg, 0.95 * k_th, math.inf) < 1.0 < loop_growth(cfg, 1.05 * k_th, math.inf)
    # its oscillation: well below Nyquist but far above the body modes
    assert 100.0 < report.zn.ultimate_frequency < 250.0


def test_classic_pi_diverges_and_the_default_is_the_documented_detuning(report) -> None:
    assert report.zn.kp == pytest.approx(0.45 * report.zn.k_th)
    assert report.zn.Ti == pytest.approx(0.83 * report.zn.T_th)
    assert report.classic_growth > 1.0 and report.detuned
    assert loop_growth(SuiteConfig(), report.kp, report.min_stable_Ti * 0.9) > 1.0
    assert report.Ti == pytest.approx(2.0 * report.min_stable_Ti)
    # the shipped configs carry these gains (paper.py DEFAULT_KP / DEFAULT_TI)
    assert DEFAULT_KP == pytest.approx(report.kp, rel=2e-3)
    assert DEFAULT_TI == pytest.approx(report.Ti, rel=2e-3)
    assert loop_growth(SuiteConfig(), DEFAULT_KP, DEFAULT_TI) < 1.0
