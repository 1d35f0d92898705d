"""Wall and CPU time per stage of a command (``mission plan --timings``, benchmarks/scale_bench.py)."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field


@dataclass
class Stopwatch:
    """Time between :meth:`lap` calls, wall and this process's CPU (user + system)."""

    laps: list[tuple[str, float, float]] = field(default_factory=list)
    _wall: float = field(default_factory=time.perf_counter)
    _cpu: float = field(default_factory=time.process_time)

    def lap(self, stage: str) -> None:
        """Close the stage that ran since the last lap (or the start) under ``stage``."""
        wall, cpu = time.perf_counter(), time.process_time()
        self.laps.append((stage, wall - self._wall, cpu - self._cpu))
        self._wall, self._cpu = wall, cpu

    def report(self, out=None) -> None:
        """One ``timing: STAGE WALL s wall, CPU s cpu`` line per stage on stderr."""
        out = out or sys.stderr
        for stage, wall, cpu in self.laps:
            print(f"timing: {stage} {wall:.2f} s wall, {cpu:.2f} s cpu", file=out)


class NoStopwatch(Stopwatch):
    """Laps nothing: the default when timings are not asked for."""

    def lap(self, stage: str) -> None:
        return None

    def report(self, out=None) -> None:
        return None
