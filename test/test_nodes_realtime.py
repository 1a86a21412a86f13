"""Realtime (hardware-in-the-loop) mode: the loop closes against the steady clock.

Road: the paper's sine (0.05 m) at 3 rad/s instead of 1 rad/s, pneumatic and
integrated; 1.5 s in the default test, 3 s in the `realtime` one (whose
figures, the share of late answers among them, are a run of that length).
The default test checks behaviour only: every node exits 0,
the plant ticks every sample, the metrics node accounts for what it got (each
sample it counted was one the plant sent, in order, gaps counted as missing,
complete only with the final one), the controller's voltages reach the plant
(integrated) and none is applied without a valve (pneumatic), every tick that
needed an answer applied it or held and counted that, and the metrics equal
the offline core when nothing was held, else are within the catch-up's
targets. Whether a normal-priority metrics node received every sample, and
how well the loop kept time (drift, the share of answers in time, closeness
to the offline core), depend on this machine's load: that is the `realtime`
test (`make test-realtime`, on a quiet machine).

The offline counterpart of a realtime run is the core at the same actuation
delay d = 1 (RunParams.delay_ticks: a realtime answer acts from the next
tick): a run whose answers and road samples were all in time equals it; each
late one holds the last value a tick longer.
"""

from __future__ import annotations

import os
import re

import pytest

from nodes_support import SuiteRun, assert_answered_or_held, describe, paper_config, run_suite
from pneumatic_suspension_ros.model.params import SuiteConfig
from pneumatic_suspension_ros.model.simulate import run_closed_loop

pytestmark = pytest.mark.timeout(150)

DURATION = 3.0  # the realtime test's runs
#: the behaviour test's runs: what it checks holds for any length; half the wall time
BEHAVIOUR_DURATION = 1.5
CONFIGURATIONS = ("pneumatic", "integrated")
#: realtime as on a rig: the loop's processes at SCHED_FIFO, so a busy CI
#: neighbour cannot delay the controller's answers (refused without root: the
#: nodes warn and run at normal priority)
RT = ["-p", "sched_priority:=20"]


def sine_config(configuration: str, duration: float = DURATION) -> SuiteConfig:
    cfg = paper_config(f"case1_sine_{configuration}", duration=duration, mode="realtime")
    return cfg.replace(road=cfg.road.replace(frequency=3.0))


def run_realtime(spawn, install_exe, tmp_path, every_sample: bool = False,
                 duration: float = DURATION) -> dict[str, SuiteRun]:
    """Both configurations as four realtime processes each; checks they completed.

    ``every_sample``: the metrics node (normal priority) must also have received
    every sample, which only a machine with time to spare guarantees.
    """
    runs = {}
    for configuration in CONFIGURATIONS:
        cfg = sine_config(configuration, duration)
        n = cfg.n_steps + 1
        run = run_suite(spawn, install_exe, tmp_path, cfg, f"rt_{configuration}",
                        extra={"plant": RT, "pi_controller": RT, "road_profile": RT})
        assert run.codes == {"plant": 0, "rms_metrics": 0, "pi_controller": 0,
                             "road_profile": 0}, describe(run)
        # catch-up, never a skipped tick: every sample was stepped (and published)
        assert run.stats["samples"] == n, run.stats
        # the metrics node's account of them: no more than were sent, each counted once in
        # order (a gap counted as missing), complete exactly when the final one came
        doc = run.metrics
        assert doc["samples_expected"] == n, doc
        assert 0 < doc["samples"] <= n and doc["samples"] + doc["missing"] <= n, doc
        if doc["complete"]:
            assert doc["samples"] + doc["missing"] == n, doc
        if every_sample:
            assert doc["complete"] and doc["missing"] == 0, describe(run)
            assert doc["samples"] == n, doc
        runs[configuration] = run
    return runs


