"""loop.realtime.RealtimeLoop with a fake clock: which answer every tick steps with.

The controller is scripted: its answer to sample k arrives `latency(k)` after
the plant published k (None: never). The plant records the voltage of every
step, so each test asserts the decisions tick by tick and the exact counters.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from loop_fakes import MS, US, FakeIO, RecordingPlant
from pneumatic_suspension_ros.loop.answers import AnswerStore
from pneumatic_suspension_ros.loop.handshake import Handshake
from pneumatic_suspension_ros.loop.ports import LoopEnd
from pneumatic_suspension_ros.loop.realtime import RealtimeLoop
from pneumatic_suspension_ros.loop.road import RoadInput
from pneumatic_suspension_ros.loop.stats import PlantStats

WINDOW = 800 * US


def volts(k: int) -> float:
    return 1.0 + k


def run(n: int, delay: int, latency: Callable[[int], int | None], *,
        active: bool = True, publish_cost: Callable[[int], int] = lambda k: 0,
        road_missing: frozenset[int] = frozenset(),
        stop_at_ns: int | None = None,
        failsafe: tuple[int, int] | None = None) -> tuple[RealtimeLoop, RecordingPlant, LoopEnd]:
    """`failsafe` (at_ns, index): a 0 V command stamped as the answer to `index`, arriving
    at `at_ns` (the controller's fail-safe, stamped ahead of the samples it had)."""
    st = PlantStats()
    answers, road = AnswerStore(st), RoadInput(st)
    io = FakeIO(publish_cost=publish_cost, stop_at_ns=stop_at_ns)
    for k in range(n + 1):
        if k not in road_missing:
            road.offer(k, 0.01 * k)  # the road is always ahead
    if failsafe is not None:
        at_ns, index = failsafe
        io.at(at_ns, lambda: answers.offer(index, 0.0, io.t_ns))

    def controller(k: int, _sample: object) -> None:
        lat = latency(k)
        if lat is not None:
            io.at(io.t_ns + lat, lambda: answers.offer(k, volts(k), io.t_ns))

    io.on_publish = controller
    plant = RecordingPlant()
    loop = RealtimeLoop(plant, io, Handshake(n, delay, active), road, answers, MS, WINDOW, st)
    return loop, plant, loop.run()


def test_d0_answers_within_the_window_are_applied_on_their_own_tick() -> None:
    loop, plant, end = run(10, 0, lambda k: 300 * US)
    assert end is LoopEnd.FINISHED and loop.k == 11
    assert plant.volts == [volts(k) for k in range(10)]
    st = loop.stats
    assert st.answers_on_time == 10 and st.late_answers == 0 and st.late_ticks == 0
    assert st.drift_ns == 0 and st.answers_missing == 0


def test_d0_an_answer_after_the_window_is_held_and_applied_one_tick_late() -> None:
    loop, plant, _ = run(6, 0, lambda k: 900 * US if k == 2 else 300 * US)
    # tick 2 holds answer 1; answer 2 came late, but answer 3 is in for tick 3
    assert plant.volts == [volts(0), volts(1), volts(1), volts(3), volts(4), volts(5)]
    st = loop.stats
    assert st.late_answers == 1 and st.answers_late == 1 and st.answers_superseded == 1
    assert st.answers_on_time == 5 and st.answers_missing == 0


def test_d1_gives_the_controller_the_whole_tick() -> None:
    # 1.5 ms: later than a d = 0 window, in time for the next tick's window
    loop, plant, _ = run(8, 1, lambda k: 1500 * US)
    assert plant.volts == [0.0] + [volts(k) for k in range(7)]  # k < d: 0 V
    st = loop.stats
    assert st.answers_on_time == 7 and st.late_answers == 0


def test_d1_late_and_missing_answers_hold_and_never_go_back() -> None:
    lat = {2: 1900 * US, 3: None}   # answer 2 at 3.9 ms: after tick 3's window (3.8 ms)
    loop, plant, _ = run(7, 1, lambda k: lat.get(k, 100 * US))
    # tick 3 needs answer 2 (late): holds 1; tick 4 needs 3 (never) and applies the
    # late 2, the newest older one; tick 5 applies 4, tick 6 applies 5
    assert plant.volts == [0.0, volts(0), volts(1), volts(1), volts(2), volts(4), volts(5)]
    st = loop.stats
    assert st.late_answers == 2 and st.answers_late == 1 and st.answers_missing == 1
    assert st.answers_on_time == 4 and st.answers_superseded == 0


def test_a_newer_answer_ends_the_wait_and_the_older_late_one_is_never_applied() -> None:
    lat = {2: 2500 * US, 3: None}   # answer 2 at 4.5 ms, after answer 4 (4.1 ms)
    loop, plant, _ = run(7, 1, lambda k: lat.get(k, 100 * US))
    # tick 4 stops waiting for answer 3 when 4 is in (4.1 ms), holds 1; tick 5 applies 4
    assert plant.volts == [0.0, volts(0), volts(1), volts(1), volts(1), volts(4), volts(5)]
    st = loop.stats
    assert st.late_answers == 2 and st.answers_late == 1 and st.answers_missing == 1
    assert st.answers_superseded == 1 and st.answers_on_time == 4
    io = loop.io
    assert isinstance(io, FakeIO) and dict(io.published)[5] == 5 * MS


def test_a_late_tick_is_caught_up_without_stretching_sim_time() -> None:
    # publishing sample 3 costs 3.5 ms (a stalled machine): ticks 4..6 start late
    loop, plant, end = run(10, 1, lambda k: 100 * US,
                           publish_cost=lambda k: 3500 * US if k == 3 else 0)
    assert end is LoopEnd.FINISHED
    io = loop.io
    assert isinstance(io, FakeIO)
    starts = dict(io.published)
    assert starts[10] == 10 * MS                 # back on the t0 + k*dt grid
    # caught up as fast as the answers come (100 us each), then on time
    assert [starts[k] for k in (4, 5, 6, 7)] == [6500 * US, 6600 * US, 6600 * US, 7 * MS]
    # closed loop through the catch-up: every tick stepped with the answer to k - 1
    assert plant.volts == [0.0] + [volts(k) for k in range(9)]
    st = loop.stats
    assert st.late_ticks == 2 and st.overruns == 1      # ticks 4 and 5 lagged >= 1 ms
    assert st.max_lag_sample == 4 and st.max_lag_ns == 2500 * US
    assert st.answers_on_time == 9 and st.late_answers == 0
    assert st.drift_ns == 0 and len(plant.steps) == 10


def stalled_run(controller_alive: bool, held_too: bool = False
                ) -> tuple[RealtimeLoop, RecordingPlant, FakeIO]:
    """The plant stalls 30 ms before sending sample 10; the controller (100 us per answer)
    trips meanwhile and sends a 0 V stamped 10 ticks ahead of the last sample it had.
    `held_too`: the stall held the controller as well, so its answer to sample 9 comes
    only after it (the whole host stopped)."""
    def latency(k: int) -> int | None:
        if held_too and k == 9:
            return 31 * MS + 50 * US  # sent at 9 ms, answered once the stall ends (40 ms)
        return 100 * US if controller_alive or k < 10 else None

    loop, plant, end = run(60, 1, latency, publish_cost=lambda k: 30 * MS if k == 10 else 0,
                           failsafe=(19 * MS + 500 * US, 19))
    assert end is LoopEnd.FINISHED
    assert isinstance(loop.io, FakeIO)
    return loop, plant, loop.io


def test_the_ticks_a_stalled_plant_catches_up_step_with_their_own_answers() -> None:
    """Not the held voltage, nor the 0 V the controller stamped ahead during the stall:
    that one lands on its own tick only (sample 19's answer, kept as the first in)."""
    loop, plant, io = stalled_run(controller_alive=True)
    want = [0.0] + [volts(k) for k in range(60)]
    want[20] = 0.0
    assert plant.volts == want[:60]
    starts = dict(io.published)
    assert starts[10] == starts[11] == 40 * MS and starts[12] == 40 * MS + 100 * US
    st = loop.stats
    assert st.answers_duplicate == 1 and st.answers_stale == 0 and st.late_answers == 0
    assert st.overruns == 1 and st.drift_ns == 0


def test_a_stall_that_held_the_controller_too_is_caught_up_closed_loop() -> None:
    """Tick 10's answer (to 9) was due before the plant resumed: held, but that says
    nothing about the controller, so tick 11 still waits for the answer to 10."""
    loop, plant, io = stalled_run(controller_alive=True, held_too=True)
    want = [0.0] + [volts(k) for k in range(60)]
    want[10], want[20] = volts(8), 0.0
    assert plant.volts == want[:60]
    st = loop.stats
    assert st.late_answers == 1 and st.answers_late == 1 and st.answers_stale == 0


def test_a_dead_controller_does_not_slow_the_catch_up() -> None:
    """Its last answer is 9's: tick 11 waits d ticks and the window for answer 10, and the
    rest of the catch-up does not wait at all."""
    loop, plant, io = stalled_run(controller_alive=False)
    starts = dict(io.published)
    assert starts[12] == 40 * MS + 1 * MS + WINDOW      # sample 10 sent + d ticks + window
    assert all(starts[k] == starts[12] for k in range(13, 42))  # then back to back
    assert starts[42] == 42 * MS
    assert plant.volts[:11] == [0.0] + [volts(k) for k in range(10)]
    assert plant.volts[11:20] == [volts(9)] * 9 and plant.volts[20:] == [0.0] * 40
    assert loop.stats.drift_ns == 0


def test_missing_road_samples_hold_the_last_height() -> None:
    loop, plant, _ = run(5, 1, lambda k: 100 * US, road_missing=frozenset({2, 3}))
    assert [h for _, h in plant.steps] == pytest.approx([0.0, 0.01, 0.01, 0.01, 0.04])
    assert loop.stats.road_held == 2


def test_passive_never_waits_and_applies_zero_volts() -> None:
    loop, plant, _ = run(5, 0, lambda k: None, active=False)
    assert plant.volts == [0.0] * 5
    assert loop.stats.late_answers == 0 and loop.stats.answers_missing == 0


def test_a_stop_between_ticks_ends_the_run_without_a_drift_figure() -> None:
    loop, plant, end = run(100, 1, lambda k: 100 * US, stop_at_ns=20 * MS + 1)
    assert end is LoopEnd.STOPPED
    assert loop.k == 21 and len(plant.steps) == 21
    assert math.isnan(loop.stats.drift_ms)


def test_a_paused_run_resumes_at_its_sample_with_the_clock_re_anchored() -> None:
    """The plant deactivated: nothing is sent after the stop; resumed, the next sample is
    the one it stopped at, due at once, and the pause is not lag (sim time stood still)."""
    loop, plant, end = run(200, 1, lambda k: 100 * US, stop_at_ns=50 * MS)
    assert end is LoopEnd.STOPPED
    stopped_at = loop.k
    sent = [k for k, _ in loop.io.published]
    assert sent == list(range(stopped_at)) and 40 <= stopped_at <= 51
    loop.io.t_ns += 3_000 * MS  # three seconds inactive
    loop.io.stop_at_ns = None
    assert loop.run() is LoopEnd.FINISHED
    sent = [k for k, _ in loop.io.published]
    assert sent == list(range(201)), "a sample sent twice or skipped"
    assert loop.stats.max_lag_ns < MS and loop.stats.late_ticks == 0
    assert len(plant.steps) == 200


def test_a_busy_wait_at_the_tick_s_end_changes_no_decision_and_starts_ticks_on_time() -> None:
    """tick_spin_us: the same voltages tick by tick, each tick begun within one clock
    reading of its deadline; a spin longer than the tick is refused."""
    def spun(spin_ns: int) -> tuple[RealtimeLoop, RecordingPlant]:
        st = PlantStats()
        answers, road = AnswerStore(st), RoadInput(st)
        io = FakeIO(read_cost_ns=1 * US)
        for k in range(9):
            road.offer(k, 0.01 * k)
        io.on_publish = lambda k, _s: io.at(io.t_ns + 300 * US,
                                            lambda: answers.offer(k, volts(k), io.t_ns))
        plant = RecordingPlant()
        loop = RealtimeLoop(plant, io, Handshake(8, 1, True), road, answers, MS, WINDOW, st,
                            spin_ns=spin_ns)
        assert loop.run() is LoopEnd.FINISHED
        return loop, plant

    (plain, p0), (spinning, p1) = spun(0), spun(400 * US)
    assert p1.volts == p0.volts == [0.0] + [volts(k) for k in range(7)]
    assert spinning.stats.late_ticks == 0 and spinning.stats.answers_on_time == 7
    assert spinning.stats.max_lag_ns <= 2 * US   # the clock's readings, not a wake-up
    assert spinning.io.reads > plain.io.reads + 8 * 300  # ~400 readings a tick
    with pytest.raises(ValueError, match="spin_ns: 1000001"):
        RealtimeLoop(RecordingPlant(), FakeIO(), Handshake(1, 1, True), RoadInput(PlantStats()),
                     AnswerStore(PlantStats()), MS, WINDOW, PlantStats(), spin_ns=MS + 1)
