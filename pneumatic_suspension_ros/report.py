"""Turn recorded runs (rosbag2 MCAP bags) into the paper's table, plots and CSV.

    pneumatic-suspension report runs/case2_pa runs/case2_pn runs/case2_ipn -o report/case2
    python -m pneumatic_suspension_ros.report BAG [BAG ...] [-o DIR] [--label NAME ...]

Why from `suspension_state`: the plant publishes every PlantSample field on it
as named values, once per 1 ms sample, stamped with the sample's sim time.
Feeding those samples, in stamp order, to the core's RunningMetrics gives the
same numbers as the live rms_metrics node and the offline runner (eq. 22 max
and RMS, suspension travel, dynamic tyre load, actuator force, ISO 2631-1 Wk
RMS). No rclpy: messages are decoded with rosbags, so a report can be made on
any machine.

Outputs in DIR: report.md (table), report.json (every metric of every run),
<label>.csv (the time series), timeseries.png (road, displacement,
acceleration, pressure, valve voltage, actuator force; all runs overlaid).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .bag.decode import Decoder
from .bag.errors import BagError
from .bag.reader import BagReader
from .model.metrics import PAPER_KEYS, RunningMetrics
from .model.paper import PAPER, PAPER_METRICS
from .model.plant import PlantSample

STATE_TOPIC = "suspension_state"
METRICS_TOPIC = "suspension_metrics"
SHORT = {"passive": "Pa", "pneumatic": "Pn", "integrated": "I-Pn"}

#: single-quantity topics (ARCHITECTURE.md) used when a bag has no suspension_state
FALLBACK_TOPICS = {
    "road_height": ("geometry_msgs/msg/PointStamped", lambda m: m.point.z),
    "sprung_displacement": ("geometry_msgs/msg/PointStamped", lambda m: m.point.z),
    "sprung_accel": ("sensor_msgs/msg/Imu", lambda m: m.linear_acceleration.z),
    "air_spring_pressure": ("sensor_msgs/msg/FluidPressure", lambda m: m.fluid_pressure),
    "valve_voltage": ("sensor_msgs/msg/JointState",
                      lambda m: float(m.effort[0]) if len(m.effort) else math.nan),
}

#: (series, axis label, scale) of the figure's panels
PANELS = (
    ("road_height", "road height [mm]", 1e3),
    ("sprung_displacement", "sprung displacement z1 [mm]", 1e3),
    ("sprung_accel", "sprung acceleration [m/s²]", 1.0),
    ("air_spring_pressure", "air spring pressure [kPa abs]", 1e-3),
    ("valve_voltage", "valve voltage [V]", 1.0),
    ("actuator_force", "actuator force F_A [N]", 1.0),
)


@dataclass
class RunData:
    """One recorded run: its time series and metrics."""

    label: str
    bag: Path
    t: np.ndarray
    series: dict[str, np.ndarray]
    metrics: dict[str, float]
    live_metrics: dict[str, float] | None = None
    source: str = STATE_TOPIC
    topic_counts: dict[str, int] = field(default_factory=dict)
    custom_data: dict[str, str] = field(default_factory=dict)

    @property
    def case(self) -> str | None:
        return self.custom_data.get("case")

    @property
    def configuration(self) -> str | None:
        return self.custom_data.get("configuration")


def _stamp_s(header: Any) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _find_topic(reader: BagReader, base: str, namespace: str | None) -> str | None:
    """The bag topic whose last name part is `base` (in `namespace` if given)."""
    if namespace is not None:
        want = "/" + "/".join(p for p in (namespace.strip("/"), base) if p)
        return want if want in reader.topics else None
    matches = sorted(t for t in reader.topics if t.rsplit("/", 1)[-1] == base)
    return matches[0] if matches else None


def _infer_dt(t: np.ndarray) -> float:
    if len(t) < 2:
        return 1e-3
    step = float(np.median(np.diff(t)))
    return step if step > 0 else 1e-3


def _read_state(reader: BagReader, decoder: Decoder, topic: str
                ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """suspension_state samples in stamp order (duplicates of a stamp: the last wins)."""
    by_stamp: dict[int, dict[str, float]] = {}
    for msg in reader.messages(topics=[topic]):
        js = decoder.decode(msg.data, msg.msgtype)
        stamp_ns = js.header.stamp.sec * 1_000_000_000 + js.header.stamp.nanosec
        values = {name: float(v) for name, v in zip(js.name, js.position)}
        values.setdefault("t", stamp_ns * 1e-9)
        by_stamp[stamp_ns] = values
    stamps = sorted(by_stamp)
    names: list[str] = []
    for s in stamps:
        for n in by_stamp[s]:
            if n not in names:
                names.append(n)
    series = {n: np.array([by_stamp[s].get(n, math.nan) for s in stamps]) for n in names}
    return series.pop("t"), series


def _read_fallback(reader: BagReader, decoder: Decoder, namespace: str | None
                   ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Join the single-quantity topics on their header stamps (a bag without suspension_state)."""
    columns: dict[str, dict[int, float]] = {}
    for name, (_msgtype, get) in FALLBACK_TOPICS.items():
        topic = _find_topic(reader, name, namespace)
        if topic is None:
            continue
        col: dict[int, float] = {}
        for msg in reader.messages(topics=[topic]):
            m = decoder.decode(msg.data, msg.msgtype)
            col[m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec] = float(get(m))
        columns[name] = col
    stamps = sorted(set().union(*[set(c) for c in columns.values()])) if columns else []
    t = np.array([s * 1e-9 for s in stamps])
    return t, {n: np.array([c.get(s, math.nan) for s in stamps]) for n, c in columns.items()}


