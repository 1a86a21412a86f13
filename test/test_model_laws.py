"""The control laws of model/laws.py and the actuation delay of the offline loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumatic_suspension_ros.model import ControllerParams, ParameterError, PIDController
from pneumatic_suspension_ros.model.laws import LAWS, SensorReading, make_law
from pneumatic_suspension_ros.model.paper import paper_suite_config
from pneumatic_suspension_ros.model.params import RunParams
from pneumatic_suspension_ros.model.simulate import run_closed_loop

GAINS = {
    "pi": ControllerParams(law="pi", kp=0.7, Ti=0.15),
    "pi_ride_height": ControllerParams(law="pi_ride_height", kp=0.5, Ti=0.2,
                                       height_gain=20.0, height_Ti=3.0),
    "skyhook": ControllerParams(law="skyhook", sky_damping=4000.0, velocity_leak=2.0,
                                force_gain=2e-4, travel_rate_gain=-9.0, height_gain=30.0,
                                height_Ti=4.0),
    "skyhook_force_pi": ControllerParams(
        law="skyhook", sky_damping=3000.0, velocity_leak=1.5, force_gain=1.5e-3,
        travel_rate_gain=-4.0, height_gain=10.0, height_Ti=5.0, relative_damping=800.0,
        force_Ti=0.01, force_leak=0.2),
}


def test_every_law_has_test_gains() -> None:
    assert set(LAWS) == {params.law for params in GAINS.values()}


def _readings(n: int, seed: int = 3) -> list[SensorReading]:
    """Noise after one sample at rest (where the skyhook law reads its accelerometer bias)."""
    rng = np.random.default_rng(seed)
    y = rng.normal(size=(n, 4)) * np.array([5.0, 0.02, 0.3, 800.0])
    return [SensorReading(0.0)] + [SensorReading(*map(float, row)) for row in y]


@pytest.mark.parametrize("law", sorted(GAINS))
def test_linear_model_is_the_law_that_runs(law: str) -> None:
    """tuning.py analyses the (A, B, C, D) a law reports: it must be that law, unsaturated."""
    ctrl = make_law(GAINS[law], 1e-3)
    a, b, c, d = ctrl.linear_model()
    x = np.zeros(a.shape[0])
    for reading in _readings(500):
        y = np.array(reading.vector())
        expected = float((c @ x + d @ y)[0])
        x = a @ x + b @ y
        assert ctrl.update(reading) == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_pi_law_is_the_papers_pid_bit_for_bit() -> None:
    params = ControllerParams(kp=0.7665, Ti=0.1499, u_min=-10.0, u_max=10.0)
    law, pid = make_law(params, 1e-3), PIDController(params, 1e-3)
    for reading in _readings(2000):
        assert law.update(reading) == pid.update(reading.sprung_accel)


@pytest.mark.parametrize("law", sorted(GAINS))
def test_saturation_clamps_and_freezes_the_integrators(law: str) -> None:
    params = GAINS[law].replace(u_min=-1.0, u_max=1.0)
    ctrl = make_law(params, 1e-3)
    big = SensorReading(-50.0, 0.5, -2.0, -5e4)   # every term pushes u up
    outputs = [ctrl.update(big) for _ in range(200)]
    assert max(outputs) == 1.0 and ctrl.saturated
    # the integrators did not wind up while the output was pinned
    owners = [ctrl, getattr(ctrl, "pid", None)]
    frozen = {name: value for owner in owners if owner is not None
              for name, value in vars(owner).items() if name.endswith("integral")}
    assert frozen and all(abs(v) < 1e-6 for v in frozen.values()), frozen


def test_unknown_law_and_bad_gain_change_are_refused() -> None:
    with pytest.raises(ParameterError, match="controller.law: 'lqr' is not one of"):
        ControllerParams(law="lqr")
    ctrl = make_law(GAINS["skyhook"], 1e-3)
    with pytest.raises(ParameterError, match="controller.force_gain: -1.0 is outside"):
        ctrl.set_gains(force_gain=-1.0)
    with pytest.raises(ParameterError, match="cannot change in flight"):
        ctrl.set_gains(law="pi")
    ctrl.set_gains(sky_damping=1000.0)
    assert ctrl.params.sky_damping == 1000.0


def test_non_finite_reading_is_refused() -> None:
    for law in ("pi_ride_height", "skyhook"):
        with pytest.raises(ValueError, match="not finite"):
            make_law(GAINS[law], 1e-3).update(SensorReading(0.0, math.nan))


def test_delay_resolves_by_mode_and_is_a_whole_number() -> None:
    assert RunParams(mode="lockstep").delay_ticks == 0
    assert RunParams(mode="realtime").delay_ticks == 1
    assert RunParams(mode="realtime", actuation_delay_ticks=0).delay_ticks == 0
    assert RunParams(actuation_delay_ticks=3).delay_ticks == 3
    with pytest.raises(ParameterError, match="actuation_delay_ticks: 1.5 is not a whole"):
        RunParams(actuation_delay_ticks=1.5)
    with pytest.raises(ParameterError, match="actuation_delay_ticks: -2.0 is outside"):
        RunParams(actuation_delay_ticks=-2)


def test_delay_applies_the_answer_to_sample_k_minus_d() -> None:
    """The valve voltage the plant holds over tick k is u_{k-d}; 0 V before the first."""
    base = paper_suite_config("step", "integrated")
    runs = {}
    for d in (0, 1, 3):
        cfg = base.replace(run=base.run.replace(actuation_delay_ticks=d, duration=0.8))
        runs[d] = run_closed_loop(cfg).series
    # with the same first d samples (rest, road flat until 0.5 s) the laws answer the same
    # sensors until the step; after it, the applied voltage lags by d ticks
    u0 = runs[0]["valve_voltage"]
    for d in (1, 3):
        applied = runs[d]["valve_voltage"]
        assert np.all(applied[:d + 1] == 0.0)
        assert not np.allclose(applied, u0)
    # a delayed loop differs from the paper's: the delay is honoured, not ignored
    assert runs[1]["sprung_accel"][600] != runs[0]["sprung_accel"][600]


@pytest.mark.parametrize("d", [0, 1, 2, 3])
def test_applied_voltage_is_the_delayed_answer_exactly(d: int) -> None:
    """Replay the answers a d-tick run's law gave and check the plant held them d ticks late."""
    from pneumatic_suspension_ros.model.simulate import build_plant, sensor_reading
    from pneumatic_suspension_ros.model.road import make_road

    base = paper_suite_config("random", "integrated")
    cfg = base.replace(run=base.run.replace(actuation_delay_ticks=d, duration=0.3))
    series = run_closed_loop(cfg).series
    plant, law = build_plant(cfg), make_law(cfg.controller, cfg.run.dt)
    road = make_road(cfg.road, cfg.run.dt, cfg.run.duration)
    answers = []
    for k in range(cfg.n_steps + 1):
        h = road.height_at(k)
        s = plant.sample(h)
        answers.append(law.update(sensor_reading(s)))
        assert s.sprung_accel == series["sprung_accel"][k]
        if k < cfg.n_steps:
            plant.step(answers[k - d] if k >= d else 0.0, h)
    # a sample reports the voltage held over the tick before it: u_{k-1-d}
    held = series["valve_voltage"]
    assert list(held[1:d + 1]) == [0.0] * d
    assert list(held[d + 1:]) == answers[:cfg.n_steps - d]
    assert any(answers[:cfg.n_steps - d])  # the law answered something to shift


