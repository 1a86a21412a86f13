"""The rig's actuator channel without ROS (model.rig): ride height and dP -> actuator_state.

Scripted ride-height samples check the derived travel rate against the
formula of TravelRateEstimator (a first-order filtered backward difference on
the stamps' dt), and its behaviour on a lost, repeated, late or restarted
sample; ActuatorChannel pairs a ride-height sample with the newest dP reading
and counts how old that reading is.
"""

from __future__ import annotations

import math

import pytest

from pneumatic_suspension_ros.model.params import ParameterError
from pneumatic_suspension_ros.model.rig import (
    PAPER_PISTON_AREA,
    ActuatorChannel,
    RigMapping,
    TravelRateEstimator,
)

MS = 1_000_000


def _filtered(samples: list[tuple[int, float]], tau: float) -> list[float]:
    """The documented recursion, written out independently of the estimator."""
    out = [0.0]
    v = 0.0
    for (t0, s0), (t1, s1) in zip(samples, samples[1:]):
        dt = (t1 - t0) * 1e-9
        a = 1.0 if tau == 0 else 1.0 - math.exp(-dt / tau)
        v = v + a * ((s1 - s0) / dt - v)
        out.append(v)
    return out


def test_first_sample_is_rate_zero_then_the_bare_difference_without_filter() -> None:
    est = TravelRateEstimator(time_constant=0.0)
    assert est.update(0, 0.010) == 0.0
    assert est.update(MS, 0.012) == pytest.approx(2.0)     # 2 mm in 1 ms
    assert est.update(2 * MS, 0.011) == pytest.approx(-1.0)


def test_filtered_difference_follows_the_documented_recursion() -> None:
    samples = [(k * MS, 0.01 * math.sin(2 * math.pi * 5.0 * k * 1e-3)) for k in range(200)]
    est = TravelRateEstimator(time_constant=0.002)
    got = [est.update(t, s) for t, s in samples]
    assert got == pytest.approx(_filtered(samples, 0.002), rel=1e-12, abs=1e-15)


def test_a_ramp_is_followed_exactly_once_the_filter_settled() -> None:
    """Constant true rate 0.3 m/s: the lag converges to it (error exp(-t/tau))."""
    est = TravelRateEstimator(time_constant=0.002)
    rates = [est.update(k * MS, 0.3 * k * 1e-3) for k in range(60)]
    assert rates[0] == 0.0
    assert rates[1] == pytest.approx(0.3 * (1 - math.exp(-0.5)))
    assert rates[-1] == pytest.approx(0.3, rel=1e-10)


def test_the_derived_rate_of_a_sine_lags_by_half_a_tick_plus_tau() -> None:
    """On a 5 Hz sine the estimate is the true rate delayed by dt/2 + tau, to 2 %."""
    f, amp, tau = 5.0, 0.01, 0.002
    w = 2 * math.pi * f
    est = TravelRateEstimator(time_constant=tau)
    worst = 0.0
    for k in range(2000):
        t = k * 1e-3
        v = est.update(k * MS, amp * math.sin(w * t))
        if t > 0.1:  # after the start-up transient
            delayed = amp * w * math.cos(w * (t - 0.5e-3 - tau))
            worst = max(worst, abs(v - delayed))
    assert worst < 0.02 * amp * w


def test_a_lost_sample_uses_the_stamps_dt() -> None:
    """Sample 2 missing: the difference spans 2 ms, and the filter's step is for 2 ms."""
    samples = [(0, 0.0), (MS, 0.001), (3 * MS, 0.003), (4 * MS, 0.004)]
    est = TravelRateEstimator(time_constant=0.0)
    assert [est.update(t, s) for t, s in samples] == pytest.approx([0.0, 1.0, 1.0, 1.0])
    est = TravelRateEstimator(time_constant=0.002)
    got = [est.update(t, s) for t, s in samples]
    assert got == pytest.approx(_filtered(samples, 0.002), rel=1e-12)


def test_a_duplicated_or_late_sample_changes_nothing() -> None:
    est = TravelRateEstimator(time_constant=0.002)
    est.update(0, 0.0)
    v1 = est.update(MS, 0.001)
    assert est.update(MS, 0.005) == v1           # the same stamp again (another value)
    assert est.update(0, 0.002) == v1            # an older one (a late delivery)
    assert est.duplicates == 1 and est.late == 1 and est.restarts == 0
    # the next sample differences against the last one taken, (1 ms, 1 mm)
    ref = TravelRateEstimator(time_constant=0.002)
    for t, s in ((0, 0.0), (MS, 0.001), (2 * MS, 0.002)):
        want = ref.update(t, s)
    assert est.update(2 * MS, 0.002) == want


