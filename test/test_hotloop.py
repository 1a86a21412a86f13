"""nodes/hot_loop.py HotLoop (private wait set, fallback), GcQuiet; nodes/scheduling.py.

HotLoop runs in-process here on a context of its own: one node publishes the
loop's bytes to itself and the hot loop must hand them over, raw where the
subscription is raw, as message objects otherwise, with either wait path.
"""

from __future__ import annotations

import gc
import os
import struct
import time
from typing import Any

import pytest

from conftest import import_rclpy  # noqa: E402

rclpy = import_rclpy()

from rclpy.signals import SignalHandlerOptions  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from pneumatic_suspension_ros.nodes.hot_loop import GcQuiet, HotLoop  # noqa: E402
from pneumatic_suspension_ros.nodes.qos import QOS_SAMPLES  # noqa: E402
from pneumatic_suspension_ros.nodes.scheduling import (  # noqa: E402
    affinity_cpu,
    hold_cpu_wake_latency,
    pin_process,
    wake_latency_wanted,
)
from pneumatic_suspension_ros.wire import ImuEncoder, decode_imu  # noqa: E402


class _Log:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, text: str) -> None:
        self.lines.append(("info", text))

    def warning(self, text: str) -> None:
        self.lines.append(("warning", text))

@pytest.fixture
def node(monkeypatch: pytest.MonkeyPatch) -> Any:
    from pneumatic_suspension_ros.domain_ids import reserve_domain_id

    domain, fd = reserve_domain_id()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    n = rclpy.create_node("hotloop_test", context=context)
    log = _Log()
    monkeypatch.setattr(n, "get_logger", lambda: log)
    n.test_log = log
    try:
        yield n
    finally:
        n.destroy_node()
        context.try_shutdown()
        os.close(fd)


def _pump(hot: HotLoop, got: list[Any], n: int, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < end:
        hot.spin(0.05)


def _roundtrip(node: Any, private: bool, raw: bool) -> tuple[HotLoop, list[Any]]:
    pub = node.create_publisher(Imu, "hot_in", QOS_SAMPLES)
    got: list[Any] = []
    sub = node.create_subscription(Imu, "hot_in", got.append, QOS_SAMPLES, raw=raw)
    hot = HotLoop(node, [sub], private=private, quiet_gc=False)
    end = time.monotonic() + 10.0
    while pub.get_subscription_count() < 1 and time.monotonic() < end:
        time.sleep(0.01)
    enc = ImuEncoder("sprung_mass")
    for k in range(5):
        pub.publish(enc.encode(0, k * 1_000_000, 0.5 * k))
    _pump(hot, got, 5)
    return hot, got


@pytest.mark.parametrize("private", [True, False])
@pytest.mark.parametrize("raw", [True, False])
def test_samples_arrive_by_either_path(node: Any, private: bool, raw: bool) -> None:
    hot, got = _roundtrip(node, private, raw)
    try:
        assert len(got) == 5
        if raw:
            assert all(isinstance(m, bytes) for m in got)
            assert [decode_imu(m) for m in got] == [(0, k * 1_000_000, 0.5 * k)
                                                  for k in range(5)]
        else:
            assert [m.linear_acceleration.z for m in got] == [0.5 * k for k in range(5)]
        assert (hot._ws is None) is (not private)
    finally:
        hot.close()


def test_fallback_is_logged_once_and_says_why(node: Any) -> None:
    hot, got = _roundtrip(node, False, True)
    try:
        for _ in range(20):
            hot.spin(0.0)
        lines = [text for _, text in node.test_log.lines if "HotLoop" in text]
        assert len(lines) == 1, node.test_log.lines
        assert "private=False" in lines[0] and "spin_once" in lines[0]
        assert hot.fallback == "private=False"
    finally:
        hot.close()


def test_fallback_when_the_private_api_is_missing(node: Any) -> None:
    """Another rclpy without rclpy_implementation.WaitSet: the public path, logged."""
    from rclpy.impl import implementation_singleton

    class _NoWaitSet:
        def __getattr__(self, name: str) -> Any:
            raise AttributeError(f"module has no attribute {name!r}")

    with pytest.MonkeyPatch.context() as patch:  # undone before the context shuts down
        patch.setattr(implementation_singleton, "rclpy_implementation", _NoWaitSet())
        hot, got = _roundtrip(node, True, True)
    try:
        assert len(got) == 5 and hot._ws is None
        assert "AttributeError" in hot.fallback and "WaitSet" in hot.fallback
        assert sum("HotLoop" in text for _, text in node.test_log.lines) == 1
    finally:
        hot.close()


def test_fallback_hands_gid_callbacks_the_message_alone_and_says_so(node: Any) -> None:
    """A `with_gid` subscription on the public path: its callback still gets every
    sample (sender None: no GID can be had there), and the one log line names it."""
    pub = node.create_publisher(Imu, "hot_gid", QOS_SAMPLES)
    got: list[tuple[Any, Any]] = []
    sub = node.create_subscription(Imu, "hot_gid", lambda m, sender=None: got.append(
        (m, sender)), QOS_SAMPLES)
    sub.with_gid = True
    hot = HotLoop(node, [sub], private=False, quiet_gc=False)
    try:
        end = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.01)
        for k in range(3):
            msg = Imu()
            msg.linear_acceleration.z = float(k)
            pub.publish(msg)
        end = time.monotonic() + 10.0
        while len(got) < 3 and time.monotonic() < end:
            hot.spin(0.05)
        assert [(m.linear_acceleration.z, s) for m, s in got] == [(0.0, None), (1.0, None),
                                                                   (2.0, None)]
        lines = [text for _, text in node.test_log.lines if "HotLoop" in text]
        assert len(lines) == 1 and "no publisher GIDs on /hot_gid" in lines[0], lines
    finally:
        hot.close()


