"""Ziegler-Nichols second (ultimate-gain) method on the sampled closed loop (eq. 21).

With P-only control (Ti = inf, Td = 0) the gain is raised until the loop
oscillates steadily: that gain is k_th and the oscillation period T_th. The
experiment runs on the same 1 kHz sampled loop as the product (the plant with
ZOH valve voltage, the controller's answer applied d ticks later), kicked by a
small road step, and finds k_th by bisection on the growth of the oscillation.

The second half linearizes the loop of any law of model/laws.py and gives its
gain, phase and delay margins and closed-loop poles (`loop_margins`).
"""

from __future__ import annotations

import math
from collections import deque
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
                    substeps=cfg.run.substeps, actuation_delay_ticks=cfg.run.delay_ticks)
    trial = cfg.replace(run=run)
    plant = build_plant(trial)
    ctrl = PIDController(ControllerParams(kp=kp, Ti=math.inf, Td=0.0), trial.run.dt)
    n = trial.n_steps
    accel = np.zeros(n)
    pending = deque([0.0] * run.delay_ticks)
    try:
        for k in range(n):
            s = plant.sample(kick)
            accel[k] = s.sprung_accel
            pending.append(ctrl.update(s.sprung_accel))
            plant.step(pending.popleft(), kick)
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


@dataclass(frozen=True)
class SubstepCheck:
    """The ZN growth ratio at a gain with the default sub-steps and with `factor` x as many."""

    substeps: int
    coarse: float
    fine: float

    @property
    def change(self) -> float:
        return abs(self.coarse / self.fine - 1.0)


def substep_check(cfg: SuiteConfig, kp: float, factor: int = 5) -> SubstepCheck:
    """Is the experiment converged in the RK4 sub-steps at the gain it uses?

    The gains move the valve, and a wide-open valve makes the actuator's flow
    law stiff, so convergence at the paper's gains says nothing about others.
    """
    from .plant import DEFAULT_SUBSTEPS

    n = int(cfg.run.substeps) or DEFAULT_SUBSTEPS[Configuration.INTEGRATED]
    fine = cfg.replace(run=cfg.run.replace(substeps=factor * n))
    return SubstepCheck(n, oscillation_growth(cfg, kp)[0], oscillation_growth(fine, kp)[0])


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


def closed_loop_poles(cfg: SuiteConfig, kp: float, Ti: float, delay: int = 0) -> np.ndarray:
    """Poles of the linearized 1 kHz loop (ZOH plant + the PI of controller.py) at delay d."""
    params = ControllerParams(kp=kp, Ti=Ti)
    return np.linalg.eigvals(loop_model(cfg, params).closed_loop(delay))


def loop_growth(cfg: SuiteConfig, kp: float, Ti: float, tol: float = 1e-6,
                delay: int = 0) -> float:
    """Largest pole magnitude, leaving out poles on the unit circle to within tol
    (the undamped GENSYS air-mass pair and the DC pole no feedback of sprung
    acceleration moves): above 1 the loop diverges."""
    return spectral_growth(loop_model(cfg, ControllerParams(kp=kp, Ti=Ti)).closed_loop(delay), tol)


@dataclass(frozen=True)
class TuningReport:
    """The ZN experiment at delay d, the classic PI's margins and the chosen law's."""

    zn: ZieglerNicholsResult
    delay_ticks: int
    classic: LoopMargins        # kp = delta k_th, Ti = lambda T_th
    chosen: LoopMargins         # cfg.controller (its law and gains)
    law: str

    def as_dict(self) -> dict[str, object]:
        return {"ziegler_nichols": self.zn.as_dict(), "delay_ticks": self.delay_ticks,
                "classic": self.classic.as_dict(), "law": self.law,
                "chosen": self.chosen.as_dict()}


def tune_gains(cfg: SuiteConfig | None = None) -> TuningReport:
    """ZN second method on the sampled loop at cfg's delay, with the margins of
    the classic PI and of the configured law on the linearized loop."""
    cfg = cfg or SuiteConfig(run=RunParams(configuration="integrated"))
    zn = ziegler_nichols(cfg)
    classic = loop_margins(cfg, ControllerParams(kp=zn.kp, Ti=zn.Ti))
    return TuningReport(zn=zn, delay_ticks=cfg.run.delay_ticks, classic=classic,
                        chosen=loop_margins(cfg), law=cfg.controller.law)


# -- margins of any law on the linearized sampled loop, with the delay d ---------

#: rows of the sensor matrix, in model.laws.SENSORS order
_TRAVEL_ROWS = ((2, 1.0), (0, -1.0))          # s = z2 - z1
_TRAVEL_RATE_ROWS = ((3, 1.0), (1, -1.0))     # s' = z2' - z1'


