"""report: bags of offline runs give back the offline runner's metrics, table, CSV and plots."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from pneumatic_suspension_ros import report
from pneumatic_suspension_ros.bag import BagWriter
from pneumatic_suspension_ros.model import PlantSample, run_closed_loop
from pneumatic_suspension_ros.model.metrics import PAPER_KEYS
from pneumatic_suspension_ros.model.paper import paper_suite_config

TS = get_typestore(Stores.ROS2_JAZZY)
JointState = TS.types["sensor_msgs/msg/JointState"]
Header = TS.types["std_msgs/msg/Header"]
Time = TS.types["builtin_interfaces/msg/Time"]
T0 = 1_750_000_000_000_000_000


def _state_msg(k: int, dt_ns: int, names: list[str], values: list[float]) -> bytes:
    sec, nsec = divmod(k * dt_ns, 1_000_000_000)
    msg = JointState(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id="quarter_car"),
                     name=names, position=np.array(values, dtype=np.float64),
                     velocity=np.zeros(0), effort=np.zeros(0))
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def bag_of_simulation(path, case: str, configuration: str, duration: float | None = None,
                      shuffle: bool = False):
    """A bag whose suspension_state carries the offline run's samples, as the plant publishes."""
    cfg = paper_suite_config(case, configuration)
    if duration is not None:
        cfg = cfg.replace(run=cfg.run.replace(duration=duration))
    sim = run_closed_loop(cfg)
    names = [n for n in PlantSample.field_names() if n != "t"]
    n = len(sim.series["t"])
    dt_ns = round(cfg.run.dt * 1e9)
    order = list(range(n))
    if shuffle:  # receive order need not be stamp order: the report sorts by stamp
        rng = np.random.default_rng(3)
        for i in range(0, n - 5, 5):
            j = i + int(rng.integers(0, 5))
            order[i], order[j] = order[j], order[i]
    with BagWriter(path, custom_data={"case": case, "configuration": configuration}) as w:
        w.add_topic("/suspension_state", "sensor_msgs/msg/JointState")
        w.add_topic("/road_height", "geometry_msgs/msg/PointStamped")
        for i, k in enumerate(order):
            values = [float(sim.series[name][k]) for name in names]
            w.write("/suspension_state", _state_msg(k, dt_ns, names, values), T0 + i * dt_ns)
    return sim


@pytest.fixture(scope="module")
def step_bags(tmp_path_factory):
    base = tmp_path_factory.mktemp("bags")
    sims = {}
    for conf in ("passive", "pneumatic", "integrated"):
        sims[conf] = bag_of_simulation(base / f"step_{conf}", "step", conf)
    return base, sims


def test_report_metrics_equal_offline_runner(step_bags):
    base, sims = step_bags
    for conf, sim in sims.items():
        run = report.load_run(base / f"step_{conf}")
        assert run.source == "suspension_state"
        assert len(run.t) == len(sim.series["t"])
        for key, value in sim.metrics.items():
            assert run.metrics[key] == pytest.approx(value, rel=1e-12, abs=1e-12), key


def test_samples_are_ordered_by_stamp_not_arrival(tmp_path):
    sim = bag_of_simulation(tmp_path / "shuffled", "step", "integrated", duration=0.3,
                            shuffle=True)
    run = report.load_run(tmp_path / "shuffled")
    assert np.all(np.diff(run.t) > 0)
    assert run.metrics["sprung_accel_wk_rms"] == pytest.approx(
        sim.metrics["sprung_accel_wk_rms"], rel=1e-12)


def test_write_report_outputs(step_bags, tmp_path):
    base, sims = step_bags
    runs = [report.load_run(base / f"step_{c}") for c in ("passive", "pneumatic", "integrated")]
    assert [r.label for r in runs] == ["step Pa", "step Pn", "step I-Pn"]
    out = report.write_report(runs, tmp_path / "out")

    md = out["markdown"].read_text()
    for r in runs:
        assert f"| {r.label} |" in md
    for _, label in PAPER_KEYS:
        assert label.replace("|", "\\|") in md
    assert "Against the paper" in md and "/ 73.42" in md  # Pa step max displacement

    data = json.loads(out["json"].read_text())
    assert [r["label"] for r in data["runs"]] == [r.label for r in runs]
    got = data["runs"][2]["metrics"]["sprung_displacement_max_mm"]
    assert got == pytest.approx(sims["integrated"].metrics["sprung_displacement_max_mm"])

    with out["csv:step I-Pn"].open() as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "t" and "sprung_accel" in rows[0] and "valve_voltage" in rows[0]
    assert len(rows) - 1 == len(sims["integrated"].series["t"])
    col = rows[0].index("sprung_accel")
    assert float(rows[10][col]) == sims["integrated"].series["sprung_accel"][9]

    png = out["plot"].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_cli_main(step_bags, tmp_path, capsys):
    base, _ = step_bags
    rc = report.main([str(base / "step_passive"), str(base / "step_integrated"),
                      "-o", str(tmp_path / "r"), "--label", "Pa", "--label", "I-Pn",
                      "--no-plots", "--format", "json"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    assert [r["label"] for r in printed["runs"]] == ["Pa", "I-Pn"]
    assert (tmp_path / "r" / "report.md").exists()
    assert not (tmp_path / "r" / "timeseries.png").exists()


def test_cli_bad_bag_names_path(tmp_path, capsys):
    missing = tmp_path / "no_such_bag"
    assert report.main([str(missing), "-o", str(tmp_path / "r")]) == 1
    assert str(missing) in capsys.readouterr().err


def test_bag_without_suspension_state_uses_single_topics(tmp_path):
    pt = TS.types["geometry_msgs/msg/PointStamped"]
    point = TS.types["geometry_msgs/msg/Point"]
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/sprung_displacement", "geometry_msgs/msg/PointStamped")
        for k in range(100):
            m = pt(header=Header(stamp=Time(sec=0, nanosec=k * 1_000_000), frame_id=""),
                   point=point(x=0.0, y=0.0, z=0.01 * math.sin(k / 10)))
            w.write("/sprung_displacement", bytes(TS.serialize_cdr(m, pt.__msgtype__)),
                    T0 + k * 1_000_000)
    run = report.load_run(tmp_path / "b")
    assert run.source == "single topics"
    expected = max(abs(0.01 * math.sin(k / 10)) for k in range(100)) * 1e3
    assert run.metrics["sprung_displacement_max_mm"] == pytest.approx(expected)
    assert math.isnan(run.metrics["actuator_force_rms"])
    assert "–" in report.markdown_table([run])
