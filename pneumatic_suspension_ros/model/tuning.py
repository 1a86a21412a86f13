"""Ziegler-Nichols second (ultimate-gain) method on the sampled closed loop (eq. 21).

With P-only control (Ti = inf, Td = 0) the gain is raised until the loop
oscillates steadily: that gain is k_th and the oscillation period T_th. The
experiment runs on the same 1 kHz sampled loop as the product (the plant with
ZOH valve voltage, the controller's one-sample answer), kicked by a small road
step, and finds k_th by bisection on the growth of the oscillation.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import signal

from .controller import PIDController
from .params import Configuration, ControllerParams, RoadParams, RunParams, SuiteConfig
from .plant import PlantDivergedError
from .simulate import build_plant

#: the classic PI values of eq. 21
DELTA_PI = 0.45
LAMBDA_PI = 0.83


@dataclass(frozen=True)
class ZieglerNicholsResult:
    k_th: float          # critical (ultimate) proportional gain, V/(m/s^2)
    T_th: float          # period of the sustained oscillation, s
    kp: float            # delta * k_th
    Ti: float            # lambda * T_th
    delta: float
    lam: float
    growth_at_k_th: float  # per-window amplitude ratio at k_th (1 = steady)

    @property
    def ultimate_frequency(self) -> float:
        return 1.0 / self.T_th

    def as_dict(self) -> dict[str, float]:
        return {**asdict(self), "ultimate_frequency": self.ultimate_frequency}


def oscillation_growth(cfg: SuiteConfig, kp: float, duration: float = 1.0,
                       kick: float = 1e-6, highpass_hz: float = 50.0) -> tuple[float, float]:
    """(amplitude ratio of the last to the first window, period) under P-only kp.

    The kick is tiny so the loop stays in its linear range while the ratio is
    measured. The high-pass removes what is not the loop's oscillation: the
    GENSYS air mass mode (24.9 Hz with the paper's numbers) has no damping at
    small amplitude (its damping is quadratic) and rings at any gain, and the
    actuator's leakage drifts slowly.
    """
    run = RunParams(configuration="integrated", duration=duration, dt=cfg.run.dt,
                    substeps=cfg.run.substeps)
    trial = cfg.replace(run=run)
    plant = build_plant(trial)
    ctrl = PIDController(ControllerParams(kp=kp, Ti=math.inf, Td=0.0), trial.run.dt)
    n = trial.n_steps
    accel = np.zeros(n)
    try:
        for k in range(n):
            s = plant.sample(kick)
            accel[k] = s.sprung_accel
            plant.step(ctrl.update(s.sprung_accel), kick)
    except PlantDivergedError:
        return math.inf, math.nan
    sos = signal.butter(4, highpass_hz, "highpass", fs=1.0 / trial.run.dt, output="sos")
    ringing = signal.sosfilt(sos, accel)[n // 5:]   # skip the filter's own transient
    w = len(ringing) // 8
    first = float(np.sqrt(np.mean(ringing[:w] ** 2)))
    last = float(np.sqrt(np.mean(ringing[-w:] ** 2)))
    ratio = last / first if first > 0 else 0.0
    return ratio, dominant_period(ringing[-4 * w:], trial.run.dt)


def dominant_period(x: np.ndarray, dt: float) -> float:
    """Period of the strongest spectral line (zero-padded FFT, parabolic peak)."""
    x = x - x.mean()
    nfft = 1 << (len(x) * 8 - 1).bit_length()
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x)), nfft))
    spec[0] = 0.0
    i = int(np.argmax(spec))
    if 0 < i < len(spec) - 1:
        a, b, c = spec[i - 1], spec[i], spec[i + 1]
        i = i + 0.5 * (a - c) / (a - 2 * b + c)
    freq = i / (nfft * dt)
    return 1.0 / freq if freq > 0 else math.nan


def ziegler_nichols(cfg: SuiteConfig | None = None, k_lo: float = 0.01, k_hi: float = 100.0,
                    iterations: int = 40, delta: float = DELTA_PI,
                    lam: float = LAMBDA_PI) -> ZieglerNicholsResult:
    """Bisect (in log kp) for the gain where the oscillation neither grows nor decays."""
    cfg = cfg or SuiteConfig(run=RunParams(configuration=Configuration.INTEGRATED.value),
                             road=RoadParams(profile="step", amplitude=1e-3, start_time=0.0))
    ratio_lo, _ = oscillation_growth(cfg, k_lo)
    ratio_hi, _ = oscillation_growth(cfg, k_hi)
    if not (ratio_lo < 1.0 <= ratio_hi):
        raise ValueError(f"no stability boundary between kp={k_lo!r} ({ratio_lo:.3g}) "
                         f"and kp={k_hi!r} ({ratio_hi:.3g})")
    for _ in range(iterations):
        mid = math.sqrt(k_lo * k_hi)
        ratio, _ = oscillation_growth(cfg, mid)
        if ratio < 1.0:
            k_lo = mid
        else:
            k_hi = mid
        if k_hi / k_lo < 1.0 + 1e-4:
            break
    k_th = math.sqrt(k_lo * k_hi)
    ratio, period = oscillation_growth(cfg, k_hi)
    return ZieglerNicholsResult(k_th=k_th, T_th=period, kp=delta * k_th, Ti=lam * period,
                                delta=delta, lam=lam, growth_at_k_th=ratio)
