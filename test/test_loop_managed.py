"""loop.managed.ValveStates: what the valve may be told in each lifecycle state (fake clock)."""

from __future__ import annotations

import pytest

from pneumatic_suspension_ros.loop.managed import (
    ACTIVE,
    FINALIZED,
    INACTIVE,
    HardwareStates,
    UNCONFIGURED,
    LifecycleRefused,
    ValveStates,
)

MS = 1_000_000


def configured(hold_ms: int = 100) -> ValveStates:
    v = ValveStates(MS, hold_ms * MS)
    v.configure()
    return v


def test_only_active_passes_the_law_and_inactive_answers_zero() -> None:
    v = configured()
    assert v.state == INACTIVE and not v.drives
    assert v.answer(0, None, 0) == 0.0           # inactive: every sample answered 0 V
    v.activate()
    assert v.state == ACTIVE and v.drives and v.activations == 1
    assert v.answer(MS, 3.5, MS) == 3.5
    assert v.zero_answers == 1


def test_unconfigured_sends_nothing() -> None:
    v = ValveStates(MS, 100 * MS)
    with pytest.raises(LifecycleRefused, match="unconfigured"):
        v.answer(0, 1.0, 0)
    assert v.poll(10**12) is None


def test_deactivate_sends_zero_one_tick_past_the_last_answer_and_holds_it() -> None:
    v = configured(hold_ms=100)
    v.activate()
    v.answer(41 * MS, 2.0, 1_000 * MS)
    zero = v.deactivate(1_000 * MS + 300_000)  # within the tick
    assert (zero.stamp_ns, zero.why) == (42 * MS, "deactivated")
    assert v.answer(42 * MS, 7.0, 1_001 * MS) == 0.0   # a law output is never passed on
    assert v.poll(1_100 * MS) is None                  # 99 ms after the last command
    held = v.poll(1_101 * MS)
    assert held is not None and held.stamp_ns == 142 * MS and v.held_zeros == 1
    assert v.next_deadline_ns() == 1_201 * MS


def test_a_late_deactivate_is_stamped_where_the_source_should_be() -> None:
    v = configured()
    v.activate()
    v.answer(10 * MS, 1.0, 0)
    assert v.deactivate(5 * MS + 10).stamp_ns == 15 * MS


def test_transitions_follow_the_standard_machine() -> None:
    v = ValveStates(MS, MS)
    for bad in (v.activate, v.cleanup):
        with pytest.raises(LifecycleRefused, match="unconfigured"):
            bad()
    with pytest.raises(LifecycleRefused, match="deactivate"):
        v.deactivate(0)
    v.configure()
    with pytest.raises(LifecycleRefused):
        v.configure()
    v.cleanup()
    assert v.state == UNCONFIGURED
    assert v.shutdown(0) is None                       # nothing was ever published
    assert v.state == FINALIZED
    with pytest.raises(LifecycleRefused, match="finalized"):
        v.configure()


def test_shutdown_and_error_from_active_send_zero_then_leave_the_valve_alone() -> None:
    v = configured()
    v.activate()
    v.answer(5 * MS, 4.0, 0)
    zero = v.error(0)
    assert zero is not None and zero.why == "error" and zero.stamp_ns == 6 * MS
    assert v.state == UNCONFIGURED and not v.drives
    assert v.poll(10**12) is None
    v.configure()
    v.activate()
    assert v.activations == 2
    stop = v.shutdown(0)
    assert stop is not None and stop.why == "shut down" and v.state == FINALIZED


def test_bad_periods_are_refused_by_value() -> None:
    with pytest.raises(ValueError, match="hold_period_ns: 0"):
        ValveStates(MS, 0)
    with pytest.raises(ValueError, match="dt_ns: -1"):
        ValveStates(-1, MS)


def test_hardware_states_follow_the_standard_machine_and_drive_only_when_active() -> None:
    hw = HardwareStates()
    assert (hw.state, hw.configured, hw.drives) == ("unconfigured", False, False)
    with pytest.raises(LifecycleRefused, match="activate is not a transition of state "
                                               "'unconfigured'"):
        hw.activate()
    hw.configure()
    assert (hw.state, hw.configured, hw.drives) == ("inactive", True, False)
    hw.activate()
    assert hw.drives
    hw.deactivate()
    hw.activate()
    assert hw.values() == {"lifecycle_state": "active", "activations": 2, "deactivations": 1}
    assert hw.error() == "active" and (hw.state, hw.drives) == ("unconfigured", False)
    hw.configure()
    hw.cleanup()
    assert hw.shutdown() == "unconfigured" and hw.state == "finalized"
