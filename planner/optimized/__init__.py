"""The ``optimized`` planner: targets as disks, corridor sweeps where the weeds are dense, a
Dubins-aware tour for the rest. See :mod:`planner.optimized.planner` and docs/planners.md.

:class:`OptimizedParams` (the ``[optimized]`` section) is defined with the other sections in
:mod:`planner.params` and re-exported here; ``plan`` imports the planner on first call, so
importing this package for the parameters costs nothing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from planner.params import OptimizedParams

if TYPE_CHECKING:
    from planner.optimized.planner import ParallelMap
    from planner.params import PlanParams
    from planner.types import PlanResult, Problem


def plan(problem: Problem, params: PlanParams, opt: OptimizedParams | None = None) -> PlanResult:
    from planner.optimized.planner import plan as _plan

    return _plan(problem, params, opt)


def set_parallel_map(fn: ParallelMap | None) -> ParallelMap | None:
    """Run the finalists' tours through ``fn(job, n)`` (forked workers; None: serially)."""
    from planner.optimized.planner import set_parallel_map as _set

    return _set(fn)


__all__ = ["OptimizedParams", "plan", "set_parallel_map"]
