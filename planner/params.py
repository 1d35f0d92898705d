"""Robot and planner parameters, with the reference thesis's values as defaults.

Each section of ``configs/robot.toml`` maps onto one frozen dataclass here; the loader in
:mod:`mission.config` rejects unknown keys. Units are in the field names.
Defaults: thesis chapter 6 Table 1 (robot, behavioral) and chapter 7 Table 1 (obstacles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields


class ParamError(ValueError):
    """A parameter outside its range; ``key`` names it within its section."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key} {message}")
        self.key = key


def _check(obj: object, rules: dict[str, tuple[float, float, str]]) -> None:
    """Every number finite; each ruled field within (lo, hi) — ``kind`` "[]", "(]", "[)", "()"."""
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ParamError(f.name, f"must be a finite number, got {value!r}")
    for name, (lo, hi, kind) in rules.items():
        value = getattr(obj, name)
        low_ok = value >= lo if kind[0] == "[" else value > lo
        high_ok = value <= hi if kind[1] == "]" else value < hi
        if not (low_ok and high_ok):
            hi_text = "inf" if hi == math.inf else f"{hi:g}"
            raise ParamError(name, f"must be in {kind[0]}{lo:g}, {hi_text}{kind[1]}, got {value!r}")


_POS = (0.0, math.inf, "()")
_NONNEG = (0.0, math.inf, "[)")
_ANGLE = (0.0, 90.0, "()")
_WEIGHT = (0.0, 1.0, "[]")
_PERCENT = (0.0, 100.0, "[]")
_COUNT = (1, math.inf, "[)")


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
    cusp_stop_s: float = 3.0  # time per direction change: stop, shift, pull away (reverse spurs)
    # Straight driven past the last pose: an autopilot stops at the last waypoint once within
    # its acceptance radius (WP_RADIUS), and a weed in that final stretch would be left behind.
    end_run_out_m: float = 0.6
    # The vehicle turns this much tighter at full lock than the turning_radius_m paths are
    # planned with: a follower on an arc planned at the vehicle's own limit cannot correct any
    # error until the arc ends (the simulator drives the vehicle with R x (1 - reserve)).
    steering_reserve: float = 0.05

    def __post_init__(self) -> None:
        _check(
            self,
            {
                "turning_radius_m": _POS,
                "tool_width_m": _POS,
                "tool_length_m": _POS,
                "tracking_margin_m": (0.0, self.tool_width_m / 2.0, "[)"),
                "v_straight_mps": _POS,
                "v_curved_mps": _POS,
                "curved_energy_factor": _NONNEG,
                "thesis_turn_curve_m": _NONNEG,
                "cusp_stop_s": _NONNEG,
                "end_run_out_m": _NONNEG,
                "steering_reserve": (0.0, 0.5, "[)"),
            },
        )

    @property
    def vehicle_turning_radius_m(self) -> float:
        """The vehicle's tightest turn: the planning radius less the steering reserve."""
        return self.turning_radius_m * (1.0 - self.steering_reserve)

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

    def __post_init__(self) -> None:
        _check(
            self,
            {
                "cone_half_angle_deg": _ANGLE,
                "cone_min_range_m": _NONNEG,
                "cone_max_range_m": (self.cone_min_range_m, math.inf, "()"),
                "n_orientations": _COUNT,
                "orientation_span_deg": (0.0, 180.0, "[)"),
                "n_candidates": _COUNT,
                "intermediate_end_min_m": _NONNEG,
                "intermediate_min_spacing_m": _NONNEG,
                "intermediate_max_offset_m": _NONNEG,
                "turn_inner_factor": _POS,
                "turn_outer_factor": (self.turn_inner_factor, math.inf, "()"),
                "turn_growth_m": _POS,
                "turn_outer_max_m": _POS,
                "shift_threshold_pct": (0.0, 100.0, "()"),
                "shift_pct_inner": _PERCENT,
                "shift_pct_outer": _PERCENT,
                "shift_rings": _COUNT,
                "dotsp_turn_radius_m": _POS,
                "candidate_distance_weight": _WEIGHT,
                "turn_distance_weight": _WEIGHT,
            },
        )
        if self.behavior2_direction not in ("auto", "ccw", "cw"):
            raise ParamError(
                "behavior2_direction", f"must be auto, ccw or cw, got {self.behavior2_direction!r}"
            )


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
    reverse_spurs: bool = True  # cover weeds no forward turn reaches by reversing out (ours)
    # A spur's tip lies this far past its weed, so the tool passes over the weed on the way
    # in (as on any pass-by) instead of stopping short of it (ours)
    spur_overshoot_m: float = 0.1

    def __post_init__(self) -> None:
        _check(
            self,
            {
                "buffer_distance_m": _NONNEG,
                "safe_margin_m": _NONNEG,
                "grid_cell_m": _POS,
                "graph_angle_deg": _ANGLE,
                "max_generations": _COUNT,
                "min_step_m": _POS,
                "step_reductions": (0, math.inf, "[)"),
                "waypoint_distance_m": _POS,
                "step_back_retries": (0, math.inf, "[)"),
                "spur_overshoot_m": (0.0, 1.0, "[]"),
            },
        )


