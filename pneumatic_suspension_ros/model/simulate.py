"""The offline closed loop: the reference every distributed run is checked against.

Its loop order is the contract of docs/ARCHITECTURE.md: at sample k the road
height h_k is read, the plant reports s_k, the controller answers u_k from
s_k's sensors, and the plant steps over tick k with (u_{k-d}, h_k) held, where
d = cfg.run.delay_ticks is the actuation delay (0: the paper's same-tick hold;
1: a digital controller whose answer acts from the next tick). Before any
answer is due the valve sees 0 V.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from .laws import SensorReading, make_law
from .metrics import RunningMetrics
from .params import Configuration, SuiteConfig
from .plant import PlantSample, QuarterCarPlant
from .road import make_road


@dataclass
class SimulationResult:
    config: SuiteConfig
    series: dict[str, np.ndarray]
    metrics: dict[str, float]
    #: ticks on which the valve limit acted on the law (ControlLaw.limited); none: the
    #: run under any wider limit is this one (model.batch.run_limit_ladders)
    limited_ticks: int = 0


def build_plant(cfg: SuiteConfig) -> QuarterCarPlant:
    return QuarterCarPlant(cfg.configuration, cfg.vehicle, cfg.air_spring, cfg.actuator,
                           dt=cfg.run.dt, substeps=int(cfg.run.substeps) or None)


def sensor_reading(s: PlantSample) -> SensorReading:
    """What a law sees of a plant sample (the sprung_accel and actuator_state topics)."""
    return SensorReading(s.sprung_accel, s.suspension_travel,
                         s.unsprung_velocity - s.sprung_velocity, s.actuator_force)


def run_closed_loop(cfg: SuiteConfig,
                    progress: Callable[[int, int], None] | None = None,
                    record: bool = True,
                    accel_bias: float = 0.0) -> SimulationResult:
    """Run cfg for its duration; `progress(k, N)` is called every 1000 samples.

    accel_bias is added to the sprung acceleration the law sees (a miscalibrated
    accelerometer); the plant and the metrics keep the true value.
    """
    plant = build_plant(cfg)
    road = make_road(cfg.road, cfg.run.dt, cfg.run.duration)
    law = make_law(cfg.controller, cfg.run.dt)
    metrics = RunningMetrics(cfg.run.dt)
    active = cfg.configuration is Configuration.INTEGRATED
    pending: deque[float] = deque([0.0] * cfg.run.delay_ticks)
    n = cfg.n_steps
    names = PlantSample.field_names()
    rows: list[list[float]] = []
    limited = 0
    for k in range(n + 1):
        h = road.height_at(k)
        s = plant.sample(h)
        if active:
            reading = sensor_reading(s)
            if accel_bias:
                reading = replace(reading, sprung_accel=reading.sprung_accel + accel_bias)
            pending.append(law.update(reading))
            limited += law.limited
        else:
            pending.append(0.0)
        u = pending.popleft()
        metrics.update(s)
        if record:
            rows.append(s.values())
        if k < n:
            plant.step(u, h)
        if progress is not None and k % 1000 == 0:
            progress(k, n)
    data = np.array(rows) if rows else np.zeros((0, len(names)))
    series = {name: data[:, i] for i, name in enumerate(names)} if record else {}
    return SimulationResult(cfg, series, metrics.summary(), limited)
