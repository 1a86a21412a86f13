"""Eq. 22 metrics, the extras, and the ISO 2631-1 Wk weighting."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from pneumatic_suspension_ros.model.metrics import RunningMetrics, wk_filter_sos

# ISO 2631-1:1997 Table 3, Wk weighting factors x 1000
ISO_WK = {0.5: 418, 1.0: 482, 2.0: 531, 4.0: 967, 5.0: 1039, 6.3: 1054, 8.0: 1036,
          10.0: 988, 16.0: 768, 20.0: 636, 31.5: 405, 40.0: 314}


def sample(t: float, z1: float, a1: float) -> dict[str, float]:
    return {"t": t, "sprung_displacement": z1, "sprung_accel": a1, "suspension_travel": 0.0,
            "tyre_force": 2.0, "actuator_force": -3.0, "valve_voltage": 0.0}


def test_max_and_rms_by_hand() -> None:
    m = RunningMetrics(1e-3)
    for k, (z, a) in enumerate([(0.01, 1.0), (-0.03, -2.0), (0.02, 2.0)]):
        m.update(sample(k * 1e-3, z, a))
    s = m.summary()
    assert s["samples"] == 3
    assert s["sprung_displacement_max_mm"] == pytest.approx(30.0)
    assert s["sprung_displacement_rms_mm"] == pytest.approx(1e3 * math.sqrt((1 + 9 + 4) * 1e-4 / 3))
    assert s["sprung_accel_max"] == 2.0 and s["sprung_accel_rms"] == pytest.approx(math.sqrt(3.0))
    assert s["dynamic_tyre_load_rms"] == pytest.approx(2.0)
    assert s["actuator_force_max"] == 3.0
    assert s["duration"] == pytest.approx(2e-3)


@pytest.mark.parametrize("freq, factor", ISO_WK.items())
def test_wk_weighting_matches_iso_2631_table(freq: float, factor: int) -> None:
    _, h = signal.sosfreqz(wk_filter_sos(1000.0), worN=[freq], fs=1000.0)
    assert abs(h[0]) * 1000 == pytest.approx(factor, rel=0.03)


def test_wk_rms_of_a_4hz_sine_streams_like_the_batch_filter() -> None:
    dt = 1e-3
    t = np.arange(0, 20, dt)
    a = np.sin(2 * np.pi * 4 * t)
    m = RunningMetrics(dt)
    for k in range(len(t)):
        m.update(sample(t[k], 0.0, a[k]))
    batch = signal.sosfilt(wk_filter_sos(1 / dt), a)
    assert m.summary()["sprung_accel_wk_rms"] == pytest.approx(np.sqrt(np.mean(batch**2)), rel=1e-9)
    assert m.summary()["sprung_accel_wk_rms"] == pytest.approx(0.967 / math.sqrt(2), rel=0.03)
