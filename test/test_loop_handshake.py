"""loop.handshake: which sample waits for which answer; the lockstep loop vs the offline core.

The lockstep loop is driven by a fake clock and a controller played in
process (model.laws on each published sample, answers delivered after a
scripted latency, out of order or in bursts): whatever the arrival pattern,
the samples equal model.simulate.run_closed_loop bit for bit, for d = 0, 1, 2.
"""

from __future__ import annotations

import random

import numpy as np
import pytest

from loop_fakes import MS, US, FakeIO, RecordingPlant
from nodes_support import paper_config
from pneumatic_suspension_ros.loop.answers import AnswerStore
from pneumatic_suspension_ros.loop.handshake import Handshake, LockstepLoop
from pneumatic_suspension_ros.loop.ports import LoopEnd
from pneumatic_suspension_ros.loop.road import RoadInput
from pneumatic_suspension_ros.loop.stats import PlantStats
from pneumatic_suspension_ros.model.laws import make_law
from pneumatic_suspension_ros.model.params import SuiteConfig
from pneumatic_suspension_ros.model.plant import PlantSample
from pneumatic_suspension_ros.model.road import make_road
from pneumatic_suspension_ros.model.simulate import build_plant, run_closed_loop, sensor_reading

STALL = 10_000 * MS


def test_answer_for_each_tick_with_delay() -> None:
    assert [Handshake(4, 0, True).answer_for(k) for k in range(5)] == [0, 1, 2, 3, 4]
    assert [Handshake(4, 1, True).answer_for(k) for k in range(5)] == [None, 0, 1, 2, 3]
    assert [Handshake(4, 2, True).answer_for(k) for k in range(5)] == [None, None, 0, 1, 2]
    assert [Handshake(4, 0, False).answer_for(k) for k in range(5)] == [None] * 5
    assert Handshake(4, 1, True).answers_used() == 3
    assert Handshake(2, 5, True).answers_used() == 0


def test_bad_handshake_values_are_refused_naming_them() -> None:
    with pytest.raises(ValueError, match="delay: -1"):
        Handshake(4, -1, True)
    with pytest.raises(ValueError, match="n_steps: -2"):
        Handshake(-2, 0, True)
    with pytest.raises(ValueError, match="k: 5"):
        Handshake(4, 0, True).answer_for(5)


def lockstep(cfg: SuiteConfig, latency, *, plant=None, deliver_road: bool = True,
             stop_at_ns: int | None = None):
    """Run the lockstep loop in process; (loop, published samples, end)."""
    st = PlantStats()
    answers, road = AnswerStore(st), RoadInput(st)
    io = FakeIO(stop_at_ns=stop_at_ns)
    law = make_law(cfg.controller, cfg.run.dt)
    heights = make_road(cfg.road, cfg.run.dt, cfg.run.duration)
    n = cfg.n_steps
    if deliver_road:
        for k in range(n + 1):
            road.offer(k, heights.height_at(k))
    samples: list[PlantSample] = []

    def controller(k: int, s: PlantSample) -> None:  # answers every sample, in order
        samples.append(s)
        lat = latency(k)
        if lat is not None:
            # a RecordingPlant's sample is its tick count: answer 1 V + k
            u = law.update(sensor_reading(s)) if isinstance(s, PlantSample) else 1.0 + k
            io.at(io.t_ns + lat, lambda: answers.offer(k, u, io.t_ns))

    io.on_publish = controller
    hs = Handshake(n, cfg.run.delay_ticks, True)
    loop = LockstepLoop(plant or build_plant(cfg), io, hs, road, answers, STALL, cfg.run.dt)
    return loop, samples, loop.run()


def config(delay: int, duration: float = 0.3) -> SuiteConfig:
    cfg = paper_config("case3_step_integrated", duration=duration, mode="lockstep")
    return cfg.replace(run=cfg.run.replace(actuation_delay_ticks=float(delay)),
                       road=cfg.road.replace(start_time=0.01))


def scripted_latency(seed: int):
    """Jittered answers: mostly 0.2-0.6 ms, every 7th held 5 ms (a burst follows)."""
    rng = random.Random(seed)
    return lambda k: 5 * MS if k % 7 == 3 else rng.randrange(200, 600) * US


