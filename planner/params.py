"""Robot and planner parameters, with the reference thesis's values as defaults.

Each section of ``configs/robot.toml`` maps onto one frozen dataclass here; the loader in
:mod:`mission.config` rejects unknown keys. Units are in the field names.
Defaults: thesis chapter 6 Table 1 (robot, behavioral) and chapter 7 Table 1 (obstacles).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class RobotParams:
    turning_radius_m: float = 2.0  # minimum turning radius R
    tool_width_m: float = 0.6  # extraction tool width; half of it is the coverage radius
    tool_length_m: float = 0.3  # along-track length of the tool footprint (simulator)
    tracking_margin_m: float = 0.05  # path-tracking error budget subtracted from the radius
    antenna_to_tool_m: float = 0.0  # tool centre ahead (+) of the GNSS antenna, along-track
    v_straight_mps: float = 0.8
    v_curved_mps: float = 0.4
    curved_energy_factor: float = 4.0  # energy per metre curved / per metre straight
    thesis_turn_curve_m: float = 7.85  # thesis model: fixed curved distance per turn

    @property
    def tool_half_width_m(self) -> float:
        return self.tool_width_m / 2.0


@dataclass(frozen=True)
class BehavioralParams:
    cone_half_angle_deg: float = 11.0
    cone_min_range_m: float = 1.25
    cone_max_range_m: float = 100.0
    n_orientations: int = 13
    orientation_span_deg: float = 24.0  # sampled over +-span
    n_candidates: int = 5  # semi-potential points in the cone
    intermediate_end_min_m: float = 2.7  # min distance of an intermediate point to segment ends
    intermediate_min_spacing_m: float = 2.0  # min distance between intermediate points
    intermediate_max_offset_m: float = 0.6  # max distance of an intermediate point from the segment
    turn_inner_factor: float = 1.5  # turn annulus inner radius = factor * R
    turn_outer_factor: float = 3.0  # turn annulus initial outer radius = factor * R
    turn_growth_m: float = 2.0  # outer radius growth step
    turn_outer_max_m: float = 30.0  # largest outer radius before behavior 2 gives way to DOTSP
    shift_threshold_pct: float = 50.0  # Algorithm 5 cumulative threshold
    shift_pct_inner: float = 80.0  # shift percentage when the threshold is hit in the inner ring
    shift_pct_outer: float = 30.0  # ... in the outermost ring
    shift_rings: int = 6  # N concentric rings of Algorithm 5
    dotsp_turn_radius_m: float = 2.0  # turning radius used for the DOTSP tail
    behavior2_direction: str = "auto"  # "auto" | "ccw" | "cw"
    candidate_distance_weight: float = 0.8  # closeness vs ray balance in the cone candidate score
    turn_distance_weight: float = 0.5  # distance vs heading deviation in the turn-point score


@dataclass(frozen=True)
class ObstacleParams:
    buffer_distance_m: float = 1.0  # buffer points around grown obstacles
    safe_margin_m: float = 1.4  # obstacles grown by this for the configuration space
    grid_cell_m: float = 0.4
    graph_angle_deg: float = 11.0  # lattice extreme angles
    max_generations: int = 18
    min_step_m: float = 1.2
    step_reductions: int = 3
    waypoint_distance_m: float = 10.0
    step_back_retries: int = 3  # bound on Algorithm 10's step-back loop


@dataclass(frozen=True)
class FieldParams:
    headland_margin_m: float = 6.0  # default field = weeds' bounding box grown by this


@dataclass(frozen=True)
class PlanParams:
    """All parameter sections together, as ``configs/robot.toml`` lays them out."""

    robot: RobotParams = field(default_factory=RobotParams)
    behavioral: BehavioralParams = field(default_factory=BehavioralParams)
    obstacles: ObstacleParams = field(default_factory=ObstacleParams)
    field: FieldParams = field(default_factory=FieldParams)