def test_skyhook_reads_the_bias_at_rest_and_keeps_it_over_a_reset() -> None:
    law = make_law(GAINS["skyhook"], 1e-3)
    law.update(SensorReading(0.2))
    assert law.accel_bias == 0.2 and law.body_velocity == 0.0
    for _ in range(100):
        law.update(SensorReading(0.2))
    assert law.body_velocity == pytest.approx(0.0, abs=1e-15)
    law.reset()
    assert law.accel_bias == pytest.approx(0.2) and law.body_velocity == 0.0


def test_accel_bias_reaches_the_law_only() -> None:
    """The law reads the biased acceleration; the plant steps on the answers to it and the
    metrics keep the true acceleration (a miscalibrated sensor, not a different car)."""
    from pneumatic_suspension_ros.model.metrics import RunningMetrics
    from pneumatic_suspension_ros.model.road import make_road
    from pneumatic_suspension_ros.model.simulate import build_plant, sensor_reading

    bias = 0.2
    cfg = paper_suite_config("step", "integrated")
    assert cfg.run.delay_ticks == 0
    clean = run_closed_loop(cfg, record=False).metrics
    biased = run_closed_loop(cfg, accel_bias=bias)
    assert biased.metrics != clean  # the law saw it
    plant, law = build_plant(cfg), make_law(cfg.controller, cfg.run.dt)
    road, metrics = make_road(cfg.road, cfg.run.dt, cfg.run.duration), RunningMetrics(cfg.run.dt)
    for k in range(cfg.n_steps + 1):
        h = road.height_at(k)
        s = plant.sample(h)
        assert s.sprung_accel == biased.series["sprung_accel"][k], k  # the true value
        metrics.update(s)
        reading = sensor_reading(s)
        u = law.update(SensorReading(reading.sprung_accel + bias, *reading.vector()[1:]))
        if k < cfg.n_steps:
            plant.step(u, h)
    assert metrics.summary() == biased.metrics
    # without a law in the loop the bias changes nothing at all
    passive = paper_suite_config("step", "pneumatic")
    assert (run_closed_loop(passive, record=False, accel_bias=bias).metrics
            == run_closed_loop(passive, record=False).metrics)


