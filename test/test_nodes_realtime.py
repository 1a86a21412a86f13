"""Realtime (hardware-in-the-loop) mode: the loop closes against the steady clock.

Road: the paper's sine (0.05 m) at 3 rad/s instead of 1 rad/s, 3 s. Why this
road: with the integrated gains of the configs (kp 0.7665, Ti 0.1499 s) the
actuator lowers the RMS sprung acceleration only at low frequency; offline,
over 3 s, integrated/pneumatic is 0.84 at 3 rad/s but 1.0 on the 1 rad/s sine
(whose transient dominates a short run), 1.15 on the random road and 1.12 on
the step. The test checks that premise offline first.
"""

from __future__ import annotations

import pytest

from nodes_support import describe, paper_config, run_suite
from pneumatic_suspension_ros.model.simulate import run_closed_loop

pytestmark = pytest.mark.timeout(150)

DURATION = 3.0
#: realtime as on a rig: the loop's processes at SCHED_FIFO, so a busy CI
#: neighbour cannot delay the controller's answers (refused without root: the
#: nodes warn and run at normal priority)
RT = ["-p", "sched_priority:=20"]


def sine_config(configuration: str):
    cfg = paper_config(f"case1_sine_{configuration}", duration=DURATION, mode="realtime")
    return cfg.replace(road=cfg.road.replace(frequency=3.0))


def test_realtime_loop_closes_and_the_actuator_helps(spawn, install_exe, tmp_path):
    offline = {c: run_closed_loop(sine_config(c), record=False).metrics
               for c in ("pneumatic", "integrated")}
    assert offline["integrated"]["sprung_accel_rms"] < 0.9 * offline["pneumatic"]["sprung_accel_rms"]

    runs = {}
    for configuration in ("pneumatic", "integrated"):
        cfg = sine_config(configuration)
        run = run_suite(spawn, install_exe, tmp_path, cfg, f"rt_{configuration}",
                        extra={"plant": RT, "pi_controller": RT, "road_profile": RT})
        assert run.codes == {"plant": 0, "rms_metrics": 0, "pi_controller": 0,
                             "road_profile": 0}, describe(run)
        assert run.metrics["complete"] and run.metrics["missing"] == 0, describe(run)
        st = run.stats
        assert st["samples"] == cfg.n_steps + 1
        # sim time kept up with the wall clock (catch-up, never stretched)
        assert abs(st["drift_ms"]) < 20.0, st
        runs[configuration] = run

    integrated, pneumatic = runs["integrated"], runs["pneumatic"]
    # the controller's voltages reached the plant: suspension_state carries them
    assert integrated.metrics["metrics"]["valve_voltage_rms"] > 0.0
    assert integrated.stats["latency_samples"] > 0.9 * (sine_config("integrated").n_steps + 1)
    assert pneumatic.metrics["metrics"]["valve_voltage_rms"] == 0.0
    rt = {c: r.metrics["metrics"]["sprung_accel_rms"] for c, r in runs.items()}
    assert rt["integrated"] < rt["pneumatic"], rt
    # an answer later than the plant's answer_window is replaced by the last one held,
    # a sample of extra delay: close to offline, not equal
    assert rt["integrated"] == pytest.approx(offline["integrated"]["sprung_accel_rms"], rel=0.15)
    assert rt["pneumatic"] == pytest.approx(offline["pneumatic"]["sprung_accel_rms"], rel=0.02)
