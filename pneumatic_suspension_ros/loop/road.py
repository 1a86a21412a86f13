"""Road samples by index: lockstep waits for sample k, realtime holds the last one."""

from __future__ import annotations

from .stats import PlantStats


class RoadInput:
    """Road heights keyed by sample index (already judged by the node's input gate)."""

    def __init__(self, stats: PlantStats) -> None:
        self.stats = stats
        self._heights: dict[int, float] = {}
        self._floor = 0  # realtime: samples below this index are gone with their ticks
        self.last = 0.0

    def offer(self, index: int, height: float) -> None:
        if index >= self._floor:  # a sample for a tick already taken is of no use
            self._heights[index] = height

    def has(self, index: int) -> bool:
        return index in self._heights

    def pop(self, index: int) -> float:
        """Lockstep: sample `index`, which the caller waited for."""
        return self._heights.pop(index)

    def take(self, index: int) -> float:
        """Realtime: sample `index` if it is in, else the last one held (counted).

        Samples older than `index` are dropped once `index` is in: their ticks
        are gone.
        """
        heights = self._heights
        h = heights.pop(index, None)
        if h is None:
            self.stats.road_held += 1
            return self.last
        self.last = h
        for old in range(self._floor, index):  # each index once over the run: O(1) a tick
            heights.pop(old, None)
        self._floor = index + 1
        return h
