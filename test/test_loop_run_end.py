"""loop.run_end: when a rig-mode node stops waiting for the rig, on a fake clock."""

from __future__ import annotations

import pytest

from pneumatic_suspension_ros.loop.run_end import EndReason, RunEnd

S = 1_000_000_000


def test_off_by_default_waits_for_ever() -> None:
    end = RunEnd(0, 2 * S)
    assert not end.enabled
    assert end.check(10**6 * S) is None
    end.sample(S)
    assert end.check(10**6 * S) is None


def test_never_started_after_the_start_timeout() -> None:
    end = RunEnd(10 * S, 2 * S, start_timeout_ns=4 * S, idle_timeout_ns=S)
    assert end.check(14 * S) is None            # exactly the timeout: not yet
    assert end.check(14 * S + 1) is EndReason.NEVER_STARTED
    assert "within 4 s" in end.describe(EndReason.NEVER_STARTED, 14 * S + 1)


def test_a_late_rig_start_is_fine_within_the_start_timeout() -> None:
    end = RunEnd(0, 2 * S, start_timeout_ns=60 * S, idle_timeout_ns=S)
    end.sample(30 * S)
    assert end.check(30 * S + S // 2) is None


def test_stopped_when_samples_stop_for_the_idle_timeout() -> None:
    end = RunEnd(0, 2 * S, start_timeout_ns=60 * S, idle_timeout_ns=S + S // 2)
    for k in range(300):
        end.sample(5 * S + k * 1_000_000)
        assert end.check(5 * S + k * 1_000_000) is None
    last = 5 * S + 299 * 1_000_000
    assert end.check(last + S + S // 2) is None
    assert end.check(last + S + S // 2 + 1) is EndReason.STOPPED


def test_overran_when_samples_keep_coming_past_the_duration() -> None:
    end = RunEnd(0, 2 * S, idle_timeout_ns=S)
    t = 0
    while end.check(t) is None:
        end.sample(t)
        t += 1_000_000
    assert end.check(t) is EndReason.OVERRAN
    assert t == 3 * S + 1_000_000  # the first poll past duration + idle timeout


@pytest.mark.parametrize("kwargs", [{"duration_ns": -1}, {"start_timeout_ns": 0.5},
                                    {"idle_timeout_ns": -S}])
def test_bad_settings_are_refused_by_name(kwargs) -> None:
    args = {"start_ns": 0, "duration_ns": S, **kwargs}
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        RunEnd(**args)
