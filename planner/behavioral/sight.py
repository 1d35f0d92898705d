"""Memoised line of sight for the vision cone (the obstacle hook of Algorithms 8/9).

Whether the straight move from an apex to a target is free depends on those two points only,
and the rollouts ask the same question many times: the 13 orientations of one step start at
the same apex and their lines run through the same targets, and later steps start where
earlier lines went. So each answer is computed once, by the hook, and kept per apex (keyed by
its exact coordinates) in an int8 row over all targets: -1 not asked yet, 0 blocked, 1 clear.
Only the ``max_rows`` apexes used last keep their row (memory ``max_rows`` x targets bytes);
most questions come back within a few steps of the first.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

SightHook = Callable[[float, float, np.ndarray, np.ndarray], np.ndarray]


class SightMemo:
    """``hook(x, y, px, py) -> (N,) bool`` answered once per (apex, target) pair."""

    def __init__(self, hook: SightHook, xy: np.ndarray, max_rows: int = 1024) -> None:
        self.hook = hook
        self.xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        self.max_rows = max(int(max_rows), 1)
        self._rows: dict[tuple[float, float], np.ndarray] = {}  # least recently used first

    def clear(self, x: float, y: float, ids: np.ndarray) -> np.ndarray:
        """(N,) bool: the moves (x, y) -> target ``ids[k]`` are free, as the hook says."""
        key = (x, y)
        row = self._rows.pop(key, None)
        if row is None:
            row = np.full(len(self.xy), -1, dtype=np.int8)
            if len(self._rows) >= self.max_rows:
                del self._rows[next(iter(self._rows))]
        self._rows[key] = row
        known = row[ids]
        todo = np.flatnonzero(known < 0)
        if todo.size:
            ask = ids[todo]
            ans = np.asarray(self.hook(x, y, self.xy[ask, 0], self.xy[ask, 1]), dtype=bool)
            known[todo] = ans
            row[ask] = ans
        return known > 0
