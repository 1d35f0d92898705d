"""The ``optimized`` planner: targets as disks, corridor sweeps where the weeds are dense, a
Dubins-aware tour for the rest. See :mod:`planner.optimized.planner` and docs/planners.md.

``plan`` imports the planner on first call so that :mod:`planner.params` can import
:class:`OptimizedParams` from here without an import cycle.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from planner.optimized.params import OptimizedParams

if TYPE_CHECKING:
    from planner.params import PlanParams
    from planner.types import PlanResult, Problem


def plan(problem: Problem, params: PlanParams, opt: OptimizedParams | None = None) -> PlanResult:
    from planner.optimized.planner import plan as _plan

    return _plan(problem, params, opt)


__all__ = ["OptimizedParams", "plan"]