def test_realtime_loop_closes(spawn, install_exe, tmp_path):
    runs = run_realtime(spawn, install_exe, tmp_path, duration=BEHAVIOUR_DURATION)
    integrated, pneumatic = runs["integrated"], runs["pneumatic"]
    # the controller's voltages reached the plant: the plant timed answers to its
    # samples and suspension_state carries the voltages it applied
    assert integrated.stats["latency_samples"] > 0, integrated.stats
    if len(os.sched_getaffinity(0)) >= 2:  # cpu_affinity auto: the plant pinned in realtime
        assert re.search(r"plant pinned to CPU \d+", integrated.logs["plant"]), \
            integrated.logs["plant"][-800:]
        assert "pinned" not in integrated.logs["pi_controller"]  # auto leaves it free
    # cpu_wake_latency auto: both loop nodes hold the PM QoS request where it is allowed,
    # and say why not where it is not
    said = ("holding a 0 us PM QoS request on /dev/cpu_dma_latency"
            if os.access("/dev/cpu_dma_latency", os.W_OK) else "/dev/cpu_dma_latency refused")
    for node in ("plant", "pi_controller"):
        assert f"cpu_wake_latency auto: {said}" in integrated.logs[node], \
            integrated.logs[node][-800:]
    assert integrated.metrics["metrics"]["valve_voltage_rms"] > 0.0
    assert integrated.metrics["metrics"]["actuator_force_rms"] > 0.0
    # no valve in the pneumatic configuration: nothing applied, nothing refused as bad
    assert pneumatic.metrics["metrics"]["valve_voltage_rms"] == 0.0
    assert pneumatic.stats["rejected_voltages"] == 0, pneumatic.stats
    for configuration, run in runs.items():
        assert_answered_or_held(run.stats)
        assert_tracks_the_offline_core(run, sine_config(configuration, BEHAVIOUR_DURATION))


def assert_tracks_the_offline_core(run: SuiteRun, cfg: SuiteConfig) -> None:
    """The metrics against the core at d = 1 (a realtime answer acts from the next tick):
    equal to rounding when nothing was held, else within the targets the catch-up is
    measured against (scripts/bench_realtime_model.py TARGETS: RMS 10 %, max 25 %)."""
    st, doc = run.stats, run.metrics
    offline = run_closed_loop(cfg, record=False).metrics
    got = doc["metrics"]
    held = st["late_answers"] + st["road_held"] + doc["samples_expected"] - doc["samples"]
    print(f"realtime {cfg.configuration.value}: {held} held or missed; realtime / offline "
          + ", ".join(f"{k} {doc['metrics'][k] / offline[k]:.5f}" for k in
                      ("sprung_accel_rms", "sprung_displacement_rms", "sprung_displacement_max")))
    for key, rel in (("sprung_accel_rms", 0.10), ("sprung_displacement_rms", 0.10),
                     ("sprung_displacement_max", 0.25)):
        assert got[key] == pytest.approx(offline[key], rel=1e-9 if not held else rel), (
            cfg.configuration.value, key, held, st)


@pytest.mark.realtime
def test_realtime_loop_keeps_time_and_tracks_the_offline_core(spawn, install_exe, tmp_path):
    offline = {c: run_closed_loop(sine_config(c), record=False).metrics for c in CONFIGURATIONS}
    runs = run_realtime(spawn, install_exe, tmp_path, every_sample=True)
    for configuration, run in runs.items():
        st = run.stats
        print(f"realtime {configuration}: drift {st['drift_ms']:.2f} ms, "
              f"{st['latency_samples']}/{st['samples']} answers timed, late answers "
              f"{st['late_answers']}, road held {st['road_held']}, overruns {st['overruns']}")
        # sim time kept up with the wall clock (catch-up, never stretched)
        assert abs(st["drift_ms"]) < 20.0, st
    n = sine_config("integrated").n_steps + 1
    assert runs["integrated"].stats["latency_samples"] > 0.9 * n
    rt = {c: r.metrics["metrics"]["sprung_accel_rms"] for c, r in runs.items()}
    print("realtime / offline RMS sprung acceleration:",
          {c: round(rt[c] / offline[c]["sprung_accel_rms"], 5) for c in rt})
    # late answers and road samples hold the last value a tick longer: close, not equal
    assert rt["integrated"] == pytest.approx(offline["integrated"]["sprung_accel_rms"], rel=0.05)
    assert rt["pneumatic"] == pytest.approx(offline["pneumatic"]["sprung_accel_rms"], rel=0.02)
