"""Bounded run statistics for the nodes' health reports (the 1 Hz /diagnostics).

Why bounded: a realtime node runs for hours; anything kept per sample (a
list of latencies, say) grows its memory by ~32 bytes a sample in CPython,
19 MB in a 10-minute soak. These keep a fixed footprint whatever the length
of the run.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence


class RateMeter:
    """Events per second between successive reports (the diagnostic's `rate`)."""

    def __init__(self) -> None:
        self._count: int | None = None
        self._t_ns = 0

    def rate(self, count: int, now_ns: int) -> float:
        """Rate since the previous call; NaN on the first call."""
        last, t_last = self._count, self._t_ns
        self._count, self._t_ns = count, now_ns
        if last is None or now_ns <= t_last:
            return math.nan
        return (count - last) * 1e9 / (now_ns - t_last)


class LatencyHistogram:
    """Latencies in fixed bins: exact count, mean and max, percentiles to one bin.

    `resolution` seconds per bin up to `limit`; slower values land in an
    overflow bin (their percentile reads as the max seen). 10 us bins to 1 s
    take 800 kB, allocated once.
    """

    def __init__(self, resolution: float = 1e-5, limit: float = 1.0) -> None:
        if not (resolution > 0 and limit > resolution):
            raise ValueError(f"resolution {resolution!r}, limit {limit!r}: need 0 < res < limit")
        self.resolution = resolution
        self.bins = array("q", bytes(8 * (int(math.ceil(limit / resolution)) + 1)))
        self.count = 0
        self.total = 0.0
        self.max = -math.inf
        self.last = math.nan

    def __len__(self) -> int:
        return self.count

    def add(self, seconds: float) -> None:
        if not math.isfinite(seconds):
            return
        seconds = max(seconds, 0.0)
        i = min(int(seconds / self.resolution), len(self.bins) - 1)
        self.bins[i] += 1
        self.count += 1
        self.total += seconds
        self.last = seconds
        if seconds > self.max:
            self.max = seconds

    @property
    def mean(self) -> float:
        return self.total / self.count if self.count else math.nan

    def percentiles(self, qs: Sequence[float]) -> list[float]:
        """Upper edge of the bin holding each percentile q (0..100); NaN when empty."""
        if not self.count:
            return [math.nan] * len(qs)
        targets = sorted((max(1, math.ceil(q / 100.0 * self.count)), n) for n, q in enumerate(qs))
        out = [math.nan] * len(qs)
        seen = 0
        t = 0
        last = len(self.bins) - 1
        for i, c in enumerate(self.bins):
            if not c:
                continue
            seen += c
            while t < len(targets) and targets[t][0] <= seen:
                edge = self.max if i == last else min((i + 1) * self.resolution, self.max)
                out[targets[t][1]] = edge
                t += 1
            if t == len(targets):
                break
        return out


__all__ = ["LatencyHistogram", "RateMeter"]