@dataclass(frozen=True)
class FieldParams:
    headland_margin_m: float = 6.0  # default field = weeds' bounding box grown by this

    def __post_init__(self) -> None:
        _check(self, {"headland_margin_m": _NONNEG})


@dataclass(frozen=True)
class OptimizedParams:
    # Cost the search minimises: metres + curved_weight * curved metres + turn_penalty per arc
    # turning at least turn_min_deg. curved_weight 3 makes it the actual-geometry energy
    # (straight + 4 x curved); the penalty is a shaping price that keeps the bends few.
    curved_weight: float = 3.0
    turn_penalty_m: float = 1.0
    turn_min_deg: float = 15.0
    # Candidate poses per target: pass-by offsets (fraction of the target's slack) and
    # headings (deviations from the local direction, degrees) on top of an absolute grid.
    offset_fraction: float = 0.98
    heading_deltas_deg: tuple[float, ...] = (10.0,)
    heading_grid: int = 4
    # Orders tried (each priced by a coarse heading DP; the cheapest is refined).
    strip_widths_m: tuple[float, ...] = ()
    strip_angles_deg: tuple[float, ...] = (0.0, 90.0)
    try_tsp: bool = True
    # Route builders: corridor chunks + tour when the chunks sweep at least this share of
    # the weeds, else one tour of every target.
    tour_skip_share: float = 0.5
    # each width is its own sweep plan of the dense components (see corridor_wide_m)
    corridor_widths_m: tuple[float, ...] = (1.2, 1.8)
    corridor_angles_deg: tuple[float, ...] = (0.0, 90.0)
    # Polyline stations along a strip, and the largest corner at one: two fillets of R must
    # fit between stations (2 R tan(corner / 2) <= station, with room for a straight piece,
    # so a corner below 15 deg stays a corner and is not merged into a turn).
    corridor_station_m: float = 0.6
    corridor_lateral_step_m: float = 0.05  # lateral grid of the strip DP
    corridor_max_corner_deg: float = 14.9
    corridor_max_slope_deg: float = 35.0  # off the strip direction
    corridor_overlap_m: float = 0.3  # a strip's path may reach this far into its neighbours
    corridor_miss_penalty: float = 30.0  # per weed a strip leaves to the clean-up tour
    # Backbone sweeps: where a density level's dense components hold at most
    # max_density weeds per square metre on average and span at least min_area_share of
    # the cells with weeds (a field moderately dense throughout), these wide widths make one
    # more sweep plan, its own kind. About half the weeds lie on the wide strips and the
    # tour of the rest hangs on them: shorter than narrow sweeps at 0.28-0.42 weeds/m^2,
    # longer at 0.7 and above.
    corridor_backbone_widths_m: tuple[float, ...] = (3.6,)
    corridor_backbone_max_density: float = 0.45
    corridor_backbone_min_area_share: float = 0.5
    # Mixed fields: corridor chunks on dense grid cells, a tour for the rest.
    hybrid_min_weeds: int = 800  # smaller surveys are always one tour
    # Surveys of at least hybrid_min_weeds are searched and compared with these weights
    # instead (0, 0: the shortest route). Dense fields have energy and turns to spare against
    # a point-to-point tour, not route: weighting curves there made routes 5-25 % longer.
    dense_curved_weight: float = 0.0
    dense_turn_penalty_m: float = 0.0
    # Dense surveys up to this size also try one plain tour of every target beside the
    # corridor hybrids (0: never; the wide sweeps beat it on every dense thesis dataset, and
    # it costs as much as a hybrid).
    tour_max_weeds: int = 0
    # Sweep plans of one density level and one kind (narrower than this, or not) are
    # screened with a quick tour of what they miss; the best of each level and kind gets the
    # full tour and the final routes compete (the quick tour favours narrow sweeps, which
    # leave it fewer weeds, and misranks levels, so it never ranks across them)
    corridor_wide_m: float = 1.5
    dense_cell_m: float = 5.0
    # weeds per square metre for a cell to count as dense; surveys of at least
    # dense_levels_min_weeds try every level, smaller ones the first
    dense_min_density: tuple[float, ...] = (0.2, 0.45)
    dense_levels_min_weeds: int = 3000
    dense_min_weeds: int = 100  # smallest dense component worth a sweep
    # Work budget of each local-search round: cities tried, per target (a count, not a clock,
    # so the plan is the same on every machine; the search usually settles after 1-3).
    search_tries_per_target: int = 6
    # Dubins-aware relocate / reverse moves on the chosen order.
    local_search: bool = True
    local_search_rounds: int = 2
    n_neighbours: int = 8
    # Dense surveys' tours (clean-up of what the sweeps miss) have targets at about R apart,
    # where the Euclidean order is far from the Dubins one: more candidates find moves that
    # 8 do not (routes 3-12 % shorter on the thesis's 4000-10000-weed sets).
    dense_n_neighbours: int = 40
    # Drop targets the path covers anyway, then re-plan: at most this many rounds.
    prune_rounds: int = 1
    sample_step_m: float = 0.05

    def __post_init__(self) -> None:
        _check(
            self,
            {
                "curved_weight": _NONNEG,
                "turn_penalty_m": _NONNEG,
                "dense_curved_weight": _NONNEG,
                "dense_turn_penalty_m": _NONNEG,
                "tour_max_weeds": (0, math.inf, "[]"),
                "corridor_wide_m": _POS,
                "corridor_backbone_max_density": _NONNEG,
                "corridor_backbone_min_area_share": _WEIGHT,
                "dense_n_neighbours": _COUNT,
                "offset_fraction": _WEIGHT,
                "tour_skip_share": _WEIGHT,
                "corridor_station_m": _POS,
                "corridor_lateral_step_m": _POS,
                "dense_cell_m": _POS,
                "search_tries_per_target": _COUNT,
                "n_neighbours": _COUNT,
                "sample_step_m": (0.0, 0.1, "(]"),
            },
        )


@dataclass(frozen=True)
class PlanParams:
    """All parameter sections together, as ``configs/robot.toml`` lays them out."""

    robot: RobotParams = field(default_factory=RobotParams)
    behavioral: BehavioralParams = field(default_factory=BehavioralParams)
    obstacles: ObstacleParams = field(default_factory=ObstacleParams)
    optimized: OptimizedParams = field(default_factory=OptimizedParams)
    field: FieldParams = field(default_factory=FieldParams)  # (shadows dataclasses.field below)