def compute_metrics(t: np.ndarray, series: dict[str, np.ndarray],
                    dt: float | None = None) -> dict[str, float]:
    """RunningMetrics over the samples; quantities the bag lacks come out NaN."""
    dt = _infer_dt(t) if dt is None else dt
    rm = RunningMetrics(dt)
    fields = [f for f in PlantSample.field_names() if f != "t"]
    missing = [f for f in fields if f not in series]
    columns = [series.get(f) for f in fields]
    for k in range(len(t)):
        sample = {"t": float(t[k])}
        for name, col in zip(fields, columns):
            sample[name] = 0.0 if col is None or not math.isfinite(col[k]) else float(col[k])
        rm.update(sample)
    out = rm.summary()
    tracked_missing = {"sprung_displacement", "sprung_accel", "suspension_travel",
                       "tyre_force", "actuator_force", "valve_voltage"} & set(missing)
    alias = {"tyre_force": "dynamic_tyre_load"}
    for name in tracked_missing:
        key = alias.get(name, name)
        for k in list(out):
            if k.startswith(key + "_"):
                out[k] = math.nan
    if "sprung_accel" in missing:
        out["sprung_accel_wk_rms"] = math.nan
    return out


def _live_metrics(reader: BagReader, decoder: Decoder, namespace: str | None
                  ) -> dict[str, float] | None:
    topic = _find_topic(reader, METRICS_TOPIC, namespace)
    if topic is None:
        return None
    last = None
    for msg in reader.messages(topics=[topic]):
        last = msg
    if last is None:
        return None
    js = decoder.decode(last.data, last.msgtype)
    return {name: float(v) for name, v in zip(js.name, js.position)}


def default_label(bag: Path, custom: dict[str, str]) -> str:
    if custom.get("label"):
        return custom["label"]
    if custom.get("configuration"):
        short = SHORT.get(custom["configuration"], custom["configuration"])
        return f"{custom['case']} {short}" if custom.get("case") else short
    return bag.name or str(bag)


