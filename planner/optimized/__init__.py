"""The ``optimized`` planner: targets as disks, orders priced by a pose DP, pass-by poses.

See :mod:`planner.optimized.planner` for the stages and ``docs/planners.md`` (optimized).
"""

from planner.optimized.params import OptimizedParams
from planner.optimized.planner import plan

__all__ = ["OptimizedParams", "plan"]
