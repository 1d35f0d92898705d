"""Where the extraction tool reaches, given the vehicle's true pose: the simulator's ground truth.

The footprint is a rectangle ``width_m`` across track by ``length_m`` along track, centred on
the tool centre, which sits ``antenna_to_tool_m`` ahead of the GNSS antenna along the heading.
Poses are (x, y, yaw) of the antenna in local ENU metres, yaw CCW from east.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from geodesy.frames import along_lateral

Pose2 = tuple[float, float, float]


@dataclass(frozen=True)
class ToolFootprint:
    width_m: float
    length_m: float
    antenna_to_tool_m: float = 0.0

    def __post_init__(self) -> None:
        if not (self.width_m > 0 and self.length_m > 0):
            raise ValueError(
                f"tool footprint must have positive size, got {self.width_m} x {self.length_m} m"
            )
        if not math.isfinite(self.antenna_to_tool_m):
            raise ValueError("antenna_to_tool_m must be finite")

    def tool_centre(self, antenna_pose: Pose2) -> Pose2:
        x, y, yaw = antenna_pose
        d = self.antenna_to_tool_m
        return (x + d * math.cos(yaw), y + d * math.sin(yaw), yaw)

    def offset_of(self, antenna_pose: Pose2, point: tuple[float, float]) -> tuple[float, float]:
        """(along_track, lateral) of ``point`` from the tool centre; + ahead, + left."""
        along, lateral = along_lateral(self.tool_centre(antenna_pose), point)
        return float(along), float(lateral)

    def contains(self, antenna_pose: Pose2, point: tuple[float, float]) -> bool:
        along, lateral = self.offset_of(antenna_pose, point)
        return abs(along) <= self.length_m / 2.0 and abs(lateral) <= self.width_m / 2.0