def load_run(bag: str | Path, label: str | None = None, *, namespace: str | None = None,
             dt: float | None = None) -> RunData:
    """Read one bag; raises BagError naming the bag if it has nothing to report."""
    reader = BagReader(bag)
    decoder = Decoder(reader)
    custom = dict(reader.metadata.custom_data) if reader.metadata else {}
    topic = _find_topic(reader, STATE_TOPIC, namespace)
    source = STATE_TOPIC
    if topic is not None:
        t, series = _read_state(reader, decoder, topic)
    else:
        t, series = _read_fallback(reader, decoder, namespace)
        source = "single topics"
    if len(t) == 0:
        raise BagError(bag, f"no {STATE_TOPIC} (nor road_height, sprung_displacement, "
                            "sprung_accel, ...) messages to report on")
    return RunData(label=label or default_label(Path(bag), custom), bag=Path(bag), t=t,
                   series=series, metrics=compute_metrics(t, series, dt),
                   live_metrics=_live_metrics(reader, decoder, namespace), source=source,
                   topic_counts=reader.topic_counts(), custom_data=custom)


# -- outputs --------------------------------------------------------------------------
def _cell(v: float | None) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.4g}"


def _md(text: str) -> str:
    """Escape "|" (the labels say |z1|) so it does not split a table cell."""
    return text.replace("|", "\\|")


def markdown_table(runs: Sequence[RunData]) -> str:
    """The paper-style table: one row per run, the paper's four columns first."""
    header = "| run | " + " | ".join(_md(label) for _, label in PAPER_KEYS) + " |"
    lines = [header, "|---" * (len(PAPER_KEYS) + 1) + "|"]
    for run in runs:
        cells = " | ".join(_cell(run.metrics.get(key)) for key, _ in PAPER_KEYS)
        lines.append(f"| {_md(run.label)} | {cells} |")
    return "\n".join(lines)


