"""Run metrics: paper eq. 22 (max and RMS) plus the extras users expect.

RunningMetrics is incremental so the metrics node and the offline runner, fed
the same samples in the same order, agree to the last bit. The ISO 2631-1 Wk
weighting is a streaming IIR (bilinear transform of the standard's analogue
filter) for the same reason.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

from .plant import PlantSample

#: the quantities tracked: summary key prefix -> PlantSample field
TRACKED = {
    "sprung_displacement": "sprung_displacement",
    "sprung_accel": "sprung_accel",
    "suspension_travel": "suspension_travel",
    "dynamic_tyre_load": "tyre_force",
    "actuator_force": "actuator_force",
    "valve_voltage": "valve_voltage",
}


def wk_filter_sos(fs: float) -> np.ndarray:
    """ISO 2631-1:1997 Annex A Wk weighting (band limit, a-v transition, step), as SOS."""
    f1, f2, f3, f4, f5, f6 = 0.4, 100.0, 12.5, 12.5, 2.37, 3.35
    q4, q5, q6 = 0.63, 0.91, 0.91
    w = [2 * math.pi * f for f in (f1, f2, f3, f4, f5, f6)]
    w1, w2, w3, w4, w5, w6 = w
    # Hh: 2nd-order high-pass at f1, Hl: 2nd-order low-pass at f2 (Butterworth Q = 1/sqrt2)
    qb = 1 / math.sqrt(2)
    num_h, den_h = [1, 0, 0], [1, w1 / qb, w1**2]
    num_l, den_l = [w2**2], [1, w2 / qb, w2**2]
    # Ht: acceleration-velocity transition (unit gain at DC); Hs: upward step,
    # gain (f5/f6)^2 ~ 0.5 at DC rising to 1, which puts Wk(1 Hz) at the
    # standard's 0.482 (Table 3; test/test_model_metrics.py checks the table)
    num_t, den_t = [w4**2 / w3, w4**2], [1, w4 / q4, w4**2]
    num_s, den_s = [1, w5 / q5, w5**2], [1, w6 / q6, w6**2]
    num = np.polymul(np.polymul(num_h, num_l), np.polymul(num_t, num_s))
    den = np.polymul(np.polymul(den_h, den_l), np.polymul(den_t, den_s))
    # scipy.signal costs 0.7 s to import: every node process pays it at start-up
    # unless it is imported only where the weighting filter is designed
    from scipy import signal

    z, p, k = signal.tf2zpk(num, den)
    zd, pd, kd = signal.bilinear_zpk(z, p, k, fs)
    return signal.zpk2sos(zd, pd, kd)


class StreamingSos:
    """Direct-form II transposed biquad cascade, one sample at a time."""

    def __init__(self, sos: np.ndarray) -> None:
        self.sections = [tuple(float(c) for c in row) for row in sos]
        self.state = [[0.0, 0.0] for _ in self.sections]

    def __call__(self, x: float) -> float:
        for (b0, b1, b2, _a0, a1, a2), s in zip(self.sections, self.state):
            y = b0 * x + s[0]
            s[0] = b1 * x - a1 * y + s[1]
            s[1] = b2 * x - a2 * y
            x = y
        return x


class RunningMetrics:
    """Max |x| and RMS sqrt(mean(x^2)) of each tracked quantity, plus Wk RMS."""

    def __init__(self, dt: float = 1e-3) -> None:
        self.dt = dt
        self.count = 0
        self.sum_sq = dict.fromkeys(TRACKED, 0.0)
        self.max_abs = dict.fromkeys(TRACKED, 0.0)
        self._wk = StreamingSos(wk_filter_sos(1.0 / dt))
        self.wk_sum_sq = 0.0
        self.first_t: float | None = None
        self.last_t: float | None = None

    def update(self, sample: PlantSample | Mapping[str, float]) -> None:
        get = sample.get if isinstance(sample, Mapping) else sample.__getattribute__
        for key, name in TRACKED.items():
            value = float(get(name))
            self.sum_sq[key] += value * value
            if abs(value) > self.max_abs[key]:
                self.max_abs[key] = abs(value)
        weighted = self._wk(float(get("sprung_accel")))
        self.wk_sum_sq += weighted * weighted
        t = float(get("t"))
        if self.first_t is None:
            self.first_t = t
        self.last_t = t
        self.count += 1

    def update_many(self, samples: Iterable[PlantSample | Mapping[str, float]]) -> None:
        for s in samples:
            self.update(s)

    def summary(self) -> dict[str, float]:
        """Flat dict, SI units; displacement also in mm as the paper prints it."""
        n = max(self.count, 1)
        out: dict[str, float] = {"samples": float(self.count)}
        for key in TRACKED:
            out[f"{key}_max"] = self.max_abs[key]
            out[f"{key}_rms"] = math.sqrt(self.sum_sq[key] / n)
        out["sprung_displacement_max_mm"] = 1e3 * out["sprung_displacement_max"]
        out["sprung_displacement_rms_mm"] = 1e3 * out["sprung_displacement_rms"]
        out["sprung_accel_wk_rms"] = math.sqrt(self.wk_sum_sq / n)
        out["duration"] = 0.0 if self.first_t is None else self.last_t - self.first_t
        return out


PAPER_KEYS = (
    ("sprung_displacement_max_mm", "max |z1| [mm]"),
    ("sprung_accel_max", "max |z1''| [m/s^2]"),
    ("sprung_displacement_rms_mm", "RMS z1 [mm]"),
    ("sprung_accel_rms", "RMS z1'' [m/s^2]"),
    ("suspension_travel_max", "max |z2-z1| [m]"),
    ("dynamic_tyre_load_rms", "RMS tyre load [N]"),
    ("actuator_force_rms", "RMS F_A [N]"),
    ("sprung_accel_wk_rms", "Wk RMS z1'' [m/s^2]"),
)


def format_table(rows: Mapping[str, Mapping[str, float]]) -> str:
    """Markdown table, one row per run label, the paper's columns first."""
    header = "| run | " + " | ".join(label for _, label in PAPER_KEYS) + " |"
    lines = [header, "|---" * (len(PAPER_KEYS) + 1) + "|"]
    for name, m in rows.items():
        cells = " | ".join(f"{m.get(key, math.nan):.4g}" for key, _ in PAPER_KEYS)
        lines.append(f"| {name} | {cells} |")
    return "\n".join(lines)
