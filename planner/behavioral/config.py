"""Behavioral-planner settings, derived once from :class:`~planner.params.PlanParams`.

The hot loops (cone queries, rollouts) read these plain floats instead of converting degrees
or squaring ranges at every step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner.params import PlanParams


@dataclass(frozen=True)
class Settings:
    turning_radius: float  # R of the robot, metres
    cone_half_angle: float  # radians
    cone_tan: float  # tan(cone_half_angle)
    cone_min_range: float
    cone_max_range: float
    n_orientations: int
    orientation_step: float  # radians between sampled orientations
    n_candidates: int
    distance_weight: float
    end_min: float  # intermediate point: min distance to both segment ends
    spacing: float  # intermediate point: min distance between two of them
    max_offset: float  # intermediate point: max distance from the segment
    turn_inner: float  # turn annulus inner radius
    turn_outers: tuple[float, ...]  # growing outer radii, last = turn_outer_max_m
    turn_distance_weight: float
    shift_threshold_pct: float
    shift_pct_inner: float
    shift_pct_outer: float
    shift_rings: int
    dotsp_radius: float
    behavior2_direction: str
    # With obstacles: (x, y, px, py) -> bool per point, whether the straight move to it is free
    # (Algorithms 8/9: a point behind an obstacle is not "visible" in the cone).
    line_of_sight: Callable[[float, float, np.ndarray, np.ndarray], np.ndarray] | None = None

    @classmethod
    def from_params(cls, params: PlanParams) -> Settings:
        b = params.behavioral
        r = params.robot.turning_radius_m
        if b.n_orientations < 1 or b.n_candidates < 1 or b.shift_rings < 1:
            raise ValueError("n_orientations, n_candidates and shift_rings must be >= 1")
        if not 0.0 < b.cone_half_angle_deg < 90.0:
            raise ValueError("cone_half_angle_deg must be in (0, 90)")
        if b.behavior2_direction not in ("auto", "ccw", "cw"):
            raise ValueError("behavior2_direction must be 'auto', 'ccw' or 'cw'")
        w_dist = float(b.candidate_distance_weight)
        w_turn = float(b.turn_distance_weight)
        if not (0.0 <= w_dist <= 1.0 and 0.0 <= w_turn <= 1.0):
            raise ValueError("score weights must be in [0, 1]")
        half = math.radians(b.cone_half_angle_deg)
        step = 2.0 * math.radians(b.orientation_span_deg) / max(b.n_orientations - 1, 1)
        return cls(
            turning_radius=r,
            cone_half_angle=half,
            cone_tan=math.tan(half),
            cone_min_range=b.cone_min_range_m,
            cone_max_range=b.cone_max_range_m,
            n_orientations=b.n_orientations,
            orientation_step=step,
            n_candidates=b.n_candidates,
            distance_weight=w_dist,
            end_min=b.intermediate_end_min_m,
            spacing=b.intermediate_min_spacing_m,
            max_offset=b.intermediate_max_offset_m,
            turn_inner=b.turn_inner_factor * r,
            turn_outers=annulus_outer_radii(
                b.turn_outer_factor * r, b.turn_growth_m, b.turn_outer_max_m
            ),
            turn_distance_weight=w_turn,
            shift_threshold_pct=b.shift_threshold_pct,
            shift_pct_inner=b.shift_pct_inner,
            shift_pct_outer=b.shift_pct_outer,
            shift_rings=b.shift_rings,
            # A DOTSP turning radius below the robot's would make the tail undrivable.
            dotsp_radius=max(b.dotsp_turn_radius_m, r),
            behavior2_direction=b.behavior2_direction,
        )


def annulus_outer_radii(first: float, growth: float, largest: float) -> tuple[float, ...]:
    """Outer radii of the turn annulus: ``first``, grown by ``growth`` until ``largest`` (§2.4).

    The last radius is exactly ``largest`` even when the growth step does not land on it.
    """
    if growth <= 0:
        raise ValueError("turn_growth_m must be > 0")
    if largest <= first:
        return (largest,)
    n = math.ceil((largest - first) / growth - 1e-9)
    radii = [first + k * growth for k in range(n)]
    return tuple(radii) + (largest,)