def paper_table(runs: Sequence[RunData]) -> str | None:
    """Ours beside the paper's Tables 3 and 4 for runs whose bag names case and configuration."""
    rows = [r for r in runs if (r.case, r.configuration) in PAPER]
    if not rows:
        return None
    names = dict(PAPER_KEYS)
    head = " | ".join(f"{_md(names.get(k, k))} ours / paper" for k in PAPER_METRICS)
    lines = [f"| run | {head} |", "|---" * (len(PAPER_METRICS) + 1) + "|"]
    for r in rows:
        paper = PAPER[(r.case, r.configuration)]
        cells = []
        for key, ref in zip(PAPER_METRICS, paper):
            ours = r.metrics.get(key, math.nan)
            ratio = ours / ref if ref else math.nan
            cells.append(f"{_cell(ours)} / {ref:g} ({_cell(ratio)}x)")
        lines.append(f"| {_md(r.label)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown_report(runs: Sequence[RunData]) -> str:
    parts = ["# Suspension runs", "", markdown_table(runs), ""]
    vs = paper_table(runs)
    if vs:
        parts += ["## Against the paper (Tables 3 and 4)", "", vs, ""]
    parts += ["## Runs", ""]
    for r in runs:
        span = f"{r.t[0]:.3f}-{r.t[-1]:.3f} s" if len(r.t) else "empty"
        parts.append(f"- **{r.label}**: `{r.bag}`, {len(r.t)} samples ({span}) "
                     f"from {r.source}")
        if r.live_metrics:
            live_n = int(r.live_metrics.get("samples", -1))
            if live_n != int(r.metrics.get("samples", -2)):
                parts.append(f"  - the last live suspension_metrics in the bag covers {live_n} "
                             f"of these {len(r.t)} samples (it is published periodically)")
            else:
                diffs = [abs(r.live_metrics[k] / r.metrics[k] - 1.0) for k in r.live_metrics
                         if k in r.metrics and math.isfinite(r.metrics[k]) and r.metrics[k]]
                parts.append(f"  - live suspension_metrics in the bag agree with the recomputed "
                             f"values to {max(diffs, default=0.0):.2g} relative")
    return "\n".join(parts) + "\n"


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def json_report(runs: Sequence[RunData]) -> dict[str, Any]:
    return {
        "runs": [
            {
                "label": r.label,
                "bag": str(r.bag),
                "source": r.source,
                "samples": len(r.t),
                "custom_data": r.custom_data,
                "metrics": {k: _finite(v) for k, v in r.metrics.items()},
                "live_metrics": None if r.live_metrics is None else
                {k: _finite(v) for k, v in r.live_metrics.items()},
                "topic_counts": r.topic_counts,
            }
            for r in runs
        ],
    }


def safe_name(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_") or "run"


def write_csv(run: RunData, path: Path) -> Path:
    names = list(run.series)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["t", *names])
        cols = [run.series[n] for n in names]
        for k in range(len(run.t)):
            w.writerow([f"{run.t[k]:.9f}", *(repr(float(c[k])) for c in cols)])
    return path


def plot_runs(runs: Sequence[RunData], path: Path) -> Path:
    """All runs overlaid, one panel per quantity (matplotlib Agg: no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [p for p in PANELS if any(p[0] in r.series for r in runs)]
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.1 * len(panels) + 0.8),
                             sharex=True, squeeze=False)
    for ax, (name, ylabel, scale) in zip(axes[:, 0], panels):
        for i, r in enumerate(runs):
            values = r.series.get(name)
            # a passive run has no air spring: its pressure is 0, not worth an axis range
            if values is None or (name == "air_spring_pressure" and not np.any(values)):
                continue
            ax.plot(r.t, values * scale, label=r.label, linewidth=0.9, color=f"C{i}")
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(", ".join(r.label for r in runs))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(runs: Sequence[RunData], out_dir: str | Path, *, plots: bool = True,
                 csv_files: bool = True) -> dict[str, Path]:
    """Write report.md, report.json, <label>.csv and timeseries.png into out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = {"markdown": out / "report.md", "json": out / "report.json"}
    written["markdown"].write_text(markdown_report(runs), encoding="utf-8")
    written["json"].write_text(json.dumps(json_report(runs), indent=2) + "\n",
                               encoding="utf-8")
    if csv_files:
        used: set[str] = set()
        for r in runs:
            name = safe_name(r.label)
            while name in used:
                name += "_"
            used.add(name)
            written[f"csv:{r.label}"] = write_csv(r, out / f"{name}.csv")
    if plots:
        written["plot"] = plot_runs(runs, out / "timeseries.png")
    return written


def main(argv: Iterable[str] | None = None) -> int:
    """`report BAG...`: 0 on success, 1 when a bag cannot be read, 2 on usage errors."""
    parser = argparse.ArgumentParser(
        prog="pneumatic-suspension report",
        description="Paper-style metrics table, JSON, CSV and plots from recorded bags "
                    "(several bags: one table, overlaid plots).")
    parser.add_argument("bags", nargs="+", type=Path, help="bag directories (or .mcap files)")
    parser.add_argument("-o", "--output", type=Path, default=Path("report"),
                        help="directory for report.md/.json, CSVs and plots (default: report)")
    parser.add_argument("--label", action="append", default=[],
                        help="label of each bag, in order (default: from the bag's "
                             "custom_data, else its directory name)")
    parser.add_argument("--namespace", default=None,
                        help="namespace of the suite's topics in the bags (default: any)")
    parser.add_argument("--dt", type=float, default=None,
                        help="sample period [s] for the Wk filter (default: from the stamps)")
    parser.add_argument("--no-plots", action="store_true", help="skip timeseries.png")
    parser.add_argument("--no-csv", action="store_true", help="skip the CSV export")
    parser.add_argument("--format", choices=("markdown", "json"), default="markdown",
                        help="what to print on stdout")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    if len(args.label) > len(args.bags):
        parser.error(f"{len(args.label)} labels for {len(args.bags)} bags")
    runs = []
    for i, bag in enumerate(args.bags):
        label = args.label[i] if i < len(args.label) else None
        try:
            runs.append(load_run(bag, label, namespace=args.namespace, dt=args.dt))
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    write_report(runs, args.output, plots=not args.no_plots, csv_files=not args.no_csv)
    if args.format == "json":
        print(json.dumps(json_report(runs), indent=2))
    else:
        print(markdown_report(runs), end="")
    print(f"report written to {args.output}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