def sensor_matrix(cfg: SuiteConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, Cy) of the linearized plant with y = (a, s, s', F_A) = Cy x."""
    a, b, accel_row = linearize(cfg)
    cy = np.zeros((4, 8))
    cy[0] = accel_row
    for j, sign in _TRAVEL_ROWS:
        cy[1, j] = sign
    for j, sign in _TRAVEL_RATE_ROWS:
        cy[2, j] = sign
    cy[3, 6] = cfg.actuator.Sp
    return a, b, cy


def discretize(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretization (the plant holds u over the tick)."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n], m[:n, n] = a * dt, b * dt
    e = linalg.expm(m)
    return e[:n, :n], e[:n, n]


@dataclass(frozen=True)
class LoopModel:
    """The linearized 1 kHz loop of one law: plant (ad, bd, cy) and law (ac, bc, cc, dc)."""

    ad: np.ndarray
    bd: np.ndarray
    cy: np.ndarray
    ac: np.ndarray
    bc: np.ndarray
    cc: np.ndarray
    dc: np.ndarray
    dt: float

    def closed_loop(self, delay: int, gain: float = 1.0, frac: float = 0.0) -> np.ndarray:
        """x_{k+1} of (plant x_k, law x_{k-1}, u_{k-1} .. u_{k-D}) with the law scaled by gain.

        u_k = g (Cc xc_{k-1} + Dc Cy x_k); the plant holds over tick k the blend
        (1 - frac) u_{k-d} + frac u_{k-d-1}: frac in [0, 1) is a fractional
        tick of extra delay (linear interpolation between whole ticks).
        """
        n, nc = self.ad.shape[0], self.ac.shape[0]
        depth = delay + (1 if frac > 0.0 else 0)
        size = n + nc + depth
        m = np.zeros((size, size))
        u_row = np.zeros(size)
        u_row[:n] = gain * (self.dc @ self.cy)[0]
        u_row[n:n + nc] = gain * self.cc[0]
        m[:n, :n] = self.ad
        for lag, weight in ((delay, 1.0 - frac), (delay + 1, frac)):
            if weight == 0.0 or lag > depth:
                continue
            if lag == 0:
                m[:n] += weight * np.outer(self.bd, u_row)
            else:
                m[:n, n + nc + lag - 1] += weight * self.bd
        if depth:
            m[n + nc] = u_row
            for i in range(1, depth):
                m[n + nc + i, n + nc + i - 1] = 1.0
        m[n:n + nc, :n] = self.bc @ self.cy
        m[n:n + nc, n:n + nc] = self.ac
        return m

    def loop_gain(self, omega: np.ndarray, delay: int) -> np.ndarray:
        """L(e^{jwT}) = -K(z) P(z) z^-d: the return ratio with the loop broken at u."""
        z = np.exp(1j * omega * self.dt)
        n, nc = self.ad.shape[0], self.ac.shape[0]
        out = np.empty(len(z), dtype=complex)
        for i, zi in enumerate(z):
            p = self.cy @ np.linalg.solve(zi * np.eye(n) - self.ad, self.bd)
            k = self.dc[0] + (self.cc @ np.linalg.solve(zi * np.eye(nc) - self.ac, self.bc))[0] \
                if nc else self.dc[0]
            out[i] = -(k @ p) * zi ** (-delay)
        return out


def loop_model(cfg: SuiteConfig, params: ControllerParams | None = None) -> LoopModel:
    from .laws import make_law

    a, b, cy = sensor_matrix(cfg)
    ad, bd = discretize(a, b, cfg.run.dt)
    ac, bc, cc, dc = make_law(params or cfg.controller, cfg.run.dt).linear_model()
    return LoopModel(ad, bd, cy, ac, bc, cc, dc, cfg.run.dt)


def spectral_growth(m: np.ndarray, tol: float = 1e-6) -> float:
    """Largest pole magnitude, leaving out poles within tol of the unit circle (see loop_growth)."""
    poles = np.linalg.eigvals(m)
    moving = poles[np.abs(np.abs(poles) - 1.0) > tol]
    return float(np.max(np.abs(moving))) if moving.size else 1.0


@dataclass(frozen=True)
class LoopMargins:
    """Classical margins of one law on the linearized sampled loop with delay d."""

    delay_ticks: int
    stable: bool
    largest_pole: float          # |z| of the slowest-decaying pole that feedback moves
    dominant_poles: tuple[complex, ...]
    gain_margin: float           # factor on the whole law before the loop diverges
    gain_margin_db: float
    phase_margin_deg: float      # at the gain crossover with the smallest |margin| (Bode)
    crossover_hz: float
    delay_margin_ticks: float    # extra delay the poles survive, fractional (up to 10)
    extra_ticks_stable: int      # whole extra ticks of delay the loop survives (up to 10)

    def as_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["dominant_poles"] = [[p.real, p.imag] for p in self.dominant_poles]
        return d

    def meets(self, min_gain_margin: float = 2.0, min_extra_ticks: int = 1) -> bool:
        return (self.stable and self.gain_margin >= min_gain_margin
                and self.extra_ticks_stable >= min_extra_ticks)


def loop_margins(cfg: SuiteConfig, params: ControllerParams | None = None,
                 delay: int | None = None, max_gain: float = 1e3) -> LoopMargins:
    """Gain, phase and delay margins of a law (cfg.controller unless given) at delay d.

    The gain margin is found on the poles (the factor on the whole law at which
    one leaves the unit circle), not read off a Bode plot, so a loop with
    several crossings or one that is only conditionally stable is judged right.
    """
    model = loop_model(cfg, params)
    d = cfg.run.delay_ticks if delay is None else int(delay)
    m = model.closed_loop(d)
    growth = spectral_growth(m)
    stable = growth < 1.0
    poles = np.linalg.eigvals(m)
    order = np.argsort(-np.abs(poles))
    dominant = tuple(complex(p) for p in poles[order]
                     if abs(abs(p) - 1.0) > 1e-6 and p.imag >= 0)[:4]
    gm = 0.0
    if stable:
        lo, hi = 1.0, max_gain
        if spectral_growth(model.closed_loop(d, hi)) < 1.0:
            gm = math.inf
        else:
            for _ in range(50):
                mid = math.sqrt(lo * hi)
                if spectral_growth(model.closed_loop(d, mid)) < 1.0:
                    lo = mid
                else:
                    hi = mid
            gm = lo
    extra = 0
    while stable and extra < 10 and spectral_growth(model.closed_loop(d + extra + 1)) < 1.0:
        extra += 1
    # the fractional part of the delay margin, on the poles (blend of whole ticks)
    dm = float(extra)
    if stable and extra < 10:
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if spectral_growth(model.closed_loop(d + extra, frac=mid)) < 1.0:
                lo = mid
            else:
                hi = mid
        dm += lo
    elif not stable:
        dm = 0.0
    omega = np.logspace(-2, math.log10(math.pi / cfg.run.dt), 3000)
    L = model.loop_gain(omega, d)
    mag = np.abs(L)
    pm, wc = math.inf, math.nan
    for i in np.nonzero(np.diff(np.sign(mag - 1.0)))[0]:
        frac = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
        w = omega[i] + frac * (omega[i + 1] - omega[i])
        li = model.loop_gain(np.array([w]), d)[0]
        margin = math.degrees(float(np.angle(-li)))   # L = -e^{j PM} at |L| = 1
        if abs(margin) < abs(pm):
            pm, wc = margin, w
    return LoopMargins(delay_ticks=d, stable=stable, largest_pole=growth,
                       dominant_poles=dominant, gain_margin=gm,
                       gain_margin_db=20 * math.log10(gm) if gm > 0 else -math.inf,
                       phase_margin_deg=pm, crossover_hz=wc / (2 * math.pi),
                       delay_margin_ticks=dm, extra_ticks_stable=extra)


#: margins asked of a default law: a factor of 2 on the gain (6 dB, the usual floor), and
#: survival of one whole tick more delay than it is designed for (a late answer)
MIN_GAIN_MARGIN = 2.0
MIN_EXTRA_TICKS = 1


def robust_pi(cfg: SuiteConfig, zn: ZieglerNicholsResult | None = None,
              fractions: tuple[float, ...] = (0.45, 0.4, 0.35, 0.3, 0.25, 0.2, 0.15, 0.1, 0.05),
              ti_factors: tuple[float, ...] = (1.0, 3.0, 10.0, 30.0, 100.0, math.inf),
              ) -> tuple[ControllerParams, LoopMargins]:
    """The largest kp = f k_th (then the shortest Ti = m lambda T_th) that meets the margins.

    Ziegler-Nichols' 0.45 k_th leaves a gain margin of only 1/0.45 = 2.2 and no
    margin in delay: one late answer (d + 1) is already past the ultimate gain
    of the delayed loop. This walks down from the classic values.
    """
    zn = zn or ziegler_nichols(cfg)
    for frac in fractions:
        for m in ti_factors:
            params = cfg.controller.replace(law="pi", kp=frac * zn.k_th, Ti=m * LAMBDA_PI * zn.T_th,
                                            Td=0.0)
            margins = loop_margins(cfg, params)
            if margins.meets(MIN_GAIN_MARGIN, MIN_EXTRA_TICKS):
                return params, margins
    raise ValueError(f"no PI with kp >= {fractions[-1]} k_th meets gain margin "
                     f"{MIN_GAIN_MARGIN} and {MIN_EXTRA_TICKS} extra tick(s) at d = "
                     f"{cfg.run.delay_ticks}")