#: (max_answer_burst, answers_out_of_order) of scripted_latency, by d (counted once, exact)
BURSTS = {0: (1, 0), 1: (2, 82), 2: (3, 119)}


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_lockstep_equals_the_offline_core_bit_for_bit(delay: int) -> None:
    cfg = config(delay)
    loop, samples, end = lockstep(cfg, scripted_latency(delay))
    assert end is LoopEnd.FINISHED and loop.k == cfg.n_steps + 1
    ref = run_closed_loop(cfg).series
    got = np.array([s.values() for s in samples])
    for i, name in enumerate(PlantSample.field_names()):
        assert np.array_equal(got[:, i], ref[name]), name
    st = loop.answers.stats
    assert st.answers_on_time == cfg.n_steps + 1 - delay  # sample N's answer is waited for too
    assert st.late_answers == 0 and st.answers_missing == 0
    # d = 0 waits for every answer before the next sample: no overlap, no burst;
    # with d >= 1 the next answers overtake a held one and pile up behind it
    assert (st.max_answer_burst, st.answers_out_of_order) == BURSTS[delay]


def test_delay_changes_the_run() -> None:
    """d is not a no-op: one tick of delay moves the integrated run's samples."""
    a = run_closed_loop(config(0)).series["sprung_accel"]
    b = run_closed_loop(config(1)).series["sprung_accel"]
    assert not np.array_equal(a, b)


def test_the_answers_to_the_last_d_samples_are_not_waited_for() -> None:
    cfg = config(1, duration=0.01)
    n = cfg.n_steps
    plant = RecordingPlant()
    # the controller never answers sample N: d = 1 does not need it
    loop, _, end = lockstep(cfg, lambda k: None if k == n else 100 * US, plant=plant)
    assert end is LoopEnd.FINISHED and len(plant.steps) == n
    assert plant.volts == [0.0] + [1.0 + k for k in range(n - 1)]  # k < d: 0 V
    cfg0 = config(0, duration=0.01)
    # d = 0 waits for the answer to sample N (today's order): a stall
    loop, _, end = lockstep(cfg0, lambda k: None if k == n else 100 * US)
    assert end is LoopEnd.STALLED
    assert "no valve_voltage for sample 10" in loop.stall_message


def test_a_missing_answer_stalls_after_exactly_stall_timeout() -> None:
    cfg = config(1, duration=0.02)
    loop, _, end = lockstep(cfg, lambda k: None if k == 5 else 100 * US)
    assert end is LoopEnd.STALLED and loop.k == 6  # sample 6 waits for answer 5
    assert loop.stall_message == ("lockstep stalled: no valve_voltage for sample 5 "
                                  "(t=0.005 s) within 10 s")
    io = loop.io
    assert isinstance(io, FakeIO)
    assert io.t_ns - dict(io.published)[6] == STALL


def test_a_missing_road_sample_stalls() -> None:
    cfg = config(0, duration=0.02)
    loop, _, end = lockstep(cfg, lambda k: 100 * US, deliver_road=False)
    assert end is LoopEnd.STALLED and loop.k == 0
    assert loop.stall_message.startswith("lockstep stalled: no road_height for sample 0 ")


def test_a_stop_while_waiting_ends_the_loop() -> None:
    cfg = config(0, duration=0.02)
    loop, _, end = lockstep(cfg, lambda k: None if k == 3 else 100 * US,
                            stop_at_ns=500 * MS)
    assert end is LoopEnd.STOPPED and loop.k == 3
    assert loop.stall_message == ""


@pytest.mark.parametrize("delay", [0, 1])
def test_a_paused_and_resumed_run_equals_the_offline_core_and_sends_no_sample_twice(
        delay: int) -> None:
    """A deactivated plant: the loop stops before its next tick (STOPPED), a later run()
    resumes at that sample; lockstep is driven by indices, so the run is unchanged."""
    cfg = config(delay)
    loop, samples, end = lockstep(cfg, scripted_latency(delay), stop_at_ns=40 * MS)
    assert end is LoopEnd.STOPPED and 0 < loop.k < cfg.n_steps
    paused_at = len(loop.io.published)
    loop.io.t_ns += 5_000 * MS  # a long pause: lockstep does not care
    loop.io.stop_at_ns = None
    assert loop.run() is LoopEnd.FINISHED and loop.k == cfg.n_steps + 1
    indices = [k for k, _ in loop.io.published]
    assert indices == list(range(cfg.n_steps + 1)), "a sample sent twice or skipped"
    assert 0 < paused_at < len(indices)
    ref = run_closed_loop(cfg).series
    got = np.array([s.values() for s in samples])
    for i, name in enumerate(PlantSample.field_names()):
        assert np.array_equal(got[:, i], ref[name]), name
