"""What a long run shows on a terminal: a bar for offline work, one status line for a live suite.

Why here, without ROS: the offline commands and the suite's launcher both
draw them, and when a line is redrawn and what it says is logic a test drives
with a fake clock and a fake stream. Nothing is written unless the stream is
a terminal, so logs and CI keep only the commands' own output.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any, TextIO, TypeVar

T = TypeVar("T")

#: the terminal's width when it cannot be asked (a line longer than it would wrap)
DEFAULT_COLUMNS = 100


def is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed, or no isatty
        return False


class _Line:
    """One line redrawn in place (carriage return, padded over the last text)."""

    def __init__(self, stream: TextIO | None, enabled: bool | None,
                 clock: Callable[[], float], period: float) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.enabled = is_terminal(self.stream) if enabled is None else enabled
        self.clock = clock
        self.period = period
        self.start = clock()
        self._next = self.start
        self._width = 0
        self.drawn = False

    def due(self) -> bool:
        return self.enabled and self.clock() >= self._next

    def draw(self, text: str) -> None:
        if not self.enabled:
            return
        text = text[:DEFAULT_COLUMNS - 1]
        self.stream.write("\r" + text.ljust(self._width))
        self.stream.flush()
        self._width = len(text)
        self._next = self.clock() + self.period
        self.drawn = True

    def clear(self) -> None:
        """Take the line away (other output follows); the next draw puts it back."""
        if self.drawn:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self._width = 0
            self._next = self.clock()
            self.drawn = False

    def end(self, text: str | None = None) -> None:
        """The last text (if any) stays on its line; what follows starts on the next."""
        if text is not None:
            self.draw(text)
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = False


class _ClearFirst:
    """sys.stdout / sys.stderr while a bar is drawn: each write takes the bar's line first."""

    def __init__(self, inner: TextIO, line: _Line) -> None:
        self._inner = inner
        self._line = line

    def write(self, text: str) -> int:
        self._line.clear()
        return self._inner.write(text)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class ProgressBar:
    """`label [#####.....] done/total, elapsed, about what is left`, redrawn at most every period.

    Use as a context manager, `advance()` once a piece is done; `wrap(items)`
    advances once per item taken. Inside the block, what the command prints
    (stdout and stderr) takes the bar's line first, so its output stays whole
    and the bar stays below it.
    """

    def __init__(self, label: str, total: int, *, stream: TextIO | None = None,
                 enabled: bool | None = None, clock: Callable[[], float] = time.monotonic,
                 period: float = 0.2, width: int = 24) -> None:
        if total < 0:
            raise ValueError(f"ProgressBar total: {total} is negative")
        self.label = label
        self.total = total
        self.done = 0
        self.width = width
        self._line = _Line(stream, enabled, clock, period)
        self._streams: tuple[TextIO, TextIO] | None = None

    @property
    def enabled(self) -> bool:
        return self._line.enabled

    def text(self) -> str:
        elapsed = self._line.clock() - self._line.start
        share = self.done / self.total if self.total else 1.0
        fill = min(self.width, int(share * self.width))
        text = (f"{self.label} [{'#' * fill}{'.' * (self.width - fill)}] "
                f"{self.done}/{self.total}, {elapsed:.0f} s")
        if 0 < self.done < self.total:
            text += f", ~{elapsed / self.done * (self.total - self.done):.0f} s left"
        return text

    def advance(self, n: int = 1) -> None:
        self.done = min(self.total, self.done + n)
        if self._line.due() or (self.done == self.total and self._line.enabled):
            self._line.draw(self.text())

    def wrap(self, items: Iterable[T]) -> Iterator[T]:
        for item in items:
            yield item
            self.advance()

    def close(self) -> None:
        if self._streams is not None:
            sys.stdout, sys.stderr = self._streams
            self._streams = None
        self._line.end(self.text() if self._line.enabled else None)

    def __enter__(self) -> ProgressBar:
        if self._line.enabled:
            self._streams = sys.stdout, sys.stderr
            sys.stdout = _ClearFirst(sys.stdout, self._line)  # type: ignore[assignment]
            sys.stderr = _ClearFirst(sys.stderr, self._line)  # type: ignore[assignment]
            self._line.draw(self.text())
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class StatusLine:
    """One line of a live run's state, refreshed about once a period from `text()`."""

    def __init__(self, text: Callable[[], str | None], *, stream: TextIO | None = None,
                 enabled: bool | None = None, clock: Callable[[], float] = time.monotonic,
                 period: float = 1.0) -> None:
        self.text = text
        self._line = _Line(stream, enabled, clock, period)

    @property
    def enabled(self) -> bool:
        return self._line.enabled

    def poll(self) -> bool:
        """Redraw when due and there is something to say; True when it drew."""
        if not self._line.due():
            return False
        text = self.text()
        if text is None:
            return False
        self._line.draw(text)
        return True

    def close(self) -> None:
        self._line.end()


def _number(values: Mapping[str, Any] | None, key: str) -> float:
    """A /diagnostics value as a number (they travel as text); NaN when absent."""
    if not values or key not in values:
        return math.nan
    try:
        return float(values[key])
    except (TypeError, ValueError):
        return math.nan


def suite_status(duration: float, plant: Mapping[str, Any] | None,
                 metrics: Mapping[str, Any] | None) -> str | None:
    """The suite's status line from the plant's and rms_metrics' latest /diagnostics values.

    None until either has reported. Late answers came after their tick had
    held the last voltage; held ticks are the ticks that did.
    """
    if not plant and not metrics:
        return None
    parts = []
    sim = _number(plant, "sim_time")
    samples = _number(plant, "sample")
    if math.isnan(samples):
        samples = _number(metrics, "samples")
    if not math.isnan(sim):
        parts.append(f"sim {sim:.1f}/{duration:g} s")
    if not math.isnan(samples):
        parts.append(f"samples {samples:.0f}")
    late, held = _number(plant, "answers_late"), _number(plant, "late_answers")
    if not (math.isnan(late) and math.isnan(held)):
        parts.append(f"late answers {late:.0f}, held ticks {held:.0f}")
    z1, acc = _number(metrics, "sprung_displacement_rms_mm"), _number(metrics, "sprung_accel_rms")
    if not (math.isnan(z1) and math.isnan(acc)):
        parts.append(f"RMS z1 {z1:.3g} mm, z1'' {acc:.3g} m/s²")
    return "run: " + " | ".join(parts) if parts else None


__all__ = ["ProgressBar", "StatusLine", "is_terminal", "suite_status"]