def test_a_long_gap_or_stamps_starting_over_restart_the_estimate() -> None:
    est = TravelRateEstimator(time_constant=0.0, max_gap_ns=50 * MS)
    est.update(0, 0.0)
    assert est.update(MS, 0.001) == pytest.approx(1.0)
    assert est.update(200 * MS, 0.050) == 0.0    # stale for 199 ms: a first sample again
    assert est.update(201 * MS, 0.051) == pytest.approx(1.0)
    assert est.update(0, 0.0) == 0.0              # a restarted rig: stamps from 0 again
    assert est.update(MS, -0.002) == pytest.approx(-2.0)
    assert est.restarts == 2 and est.late == 0


@pytest.mark.parametrize("kwargs, needle", [
    ({"time_constant": -0.001}, "travel_rate_time_constant"),
    ({"time_constant": math.nan}, "travel_rate_time_constant"),
    ({"time_constant": True}, "travel_rate_time_constant"),
    ({"max_gap_ns": 0}, "max_gap_ns"),
    ({"max_gap_ns": 0.05}, "max_gap_ns"),
])
def test_bad_estimator_settings_are_refused(kwargs, needle) -> None:
    with pytest.raises(ParameterError, match=needle):
        TravelRateEstimator(**kwargs)


def test_a_non_finite_travel_never_enters_the_estimate() -> None:
    est = TravelRateEstimator()
    with pytest.raises(ValueError, match="nan"):
        est.update(0, math.nan)
    assert est.last_ns is None


def test_channel_pairs_ride_height_with_the_newest_delta_p_and_counts_its_age() -> None:
    ch = ActuatorChannel(time_constant=0.0)
    assert ch.piston_area == PAPER_PISTON_AREA == 3.5e-4
    assert ch.take_ride_height(0, 0.0) is None          # no dP yet: no made-up force
    assert ch.waiting_for_delta_p == 1
    ch.take_delta_p(MS, 2.0e5)
    got = ch.take_ride_height(MS, 0.001)
    assert got is not None
    assert (got.stamp_ns, got.travel, got.travel_rate, got.delta_p_age_ns) == (MS, 0.001,
                                                                               1.0, 0)
    assert got.force == pytest.approx(3.5e-4 * 2.0e5)   # 70 N
    # dP of sample 2 missing: sample 2 uses sample 1's reading, 1 ms old
    got = ch.take_ride_height(2 * MS, 0.002)
    assert got is not None and got.delta_p_age_ns == MS and got.force == pytest.approx(70.0)
    ch.take_delta_p(3 * MS, -1.0e5)
    ch.take_delta_p(2 * MS, 5.0e5)                      # older than the newest: not taken
    got = ch.take_ride_height(3 * MS, 0.003)
    assert got is not None and got.force == pytest.approx(-35.0) and got.delta_p_age_ns == 0
    assert (ch.samples, ch.stale, ch.max_age_ns) == (3, 1, MS)


def test_channel_refuses_a_bad_piston_area() -> None:
    for bad in (0.0, -1e-4, math.inf, "3.5e-4"):
        with pytest.raises(ParameterError, match="piston_area"):
            ActuatorChannel(piston_area=bad)


def test_ride_height_and_delta_p_maps_from_flat_parameters() -> None:
    """A ride-height sensor in mm on x reading 250 at rest, growing as the wheel drops;
    a dP transducer in bar reading 0.05 bar at zero."""
    m = RigMapping.from_flat({"ride_height_axis": "-x", "ride_height_scale": 1e-3,
                              "ride_height_offset": 0.25, "delta_p_scale": 1e5,
                              "delta_p_offset": -5000.0, "accel_scale": 2.0})
    for travel in (-0.02, 0.0, 0.0125):
        raw = (250.0 - 1000.0 * travel, 7.0, -3.0)
        assert m.ride_height.apply_vector(raw) == pytest.approx(travel, abs=1e-15)
    assert m.delta_p.apply(1.05) == pytest.approx(1e5)
    assert m.accel.scale == 2.0 and m.displacement.scale == 1.0
    with pytest.raises(ParameterError, match="ride_height_sign"):
        RigMapping.from_flat({"ride_height_sign": 3.0})
    with pytest.raises(ParameterError, match="unknown"):
        RigMapping.from_flat({"delta_p_gain": 1.0})
    with pytest.raises(ParameterError, match="not a rig"):
        RigMapping.from_flat({"ride_scale": 1.0})
