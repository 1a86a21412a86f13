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
from scipy import linalg, signal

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
    return float(1.0 / freq) if freq > 0 else math.nan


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
    period = float(period)
    return ZieglerNicholsResult(k_th=k_th, T_th=period, kp=delta * k_th, Ti=lam * period,
                                delta=delta, lam=lam, growth_at_k_th=ratio)


# -- linear analysis of the sampled loop (why the classic Ti is unusable) -------

def linearize(cfg: SuiteConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the plant about rest: x' = A x + B u, sprung_accel = C x.

    Central differences with per-state steps sized to each state's scale.
    """
    plant = build_plant(cfg.replace(run=cfg.run.replace(configuration="integrated")))
    steps = np.array([1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1.0, 1e-9])
    x0 = np.zeros(8)
    a = np.zeros((8, 8))
    for j in range(8):
        e = np.zeros(8)
        e[j] = steps[j]
        a[:, j] = (np.array(plant.derivatives(x0 + e, 0.0, 0.0))
                   - np.array(plant.derivatives(x0 - e, 0.0, 0.0))) / (2 * steps[j])
    du = 1e-3
    b = (np.array(plant.derivatives(x0, du, 0.0))
         - np.array(plant.derivatives(x0, -du, 0.0))) / (2 * du)
    return a, b, a[1, :].copy()


def closed_loop_poles(cfg: SuiteConfig, kp: float, Ti: float) -> np.ndarray:
    """Poles of the linearized 1 kHz loop (ZOH plant + the PI of controller.py).

    The PI's integral state I_k = I_{k-1} + e_k dt and u_k = kp (e_k + I_k / Ti)
    with e_k = -C x_k, so the loop is x_{k+1} = Ad x_k + Bd u_k closed over (x, I).
    """
    a, b, c = linearize(cfg)
    dt = cfg.run.dt
    m = np.zeros((9, 9))
    m[:8, :8], m[:8, 8] = a * dt, b * dt
    e = linalg.expm(m)
    ad, bd = e[:8, :8], e[:8, 8]
    inv_ti = 0.0 if math.isinf(Ti) else 1.0 / Ti
    loop = np.zeros((9, 9))
    loop[:8, :8] = ad - np.outer(bd, kp * (1.0 + dt * inv_ti) * c)
    loop[:8, 8] = -bd * kp * inv_ti
    loop[8, :8] = -c * dt
    loop[8, 8] = 1.0
    return np.linalg.eigvals(loop)


def loop_growth(cfg: SuiteConfig, kp: float, Ti: float, tol: float = 1e-6) -> float:
    """Largest pole magnitude, leaving out poles on the unit circle to within tol
    (the undamped GENSYS air-mass pair and the DC pole no feedback of sprung
    acceleration moves): above 1 the loop diverges."""
    poles = closed_loop_poles(cfg, kp, Ti)
    moving = poles[np.abs(np.abs(poles) - 1.0) > tol]
    return float(np.max(np.abs(moving))) if moving.size else 1.0


def min_stable_Ti(cfg: SuiteConfig, kp: float, lo: float = 1e-4, hi: float = 100.0) -> float:
    """Smallest integral time at which the linearized loop does not diverge."""
    if loop_growth(cfg, kp, hi) > 1.0:
        raise ValueError(f"kp={kp!r} is unstable even with Ti={hi!r} s")
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if loop_growth(cfg, kp, mid) > 1.0:
            lo = mid
        else:
            hi = mid
    return hi


@dataclass(frozen=True)
class TuningReport:
    """The ZN experiment, whether its classic PI is usable, and the gains chosen."""

    zn: ZieglerNicholsResult
    classic_growth: float     # largest linearized pole magnitude with the classic PI
    min_stable_Ti: float      # at kp = delta * k_th
    kp: float                 # the chosen gains
    Ti: float
    detuned: bool
    ti_margin: float

    def as_dict(self) -> dict[str, object]:
        return {"ziegler_nichols": self.zn.as_dict(), "classic_growth": self.classic_growth,
                "min_stable_Ti": self.min_stable_Ti, "kp": self.kp, "Ti": self.Ti,
                "detuned": self.detuned, "ti_margin": self.ti_margin}


def tune_gains(cfg: SuiteConfig | None = None, ti_margin: float = 2.0) -> TuningReport:
    """ZN second method; where its Ti makes the loop diverge, Ti = margin * the stability limit.

    The classic lambda = 0.83 assumes a plant like a lag chain. Here the valve
    feeds an integrating pressure, so the integral of sprung acceleration
    closes a loop on a plant that already integrates, and a Ti of a few
    ultimate periods gives a slowly diverging real pole.
    """
    cfg = cfg or SuiteConfig(run=RunParams(configuration="integrated"))
    zn = ziegler_nichols(cfg)
    growth = loop_growth(cfg, zn.kp, zn.Ti)
    ti_min = min_stable_Ti(cfg, zn.kp)
    detuned = growth > 1.0
    ti = ti_margin * ti_min if detuned else zn.Ti
    return TuningReport(zn=zn, classic_growth=growth, min_stable_Ti=ti_min, kp=zn.kp, Ti=ti,
                        detuned=detuned, ti_margin=ti_margin)
