"""A tight reference solution: scipy's Radau per tick, same ZOH inputs and controller.

Used to choose the plant's sub-steps by measured convergence and to test the
fixed-step integrator; far too slow for the loop itself.

Each tick is its own initial value problem (the held valve voltage and road
height change at the tick boundary), so a fresh Radau solver integrates every
tick. It starts with the step size the previous tick ended on instead of
scipy's initial-step guess, which starts too small at tight tolerances and
has to grow again every tick: at rtol=1e-10 on the 1 s step case that takes
the steps per tick from 3.9 to 2.1 (passive), 6.5 to 4.9 (pneumatic) and
17.3 to 15.3 (integrated), and moves the metrics by less than 1e-13
relative, every step still meeting rtol/atol. The scipy Radau class is
stepped directly (solve_ivp's per-call bookkeeping added ~5 %, profiled).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import Radau

from .controller import PIDController
from .metrics import RunningMetrics
from .params import Configuration, SuiteConfig
from .plant import PlantSample
from .road import make_road
from .simulate import build_plant

#: per-state absolute tolerance scale (delta_p is ~1e5 Pa, x_sv ~1e-3 m)
ATOL_SCALE = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1e6, 1e-3)


def run_reference(cfg: SuiteConfig, rtol: float = 1e-10, atol: float = 1e-12) -> dict[str, float]:
    """Metrics of cfg with each tick integrated by Radau instead of RK4."""
    if not (0.0 < rtol < 1.0 and atol > 0.0):
        raise ValueError(f"rtol={rtol!r} must be in (0, 1) and atol={atol!r} positive")
    plant = build_plant(cfg)
    road = make_road(cfg.road, cfg.run.dt, cfg.run.duration)
    controller = PIDController(cfg.controller, cfg.run.dt)
    metrics = RunningMetrics(cfg.run.dt)
    active = cfg.configuration is Configuration.INTEGRATED
    n_states = {Configuration.PASSIVE: 4, Configuration.PNEUMATIC: 6}.get(cfg.configuration, 8)
    atol_states = atol * np.array(ATOL_SCALE[:n_states])
    rhs = plant._rhs  # the plant's own equations, on the states of this configuration
    dt = cfg.run.dt
    first_step: float | None = None
    for k in range(cfg.n_steps + 1):
        h = road.height_at(k)
        s: PlantSample = plant.sample(h)
        u = controller.update(s.sprung_accel) if active else 0.0
        metrics.update(s)
        if k == cfg.n_steps:
            break

        def f(_t: float, x: np.ndarray, u: float = u, h: float = h) -> np.ndarray:
            return np.array(rhs(*x.tolist(), h, u))

        solver = Radau(f, 0.0, np.array(plant.state[:n_states]), dt, rtol=rtol,
                       atol=atol_states, first_step=first_step)
        while solver.status == "running":
            message = solver.step()
            if solver.status == "failed":
                raise RuntimeError(f"Radau failed at sample {k}: {message}")
            if solver.t < dt:  # a step not cut short by the tick's end
                first_step = min(solver.h_abs, dt)
        plant.state[:n_states] = solver.y.tolist()
        plant.k += 1
        plant.last_valve_voltage = u if active else 0.0
    return metrics.summary()