def test_fallback_still_services_timers(node: Any) -> None:
    """The public path spins the whole node: its timers (diagnostics) keep firing."""
    ticks: list[int] = []
    node.create_timer(0.01, lambda: ticks.append(1))
    hot, _ = _roundtrip(node, False, True)
    try:
        end = time.monotonic() + 10.0
        while len(ticks) < 5 and time.monotonic() < end:
            hot.spin(0.02)
        assert len(ticks) >= 5
    finally:
        hot.close()


def test_private_path_logs_nothing(node: Any) -> None:
    hot, _ = _roundtrip(node, True, True)
    hot.close()
    assert not [t for _, t in node.test_log.lines if "HotLoop" in t]


def test_gc_quiet_freezes_disables_and_restores() -> None:
    assert gc.isenabled()
    outer = GcQuiet()
    try:
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        inner = GcQuiet()
        inner.close()
        assert not gc.isenabled()  # the outer run is still on
        inner.close()  # twice: no effect
        assert not gc.isenabled()
    finally:
        outer.close()
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_gc_quiet_leaves_a_disabled_collector_disabled() -> None:
    gc.disable()
    try:
        GcQuiet().close()
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_hot_loop_keeps_gc_off_until_close(node: Any) -> None:
    sub = node.create_subscription(Imu, "hot_gc", lambda m: None, QOS_SAMPLES, raw=True)
    hot = HotLoop(node, [sub])
    try:
        assert not gc.isenabled()
    finally:
        hot.close()
    assert gc.isenabled()


@pytest.mark.parametrize("setting, mode, cpus, plant, controller", [
    ("auto", "realtime", {0, 1}, 0, None),   # auto pins the plant only (AUTO_PINNED)
    ("auto", "realtime", {2, 5, 7}, 2, None),
    ("on", "realtime", {2, 5, 7}, 2, 5),
    ("auto", "lockstep", {0, 1}, None, None),
    ("on", "lockstep", {0, 1}, 0, 1),
    ("off", "realtime", {0, 1}, None, None),
    ("on", "realtime", {3}, None, None),   # one CPU: pinning cannot separate them
])
def test_affinity_cpu(setting: str, mode: str, cpus: set[int], plant: int | None,
                      controller: int | None) -> None:
    assert affinity_cpu("plant", setting, mode, cpus) == plant
    assert affinity_cpu("controller", setting, mode, cpus) == controller


