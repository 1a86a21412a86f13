"""Derived constants of the GENSYS air spring (paper eqs. 3-6)."""

from __future__ import annotations

from dataclasses import dataclass

from .params import AirSpringParams


@dataclass(frozen=True)
class AirSpringConstants:
    """Ke, Kv, r, ma, Ca of the GENSYS model, derived from the geometry."""

    Ke: float  # main (bellows) stiffness, N/m
    Kv: float  # auxiliary (reservoir) stiffness, N/m
    r: float   # area ratio of the surge pipe flow
    ma: float  # equivalent air mass in the pipe, kg
    Ca: float  # quadratic pipe damping, N*s^2/m^2

    @classmethod
    def from_params(cls, p: AirSpringParams) -> AirSpringConstants:
        Ke = p.p0 * p.n * p.Ae**2 / (p.Vb0 + p.Vr0)          # eq. 3
        Kv = Ke * p.Vr0 / p.Vb0                                # eq. 4
        r = (p.Ae / p.As) * p.Vr0 / (p.Vr0 + p.Vb0)            # eq. 5
        ma = p.rho * p.As * p.ls * r**2                        # eq. 6
        Ca = 0.5 * p.As * p.rho * p.k * r ** (1.0 + p.beta)    # eq. 6
        return cls(Ke=Ke, Kv=Kv, r=r, ma=ma, Ca=Ca)


def balloon_pressure(p: AirSpringParams, travel: float) -> float:
    """Absolute bellows pressure at suspension travel z2 - z1 (polytropic)."""
    return p.p0 * (p.Vb0 / (p.Vb0 - p.Ae * travel)) ** p.n


def pneumatic_force(p: AirSpringParams, travel: float) -> float:
    """F_S: the pressure force above static, acting on both ends of the bellows."""
    return (balloon_pressure(p, travel) - p.p0) * p.Ae
