"""The realtime end conditions (loop/run_end.py) as node parameters, for the rig mode.

Why shared: pi_controller, rms_metrics and rig_adapter only follow the rig's
samples; each must end on its own clock when the rig stops, never starts or
overruns, so that `run_suite.sh --rig` ends whatever the rig does.
"""

from __future__ import annotations

import time

from ..loop.run_end import RunEnd
from .params import NodeParam
from .suspension_node import SuspensionNode


def end_params() -> tuple[NodeParam, ...]:
    return (
        NodeParam("start_timeout", 0.0,
                  "realtime: end when no input sample arrived this long after the start "
                  "(0: wait for ever)", 0.0, 1e6, "s"),
        NodeParam("idle_timeout", 0.0,
                  "realtime: end when no input sample came for this long, or this long after "
                  "the duration has passed since the first sample (0: never)", 0.0, 1e6, "s"),
    )


def make_run_end(node: SuspensionNode, start_ns: int | None = None) -> RunEnd:
    """The node's RunEnd on the steady clock; off in lockstep (the plant ends the run).

    `start_ns`: when the node started (a managed node makes it at configure, but its
    start timeout counts from its start, as the other enders' do)."""
    realtime = node.run_params.mode == "realtime"
    return RunEnd(time.monotonic_ns() if start_ns is None else start_ns, int(round(node.run_params.duration * 1e9)),
                  int(node.param("start_timeout") * 1e9) if realtime else 0,
                  int(node.param("idle_timeout") * 1e9) if realtime else 0)


__all__ = ["end_params", "make_run_end"]
