"""The plan's waypoints as the loop drives them: which legs reverse, how far forward is left.

Pure geometry over the plan (no link, no state): the trigger and speed policies ask it about
the leg the rover is on (``target_wp``, the waypoint it heads for).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from link.mavlink.heading import plan_yaw_from_heading_deg
from planner.plandoc import Waypoint


class Route:
    def __init__(self, waypoints: Sequence[Waypoint]) -> None:
        self.replace(waypoints)

    def replace(self, waypoints: Sequence[Waypoint]) -> None:
        """Drive these waypoints from now on (a revisit pass): in place, so every policy
        holding the route sees the new one."""
        # reverse spurs: the leg from waypoint k is driven backwards (yaw unchanged)
        self.reverse_from = np.array([bool(w.reverse) for w in waypoints], bool)
        self.xy = np.array([[w.x, w.y] for w in waypoints], dtype=float).reshape(-1, 2)
        self.speeds = [float(w.speed_mps or 0.0) for w in waypoints]

    def __len__(self) -> int:
        return len(self.xy)

    def leg_reverse(self, target_wp: int) -> bool:
        """The plan drives the leg the rover is on (to ``target_wp``) backwards."""
        k = target_wp - 1
        return 0 <= k < len(self.reverse_from) and bool(self.reverse_from[k])

    def reversing(self, target_wp: int, speed_mps: float) -> bool:
        """On a reverse leg, or moving backwards (the filter's signed speed)."""
        return self.leg_reverse(target_wp) or speed_mps < -0.02

    def plan_speed(self, target_wp: int) -> float:
        """The planned speed of the leg the rover is on (a waypoint's speed holds from it on)."""
        k = min(max(target_wp - 1, 0), len(self.speeds) - 1)
        return self.speeds[k]

    def forward_room(self, target_wp: int, tool_xy: tuple[float, float]) -> float:
        """Distance the tool still drives forwards before the next cusp (inf: no cusp near).

        At the end of a forward leg into a reverse spur the rover stops: a weed beyond that
        stop never comes under the tool centre on this pass, and the tool's odometer (a
        magnitude) would go on counting on the way back."""
        n = len(self.xy)
        k = target_wp
        if not 1 <= k < n or self.reverse_from[k - 1]:
            return math.inf
        room = math.hypot(*(self.xy[k] - np.asarray(tool_xy)))
        for j in range(k, min(k + 4, n - 1)):  # a look-ahead is well under a few legs
            if self.reverse_from[j]:
                return room
            room += math.hypot(*(self.xy[j + 1] - self.xy[j]))
        return math.inf

    def speed_sign(self, cog_cdeg: int, yaw: float | None, target_wp: int) -> float:
        """-1 while the rover reverses, else +1: the filter's speed is along the heading.

        The receiver's ground speed is a magnitude; its course over ground flips by 180° on a
        reverse leg while the heading (``yaw``, the filter's; None before it has one) does
        not. Without a course (slow, near a cusp) the plan's direction for the leg decides."""
        if cog_cdeg != 65535 and yaw is not None:
            course = float(plan_yaw_from_heading_deg(cog_cdeg / 100.0))
            return -1.0 if math.cos(course - yaw) < 0.0 else 1.0
        return -1.0 if self.leg_reverse(target_wp) else 1.0
