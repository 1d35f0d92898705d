"""Obstacle avoidance (thesis chapter 5 §3, Algorithms 6-11) and final-path clearance.

Modules, one job each: :mod:`cspace` (grown obstacles, drivable region, unreachable weeds,
target adjustment), :mod:`grid` (Algorithm 6: dynamic occupancy grid and buffer points per
obstacle), :mod:`collision` (straight-move collision check, salient points), :mod:`lattice`
(lattice graph + A*, automatic step length), :mod:`visibility` (visibility graph, Algorithm 11's
graph), :mod:`detour` (Dubins-feasible joins that keep the clearance), :mod:`legs` (Algorithm 10
with a bounded step-back; per-leg avoidance and the DOTSP-tail routing for the behavioral
planner), :mod:`clearance` (``clear_route``: any planner's final path made admissible). The
package knows no planner: the behavioral planner's thesis variant that drives these steps is
:mod:`planner.behavioral.thesis`.
"""

from planner.obstacles.clearance import clear_route
from planner.obstacles.cspace import ObstacleSpace, adjust_targets, mark_unreachable, weed_targets
from planner.obstacles.legs import ObstacleContext, avoid_route, obstacle_free_leg, route_tail

__all__ = [
    "ObstacleContext",
    "ObstacleSpace",
    "adjust_targets",
    "avoid_route",
    "clear_route",
    "mark_unreachable",
    "obstacle_free_leg",
    "route_tail",
    "weed_targets",
]
