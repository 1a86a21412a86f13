"""How a node process ends: its exit codes and the flag SIGINT/SIGTERM set.

Why apart from process.py: the node base class polls the flag and returns
the codes, and run_node (process.py) starts that base class; with both in
one module each would import the other.
"""

from __future__ import annotations

import signal
from types import FrameType
from typing import Any

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2


class StopFlag:
    """Set by SIGINT/SIGTERM; loops poll it so that every node ends cleanly.

    rclpy must be initialised with SignalHandlerOptions.NO so that its own
    SIGINT handler does not shut the context down before the node has said
    its last word (the final 0 V, the bag's summary). With `second_sigint_exits`
    a second Ctrl-C raises KeyboardInterrupt: leave now (the bag nodes turn
    it off: a bag is finished, never abandoned half-written).
    """

    def __init__(self, second_sigint_exits: bool = True) -> None:
        self.signal: int | None = None
        self.second_sigint_exits = second_sigint_exits
        self._previous: dict[int, Any] = {}

    def __bool__(self) -> bool:
        return self.signal is not None

    @property
    def signal_name(self) -> str | None:
        return None if self.signal is None else signal.Signals(self.signal).name

    def handler(self, signum: int, _frame: FrameType | None) -> None:
        if self.signal is not None and signum == signal.SIGINT and self.second_sigint_exits:
            raise KeyboardInterrupt
        self.signal = signum

    def install(self) -> StopFlag:
        """Take SIGINT and SIGTERM (a fresh run: no signal seen yet)."""
        self.signal = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self.handler)
        return self

    def restore(self) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous.clear()


#: the process's stop flag, installed by run_node
STOP = StopFlag()


__all__ = ["EXIT_ERROR", "EXIT_OK", "EXIT_USAGE", "STOP", "StopFlag"]
