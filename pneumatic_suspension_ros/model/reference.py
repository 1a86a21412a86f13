"""A tight reference solution: scipy's Radau per tick, same ZOH inputs and controller.

Used to choose the plant's sub-steps by measured convergence and to test the
fixed-step integrator; far too slow for the loop itself.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from .controller import PIDController
from .metrics import RunningMetrics
from .params import Configuration, SuiteConfig
from .plant import PlantSample
from .road import make_road
from .simulate import build_plant


def run_reference(cfg: SuiteConfig, rtol: float = 1e-10, atol: float = 1e-12) -> dict[str, float]:
    """Metrics of cfg with each tick integrated by Radau instead of RK4."""
    plant = build_plant(cfg)
    road = make_road(cfg.road, cfg.run.dt, cfg.run.duration)
    controller = PIDController(cfg.controller, cfg.run.dt)
    metrics = RunningMetrics(cfg.run.dt)
    active = cfg.configuration is Configuration.INTEGRATED
    n_states = {Configuration.PASSIVE: 4, Configuration.PNEUMATIC: 6}.get(cfg.configuration, 8)
    # per-state absolute tolerance scaled to each state's size (delta_p is ~1e5 Pa)
    scale = np.array([1, 1, 1, 1, 1, 1, 1e6, 1e-3][:n_states])
    dt = cfg.run.dt
    for k in range(cfg.n_steps + 1):
        h = road.height_at(k)
        s: PlantSample = plant.sample(h)
        u = controller.update(s.sprung_accel) if active else 0.0
        metrics.update(s)
        if k == cfg.n_steps:
            break

        def f(_t: float, x: np.ndarray, u: float = u, h: float = h) -> list[float]:
            return plant.derivatives(list(x) + [0.0] * (8 - n_states), u, h)[:n_states]

        sol = solve_ivp(f, (0.0, dt), plant.state[:n_states], method="Radau",
                        rtol=rtol, atol=atol * scale)
        if not sol.success:
            raise RuntimeError(f"Radau failed at sample {k}: {sol.message}")
        plant.state[:n_states] = [float(v) for v in sol.y[:, -1]]
        plant.k += 1
        plant.last_valve_voltage = u if active else 0.0
    return metrics.summary()