def test_affinity_bad_arguments_name_the_value() -> None:
    with pytest.raises(ValueError, match="'sometimes'"):
        affinity_cpu("plant", "sometimes", "realtime", {0, 1})
    with pytest.raises(ValueError, match="'road'"):
        affinity_cpu("road", "on", "realtime", {0, 1})


def test_pin_process_pins_every_thread_and_logs() -> None:
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("needs 2 CPUs")
    before = os.sched_getaffinity(0)
    log = _Log()
    try:
        cpu = pin_process("controller", "on", "lockstep", log)
        assert cpu == sorted(before)[1]
        for tid in os.listdir("/proc/self/task"):
            assert os.sched_getaffinity(int(tid)) == {cpu}
        assert log.lines == [("info", f"cpu_affinity on: controller pinned to CPU {cpu}")]
        assert pin_process("plant", "off", "realtime", log) is None
    finally:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setaffinity(int(tid), before)


def test_service_collects_the_young_generation_past_the_limit(node: Any) -> None:
    sub = node.create_subscription(Imu, "hot_gc2", lambda m: None, QOS_SAMPLES, raw=True)
    hot = HotLoop(node, [sub])
    try:
        hot.GC_YOUNG_LIMIT = 1000
        hot.service()
        assert hot.gc_collections == 0 or gc.get_count()[0] < 1000
        before = hot.gc_collections
        junk = [[i] for i in range(5000)]  # allocations the disabled collector does not see
        assert gc.get_count()[0] > 1000
        hot.service()
        assert hot.gc_collections == before + 1 and gc.get_count()[0] < 1000
        del junk
    finally:
        hot.close()


@pytest.mark.parametrize("setting,wanted", [("auto", True), ("on", True), ("off", False)])
def test_wake_latency_wanted(setting: str, wanted: bool) -> None:
    assert wake_latency_wanted(setting) is wanted


def test_wake_latency_bad_setting_names_the_value(tmp_path: Any) -> None:
    with pytest.raises(ValueError, match="'always'"):
        wake_latency_wanted("always")
    with pytest.raises(ValueError, match="'False'"):
        hold_cpu_wake_latency("False", _Log(), path=str(tmp_path / "x"))


def test_the_wake_latency_request_is_a_0_held_until_close(tmp_path: Any) -> None:
    """What the kernel reads: one native int32 of 0 written to the open file; closing
    the file is what drops the request."""
    path = tmp_path / "cpu_dma_latency"
    path.write_bytes(b"")
    log = _Log()
    held = hold_cpu_wake_latency("auto", log, path=str(path))
    assert held is not None
    assert path.read_bytes() == struct.pack("i", 0)
    fd = held.fd
    os.fstat(fd)  # open while held
    held.close()
    with pytest.raises(OSError):
        os.fstat(fd)
    held.close()  # twice is harmless
    assert log.lines == [("info", f"cpu_wake_latency auto: holding a 0 us PM QoS request "
                                  f"on {path}")]


def test_the_wake_latency_request_not_wanted_touches_nothing(tmp_path: Any) -> None:
    log = _Log()
    path = tmp_path / "absent"
    assert hold_cpu_wake_latency("off", log, path=str(path)) is None
    assert log.lines == [] and not path.exists()


@pytest.mark.parametrize("setting,level", [("auto", "info"), ("on", "warning")])
def test_a_refused_wake_latency_request_is_logged_and_the_run_goes_on(
        tmp_path: Any, setting: str, level: str) -> None:
    """No device (another kernel) or no permission (not root): logged, naming the file
    and why; a warning only when it was asked for explicitly."""
    log = _Log()
    path = tmp_path / "no" / "cpu_dma_latency"
    assert hold_cpu_wake_latency(setting, log, path=str(path)) is None
    ((got_level, text),) = log.lines
    assert got_level == level and str(path) in text and "No such file" in text, log.lines


