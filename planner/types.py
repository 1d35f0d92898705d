"""Typed values that flow between the planning stages.

survey -> :class:`Problem` (weeds in ENU metres, field, obstacles, start pose)
       -> targets (:class:`Targets`, after preprocessing)
       -> route (:class:`Route`, the ordered poses the vehicle must pass)
       -> path (:class:`Path`, the sampled drivable curve)
       -> :class:`PlanResult` (everything a plan file needs).

All coordinates are local East-North-Up metres: x east, y north, yaw in radians
counter-clockwise from east. Arrays are numpy, row per item, so the stages can
vectorise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    yaw: float  # radians, CCW from east

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw], dtype=float)


@dataclass(frozen=True)
class Weeds:
    """The surveyed weeds, in ENU metres.

    ``radius`` is r_i = tool half-width - tracking margin - 2 sigma_i: the path must bring
    the tool centre within it. It is filled in by :func:`planner.problem.make_problem`.
    """

    ids: tuple[str, ...]
    xy: np.ndarray  # (N, 2)
    sigma: np.ndarray  # (N,) 1-sigma horizontal uncertainty, metres (0 when unknown)
    radius: np.ndarray  # (N,) r_i, metres; <= 0 means unreachable
    # (N,) confidence radius of an *area target* (a weed swept over a disk, planner.areas),
    # 0 for a point weed; None: no area targets (every weed is a point weed)
    region: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def area_mask(self) -> np.ndarray:
        """Weeds planned as area targets (swept regions), not as points."""
        if self.region is None:
            return np.zeros(len(self.ids), dtype=bool)
        return np.asarray(self.region) > 0


@dataclass(frozen=True)
class Unreachable:
    """A weed the plan does not cover, with a reason a validator can check."""

    weed_index: int
    weed_id: str
    # machine-readable code: "uncertainty", "inside_obstacle", "outside_field", "disconnected",
    # "no_turn_room" (docs/metrics.md says how the validator checks each)
    reason: str
    detail: str = ""


@dataclass(frozen=True)
class Problem:
    """Everything a planner needs, already in the local frame."""

    weeds: Weeds
    field: Polygon  # operational area the path must stay inside
    start: Pose
    obstacles: BaseGeometry | None = None  # raw keep-out zones (not grown), or None
    unreachable: tuple[Unreachable, ...] = ()  # decided before planning (r_i <= 0, ...)

    @property
    def reachable_mask(self) -> np.ndarray:
        mask = np.ones(len(self.weeds), dtype=bool)
        for u in self.unreachable:
            mask[u.weed_index] = False
        return mask


@dataclass(frozen=True)
class Targets:
    """Points the route visits. Passing a target within ``radius`` covers all of ``members``.

    Preprocessing guarantees: every member weed j of target k satisfies
    ``|xy[k] - weed_xy[j]| + radius[k] <= r_j`` (so a path within ``radius[k]`` of the target
    is within r_j of each member).
    """

    xy: np.ndarray  # (K, 2)
    radius: np.ndarray  # (K,) slack left around the target, >= 0
    members: tuple[tuple[int, ...], ...]  # weed indices covered by each target

    def __len__(self) -> int:
        return len(self.members)


@dataclass(frozen=True)
class Route:
    """Ordered poses the drivable path passes through (Dubins joins consecutive ones)."""

    poses: np.ndarray  # (N, 3) x, y, yaw


@dataclass(frozen=True)
class Path:
    """A drivable path sampled densely along its arc length.

    ``curvature[i]`` is the signed curvature (1/m, + = left) of the piece from sample i to
    sample i+1 (the last entry repeats the previous one).

    ``reverse`` (optional, bool, indexed like ``curvature``) marks the pieces the vehicle
    drives backwards, yaw unchanged (reverse spurs); None means every piece is forward. A
    direction change is a stop (a cusp); see :mod:`planner.motion`.
    """

    poses: np.ndarray  # (M, 3)
    curvature: np.ndarray  # (M,)
    reverse: np.ndarray | None = None  # (M,) bool, or None = all forward

    @property
    def xy(self) -> np.ndarray:
        return self.poses[:, :2]

    @property
    def length(self) -> float:
        if len(self.poses) < 2:
            return 0.0
        return float(np.sum(np.hypot(*np.diff(self.poses[:, :2], axis=0).T)))


@dataclass
class PlanResult:
    """What a planner returns; :mod:`mission.planfile` turns it into ``plan.json``."""

    planner: str
    targets: Targets
    route: Route
    path: Path
    unreachable: list[Unreachable]
    compute_time_s: float = 0.0
    # Planner-specific trace (e.g. behavioral: per-behavior coverage, shift percentage).
    trace: dict[str, Any] = field(default_factory=dict)
    # Repair of coverage gaps left by smoothing: weed indices and added length.
    repaired_weeds: list[int] = field(default_factory=list)
    repair_length_m: float = 0.0
