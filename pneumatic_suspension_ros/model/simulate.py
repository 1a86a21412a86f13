"""The offline closed loop: the reference every distributed run is checked against.

Its loop order is the contract of docs/ARCHITECTURE.md: at sample k the road
height h_k is read, the plant reports s_k, the controller answers u_k from
s_k's sprung acceleration, and the plant steps with (u_k, h_k) held.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .controller import PIDController
from .metrics import RunningMetrics
from .params import Configuration, SuiteConfig
from .plant import PlantSample, QuarterCarPlant
from .road import make_road


@dataclass
class SimulationResult:
    config: SuiteConfig
    series: dict[str, np.ndarray]
    metrics: dict[str, float]


def build_plant(cfg: SuiteConfig) -> QuarterCarPlant:
    return QuarterCarPlant(cfg.configuration, cfg.vehicle, cfg.air_spring, cfg.actuator,
                           dt=cfg.run.dt, substeps=int(cfg.run.substeps) or None)


def run_closed_loop(cfg: SuiteConfig,
                    progress: Callable[[int, int], None] | None = None,
                    record: bool = True) -> SimulationResult:
    """Run cfg for its duration; `progress(k, N)` is called every 1000 samples."""
    plant = build_plant(cfg)
    road = make_road(cfg.road, cfg.run.dt, cfg.run.duration)
    controller = PIDController(cfg.controller, cfg.run.dt)
    metrics = RunningMetrics(cfg.run.dt)
    active = cfg.configuration is Configuration.INTEGRATED
    n = cfg.n_steps
    names = PlantSample.field_names()
    rows: list[list[float]] = []
    for k in range(n + 1):
        h = road.height_at(k)
        s = plant.sample(h)
        u = controller.update(s.sprung_accel) if active else 0.0
        metrics.update(s)
        if record:
            rows.append(s.values())
        if k < n:
            plant.step(u, h)
        if progress is not None and k % 1000 == 0:
            progress(k, n)
    data = np.array(rows) if rows else np.zeros((0, len(names)))
    series = {name: data[:, i] for i, name in enumerate(names)} if record else {}
    return SimulationResult(cfg, series, metrics.summary())