# ------------------------------------------------------------- service_after

class _Clock:
    def __init__(self) -> None:
        self.ns = 0

    def __call__(self) -> int:
        return self.ns


def _service_after_loop(node: Any, after: bool) -> tuple[HotLoop, Any, Any, _Clock, list[str]]:
    events: list[str] = []
    answered_pub = node.create_publisher(Imu, "hot_answered", QOS_SAMPLES)
    other_pub = node.create_publisher(Imu, "hot_other", QOS_SAMPLES)
    answered = node.create_subscription(Imu, "hot_answered", lambda m: events.append("answered"),
                                        QOS_SAMPLES, raw=True)
    other = node.create_subscription(Imu, "hot_other", lambda m: events.append("other"),
                                     QOS_SAMPLES, raw=True)
    clock = _Clock()
    hot = HotLoop(node, [answered, other], service_period=0.02, quiet_gc=False,
                  service_after=[answered] if after else (), clock=clock)
    hot.service = lambda budget=8: events.append("service")  # type: ignore[method-assign]
    end = time.monotonic() + 10.0
    while min(answered_pub.get_subscription_count(), other_pub.get_subscription_count()) < 1 \
            and time.monotonic() < end:
        time.sleep(0.01)
    return hot, answered_pub, other_pub, clock, events


def _deliver(hot: HotLoop, pub: Any, events: list[str], what: str) -> None:
    pub.publish(ImuEncoder("sprung_mass").encode(0, 0, 0.0))
    end = time.monotonic() + 10.0
    while what not in events and time.monotonic() < end:
        hot.spin(0.05)
    assert what in events, events


def test_service_after_runs_right_after_an_answered_sample_not_before_a_wait(node: Any) -> None:
    """Why: a service() call as the next sample arrives delays its answer."""
    hot, answered_pub, other_pub, clock, events = _service_after_loop(node, after=True)
    try:
        clock.ns = 1_000_000
        hot.spin(0.0)
        assert events == []  # due (never serviced), but no answer yet and not overdue
        _deliver(hot, other_pub, events, "other")
        assert events == ["other"]  # another input's sample does not open the idle time
        _deliver(hot, answered_pub, events, "answered")
        assert events == ["other", "answered", "service"]  # after the sample, in that spin
        events.clear()
        clock.ns += 1_000_000  # 1 ms later: not due again
        _deliver(hot, answered_pub, events, "answered")
        assert events == ["answered"]
        events.clear()
        clock.ns += 25_000_000  # past the period: due, but it waits for an answer...
        hot.spin(0.0)
        assert events == []
        clock.ns += 20_000_000  # ...until one more period has passed without one
        hot.spin(0.0)
        assert events == ["service"]
    finally:
        hot.close()


def test_without_service_after_service_runs_before_the_wait_when_due(node: Any) -> None:
    hot, answered_pub, _other, clock, events = _service_after_loop(node, after=False)
    try:
        hot.spin(0.0)
        assert events == ["service"]  # due at start
        events.clear()
        _deliver(hot, answered_pub, events, "answered")
        assert events == ["answered"]  # not due: 0 ns on the clock since
        clock.ns = 20_000_000
        hot.spin(0.0)
        assert events == ["answered", "service"]
    finally:
        hot.close()


def test_a_failed_wake_latency_write_holds_nothing_and_says_so() -> None:
    """/dev/full opens and refuses every write (ENOSPC): the request is not held."""
    if not os.access("/dev/full", os.W_OK):
        pytest.skip("no writable /dev/full")
    log = _Log()
    assert hold_cpu_wake_latency("auto", log, path="/dev/full") is None
    ((level, text),) = log.lines
    assert level == "warning" and "writing /dev/full failed" in text, log.lines
