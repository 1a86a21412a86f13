"""Road profiles: the paper's three cases and the ones users expect beyond it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from pneumatic_suspension_ros.model import ParameterError, RoadParams, make_road
from pneumatic_suspension_ros.model.road import ISO8608_GD_N0, iso8608_heights


def test_sine_is_the_papers_case_1() -> None:
    road = make_road(RoadParams(profile="sine"), 1e-3, 20.0)
    assert road.n_samples == 20001
    assert road.height_at(1571) == pytest.approx(0.05 * math.sin(1.571))


def test_random_is_held_uniform_seeded_and_reproducible() -> None:
    p = RoadParams(profile="random", seed=7)
    h = make_road(p, 1e-3, 10.0).heights()
    again = make_road(p, 1e-3, 10.0).heights()
    other = make_road(p.replace(seed=8), 1e-3, 10.0).heights()
    assert np.array_equal(h, again) and not np.array_equal(h, other)
    assert np.all(np.abs(h) <= 0.05)
    holds = h[:10000].reshape(100, 100)
    assert np.all(holds == holds[:, :1])          # constant within each 0.1 s
    assert len(np.unique(holds[:, 0])) == 100     # a new value each 0.1 s
    assert abs(holds[:, 0].mean()) < 0.01 and holds[:, 0].std() == pytest.approx(0.05 / 3**0.5, rel=0.2)


def test_step_and_bump() -> None:
    step = make_road(RoadParams(profile="step", start_time=0.5), 1e-3, 1.0)
    assert step.height_at(499) == 0.0 and step.height_at(500) == 0.05
    bump = make_road(RoadParams(profile="bump", amplitude=0.1, bump_length=1.0, speed=10.0,
                                start_time=0.2), 1e-3, 1.0)
    h = bump.heights()
    assert h[:200].max() == 0.0 and h[301:].max() == 0.0
    assert h.max() == pytest.approx(0.1) and int(np.argmax(h)) == 250


@pytest.mark.parametrize("road_class", ["A", "C", "E"])
def test_iso8608_spectrum_matches_its_class(road_class: str) -> None:
    speed, dt = 20.0, 1e-3
    h = make_road(RoadParams(profile="iso8608", iso_class=road_class, speed=speed, seed=3),
                  dt, 60.0).heights()
    # spatial PSD: displacement PSD in time divided by speed, frequency n = f / v
    f, p_time = signal.welch(h, fs=1 / dt, nperseg=2**15)
    n, gd = f / speed, p_time * speed
    band = (n > 0.05) & (n < 1.0)
    fitted = np.exp(np.mean(np.log(gd[band] * (n[band] / 0.1) ** 2)))
    assert fitted == pytest.approx(ISO8608_GD_N0[road_class], rel=0.35)
    assert h[0] == 0.0


def test_csv_profile_interpolates_and_rejects_bad_files(tmp_path: Path) -> None:
    good = tmp_path / "road.csv"
    good.write_text("time,height\n0,0\n1,0.1\n2,0.0\n")
    road = make_road(RoadParams(profile="csv", csv_path=str(good)), 1e-3, 2.0)
    assert road.height_at(500) == pytest.approx(0.05)
    assert road.height_at(5000) == 0.0  # held after the data
    for text, message in (("0,0\n0,1\n", "does not increase"), ("0,0\n1,abc\n", "line 2"),
                          ("0,0\n", "fewer than 2"), ("0,0\n1,nan\n", "non-finite")):
        bad = tmp_path / "bad.csv"
        bad.write_text(text)
        with pytest.raises(ParameterError, match=message):
            make_road(RoadParams(profile="csv", csv_path=str(bad)), 1e-3, 1.0)
    with pytest.raises(ParameterError, match="cannot read"):
        make_road(RoadParams(profile="csv", csv_path=str(tmp_path / "none.csv")), 1e-3, 1.0)


@pytest.mark.parametrize(("road_class", "speed", "n", "seed"),
                         [("A", 20.0, 3001, 3), ("E", 5.0, 257, 1), ("H", 30.0, 256, 7)])
def test_iso8608_blocks_equal_the_direct_sum_of_cosines(road_class, speed, n, seed) -> None:
    """The block product is only a faster way to the standard's sum of cosines."""
    got = iso8608_heights(road_class, speed, 1e-3, n, seed)
    n_lo, n_hi, bands = 0.011, 2.83, 2000
    dn = (n_hi - n_lo) / bands
    spatial = n_lo + dn * (np.arange(bands) + 0.5)
    amplitude = np.sqrt(2.0 * ISO8608_GD_N0[road_class] * (spatial / 0.1) ** -2.0 * dn)
    phase = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, bands)
    x = speed * 1e-3 * np.arange(n)
    direct = (amplitude * np.cos(2 * np.pi * spatial * x[:, None] + phase)).sum(1)
    assert got.shape == (n,)
    np.testing.assert_allclose(got, direct - direct[0], rtol=0, atol=1e-12)
