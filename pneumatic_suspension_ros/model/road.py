"""Road heights under the tyre, as functions of the sample index k (t = k*dt).

The paper's three cases (sine, held uniform random, step) as MODEL.md infers
them, plus what vehicle-dynamics users expect: a single bump, ISO 8608 random
roads and a measured profile from CSV. Every profile is precomputed or
closed-form so that the road node and the offline runner return bit-identical
heights for the same k.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from .params import ParameterError, RoadParams

#: ISO 8608 Table: geometric mean of Gd(n0) per class, m^3, at n0 = 0.1 cycles/m.
ISO8608_GD_N0 = {
    "A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6,
    "E": 4096e-6, "F": 16384e-6, "G": 65536e-6, "H": 262144e-6,
}
ISO8608_N0 = 0.1  # reference spatial frequency, cycles/m


class RoadProfile:
    """h(t) sampled at the controller rate."""

    def __init__(self, params: RoadParams, dt: float, duration: float) -> None:
        self.params = params
        self.dt = dt
        self.duration = duration
        self.n_samples = int(round(duration / dt)) + 1
        self._table: np.ndarray | None = None
        p = params
        if p.profile == "random":
            rng = np.random.default_rng(int(p.seed))
            n_holds = int(math.ceil(duration / p.hold_period)) + 2
            self._holds = rng.uniform(-p.amplitude, p.amplitude, n_holds)
        elif p.profile == "iso8608":
            self._table = iso8608_heights(p.iso_class, p.speed, dt, self.n_samples, int(p.seed))
        elif p.profile == "csv":
            self._csv_t, self._csv_h = read_profile_csv(Path(p.csv_path))

    def height_at(self, k: int) -> float:
        """h at sample k; beyond the profile's data the last value is held."""
        p = self.params
        t = k * self.dt
        if p.profile == "sine":
            return p.amplitude * math.sin(p.frequency * t)
        if p.profile == "random":
            # index of the hold interval, robust to t/period landing a hair below an integer
            i = int(math.floor(t / p.hold_period + 1e-9))
            return float(self._holds[min(i, len(self._holds) - 1)])
        if p.profile == "step":
            return p.amplitude if t >= p.start_time - 1e-12 else 0.0
        if p.profile == "bump":
            # one-period (1 - cos) bump of length bump_length crossed at speed
            width = p.bump_length / p.speed
            tau = t - p.start_time
            if 0.0 <= tau <= width:
                return 0.5 * p.amplitude * (1.0 - math.cos(2.0 * math.pi * tau / width))
            return 0.0
        if p.profile == "iso8608":
            assert self._table is not None
            return float(self._table[min(k, len(self._table) - 1)])
        if p.profile == "csv":
            return float(np.interp(t, self._csv_t, self._csv_h))
        raise ParameterError(f"road.profile: {p.profile!r} is unknown")  # pragma: no cover

    def heights(self, n: int | None = None) -> np.ndarray:
        n = self.n_samples if n is None else n
        return np.array([self.height_at(k) for k in range(n)])


def make_road(params: RoadParams, dt: float, duration: float) -> RoadProfile:
    return RoadProfile(params, dt, duration)


def iso8608_heights(road_class: str, speed: float, dt: float, n: int, seed: int) -> np.ndarray:
    """ISO 8608 random road at `speed`, by summing cosines over spatial frequency.

    Gd(n) = Gd(n0) (n/n0)^-2 over 0.011..2.83 cycles/m (the standard's band),
    random phases from `seed`; the result is sampled in time at dt.
    Why blocks: h[qB + r] = Re sum_j (A_j e^{i(w_j qB + phi_j)}) e^{i w_j r}, one
    matrix product per block row instead of n x 2000 cosines (60 s: 3.6 s ->
    0.05 s; the two sums agree to 1e-14 m).
    """
    if road_class not in ISO8608_GD_N0:
        raise ParameterError(f"road.iso_class: {road_class!r} is not one of A..H")
    n_lo, n_hi, n_bands = 0.011, 2.83, 2000
    dn = (n_hi - n_lo) / n_bands
    spatial = n_lo + dn * (np.arange(n_bands) + 0.5)
    gd = ISO8608_GD_N0[road_class] * (spatial / ISO8608_N0) ** -2.0
    amplitude = np.sqrt(2.0 * gd * dn)
    phase = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, n_bands)
    omega = 2.0 * np.pi * spatial * speed * dt   # rad per sample
    block, rows = 256, 256                       # a (rows, bands) complex temporary: 8 MB
    within = np.exp(1j * np.outer(omega, np.arange(block)))   # (bands, block)
    blocks = -(-n // block)
    heights = np.zeros(blocks * block)
    for q0 in range(0, blocks, rows):
        q = np.arange(q0, min(q0 + rows, blocks))
        lead = amplitude * np.exp(1j * (np.outer(q * block, omega) + phase))
        heights[q0 * block:(q[-1] + 1) * block] = (lead @ within).real.ravel()
    heights = heights[:n]
    return heights - heights[0]  # start level, so the run starts at rest


def read_profile_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Columns time [s], height [m]; a header line is allowed; time strictly increasing."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f"road.csv_path: cannot read {str(path)!r}: {exc.strerror}") from None
    times: list[float] = []
    heights: list[float] = []
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or row[0].strip().startswith("#"):
            continue
        try:
            t, h = float(row[0]), float(row[1])
        except (ValueError, IndexError):
            if lineno == 1 and not times:
                continue  # header
            raise ParameterError(
                f"road.csv_path: {str(path)!r} line {lineno}: {','.join(row)!r} "
                "is not 'time,height'") from None
        if not (math.isfinite(t) and math.isfinite(h)):
            raise ParameterError(f"road.csv_path: {str(path)!r} line {lineno}: non-finite value")
        if times and t <= times[-1]:
            raise ParameterError(
                f"road.csv_path: {str(path)!r} line {lineno}: time {t!r} does not increase")
        times.append(t)
        heights.append(h)
    if len(times) < 2:
        raise ParameterError(f"road.csv_path: {str(path)!r} has fewer than 2 samples")
    return np.array(times), np.array(heights)
