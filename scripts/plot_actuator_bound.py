#!/usr/bin/env python3
"""docs/results/actuator_bound.png: why the paper's I-Pn accelerations are out of reach.

Top: Pn's suspension travel rate on the random road (case 2) beside the rate
the servo valve can pass at +-10 V (kv * 10 V, kv = gamma3 k_sv sqrt(Ps) /
(gamma1 Sp)); wherever Pn needs more, an I-Pn actuator at +-10 V is a stiff
link. Bottom: sprung acceleration of Pn and of I-Pn under the rig law (d = 1,
+-10 V) on the same road. Usage: python scripts/plot_actuator_bound.py [OUT.png]
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from pneumatic_suspension_ros.model import run_closed_loop  # noqa: E402
from pneumatic_suspension_ros.model.designs import RIG_D1  # noqa: E402
from pneumatic_suspension_ros.model.paper import RIG_VALVE_LIMIT, paper_suite_config  # noqa: E402


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else ROOT / "docs" / "results" / "actuator_bound.png"
    pn = run_closed_loop(paper_suite_config("random", "pneumatic")).series
    base = paper_suite_config("random", "integrated")
    rig = run_closed_loop(base.replace(run=base.run.replace(actuation_delay_ticks=1),
                                       controller=RIG_D1)).series
    act = base.actuator
    kv = act.gamma3 * act.k_sv * math.sqrt(act.Ps) / (act.gamma1 * act.Sp)
    limit = kv * RIG_VALVE_LIMIT
    rate = pn["unsprung_velocity"] - pn["sprung_velocity"]
    share = float((abs(rate) > limit).mean())
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5.5), dpi=110, sharex=True)
    top.plot(pn["t"], rate, lw=0.7, label="Pn travel rate z2' - z1'")
    for sign in (1, -1):
        top.axhline(sign * limit, color="C3", lw=1.0,
                    label=f"valve at ±10 V: ±{limit:.2f} m/s" if sign > 0 else None)
    top.set_ylabel("travel rate [m/s]")
    top.set_title(f"random road: Pn needs more than the valve passes {100 * share:.0f} % of "
                  "the time")
    top.legend(loc="upper right", fontsize=8)
    bottom.plot(pn["t"], pn["sprung_accel"], lw=0.7, label="Pn")
    bottom.plot(rig["t"], rig["sprung_accel"], lw=0.7, label="I-Pn, rig law, d = 1, ±10 V")
    bottom.set_ylabel("sprung accel [m/s²]")
    bottom.set_xlabel("time [s]")
    bottom.legend(loc="upper right", fontsize=8)
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    print(f"wrote {out} (kv = {kv:.4g} m/s per V, {100 * share:.1f} % of Pn's samples above "
          f"±{limit:.3g} m/s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