def test_rig_law_holds_ride_height_with_a_biased_accelerometer() -> None:
    """PI on acceleration integrates a bias into a drift; the rig law must not."""
    from pneumatic_suspension_ros.model.designs import PAPER_PI, RIG_D1

    base = paper_suite_config("random", "integrated")
    run = base.run.replace(duration=20.0, actuation_delay_ticks=1)
    pn = run_closed_loop(paper_suite_config("random", "pneumatic").replace(
        run=run.replace(configuration="pneumatic")), record=False).metrics
    rig = base.replace(run=run, controller=RIG_D1)
    clean = run_closed_loop(rig, record=False).metrics
    biased = run_closed_loop(rig, record=False, accel_bias=0.2).metrics
    key = "sprung_displacement_max_mm"
    assert biased[key] == pytest.approx(clean[key], rel=0.02)
    assert biased[key] < 2.0 * pn[key]
    # the paper's PI (made stable at d = 0) drifts away under the same bias
    paper = base.replace(run=run.replace(actuation_delay_ticks=0),
                         controller=PAPER_PI.replace(u_min=-10.0, u_max=10.0))
    assert run_closed_loop(paper, record=False, accel_bias=0.2).metrics[key] > 3.0 * pn[key]


def test_gain_margin_two_keeps_the_actuator_stiffer_than_pns_damper() -> None:
    """docs/CONTROL.md, d = 0: the bound behind the cells the comfort law loses.

    With a P force loop k_f and the feedforward k_r = -alpha / kv, the actuator adds
    (1 - alpha) / (kv k_f) of damping below the force loop's bandwidth; stability at twice
    the gain caps alpha, and the extra tick of delay caps k_f, so the suspension stays at
    least ~1.4 x Pn's C = 3000 N*s/m. Without the extra tick it can go below C.
    """
    from pneumatic_suspension_ros.model.tuning import loop_model, spectral_growth

    cfg = paper_suite_config("random", "integrated")
    kv = 0.0979

    def least_damping(extra_tick: bool) -> float:
        best = math.inf
        for kf in np.arange(0.6e-3, 3.01e-3, 0.2e-3):
            for alpha in np.arange(0.0, 2.0, 0.02):
                model = loop_model(cfg, ControllerParams(
                    law="skyhook", force_gain=float(kf), travel_rate_gain=-alpha / kv))
                if spectral_growth(model.closed_loop(0, 2.0)) >= 1.0 or (
                        extra_tick and spectral_growth(model.closed_loop(1)) >= 1.0):
                    continue
                best = min(best, 3000.0 + (1.0 - alpha) / (kv * kf))
        return best

    assert 1.4 * 3000.0 < least_damping(True) < 1.5 * 3000.0
    assert least_damping(False) < 3000.0


@pytest.mark.parametrize("name", ["COMFORT_D0", "COMFORT_D0_10V"])
def test_comfort_law_ignores_a_constant_accelerometer_bias(name: str) -> None:
    """The comfort laws integrate acceleration (skyhook velocity, force integral); the bias
    they read at rest must keep a 0.2 m/s^2 offset out of the ride height."""
    from pneumatic_suspension_ros.model import designs

    base = paper_suite_config("random", "integrated")
    cfg = base.replace(run=base.run.replace(duration=5.0, substeps=designs.COMFORT_SUBSTEPS),
                       controller=getattr(designs, name))
    clean = run_closed_loop(cfg, record=False).metrics
    biased = run_closed_loop(cfg, record=False, accel_bias=0.2).metrics
    for key in ("sprung_displacement_max_mm", "sprung_displacement_rms_mm", "sprung_accel_rms"):
        assert biased[key] == pytest.approx(clean[key], rel=1e-6), key


def test_the_10v_comfort_law_wins_8_of_12_vs_pn_at_10v() -> None:
    """COMFORT_D0_10V's claim (designs.py, docs/CONTROL.md): at the rig's +-10 V and d = 0
    it is below Pn in 8 of the 12 cells, COMFORT_D0 in 6; both with 20 sub-steps."""
    from pneumatic_suspension_ros.model.designs import (
        COMFORT_D0,
        COMFORT_D0_10V,
        COMFORT_SUBSTEPS,
        Variant,
        wins,
    )
    from pneumatic_suspension_ros.model.paper import CASES, RIG_VALVE_LIMIT

    pn = {case: run_closed_loop(paper_suite_config(case, "pneumatic"), record=False).metrics
          for case in CASES}
    for law, expected in ((COMFORT_D0_10V, 8), (COMFORT_D0, 6)):
        variant = Variant("", law, 0, RIG_VALVE_LIMIT, COMFORT_SUBSTEPS)
        ours = {case: run_closed_loop(variant.config(case), record=False).metrics
                for case in CASES}
        assert wins(ours, pn) == (expected, 12), law
