"""Robot and planner parameters, with the reference thesis's values as defaults.

Each section of ``configs/robot.toml`` maps onto one frozen dataclass here; the loader in
:mod:`mission.config` rejects unknown keys. Units are in the field names.
Defaults: thesis chapter 6 Table 1 (robot, behavioral) and chapter 7 Table 1 (obstacles).
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, fields
from typing import ClassVar

from planner.path import PATH_STEP_M


class ParamError(ValueError):
    """A parameter outside its range; ``key`` names it within its section (or, for a check
    against the field, as ``section.key``)."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key} {message}")
        self.key = key


MAX_ITEMS = 8  # longest list a list parameter takes (each entry is a whole plan variant)
# Most corridor sweeps (levels x widths x directions) of one optimized search: 4 x the
# default's 12, so a dense survey takes at most a few times its default time.
MAX_SWEEP_PLANS = 48
_PLAN_FILE = contextvars.ContextVar("plan_file_ranges", default=False)


@contextlib.contextmanager
def plan_file_ranges() -> Iterator[None]:
    """Within this block parameters are checked as an existing plan file's are: each range
    loosened to :meth:`Range.loose` and lists of any length. Reading a plan written before
    the ranges (R = 0.2 m, step_back_retries = 50) must not refuse it: the ranges guard new
    plans against a hang, not old ones against being validated, simulated or uploaded."""
    token = _PLAN_FILE.set(True)
    try:
        yield
    finally:
        _PLAN_FILE.reset(token)


@dataclass(frozen=True)
class Range:
    """The values a numeric parameter may take: ``lo``..``hi``, ends closed ("[", "]") or open
    ("(", ")"). A list parameter takes at most MAX_ITEMS entries, each in the range."""

    lo: float
    hi: float
    kind: str = "[]"
    # False: ``hi`` bounds a work or physical size (plan files may exceed it); True: it is
    # the quantity's own limit (an angle below 90 deg, a weight, a share), kept for plan files
    strict_hi: bool = False

    def __contains__(self, value: float) -> bool:
        low_ok = value >= self.lo if self.kind[0] == "[" else value > self.lo
        high_ok = value <= self.hi if self.kind[1] == "]" else value < self.hi
        return bool(low_ok and high_ok)

    def text(self) -> str:
        """As docs/configuration.md writes it, e.g. ``[0.25, 50]``."""
        return f"{self.kind[0]}{self.lo:g}, {self.hi:g}{self.kind[1]}"

    def loose(self) -> Range:
        """The range a plan file's value is checked against: the sign the quantity must have
        (a positive lower end becomes "> 0", a negative one none) and no upper end unless it
        is ``strict_hi`` -- what the parameters were checked against before the ranges."""
        if self.lo > 0:
            lo, left = 0.0, "("
        elif self.lo == 0:
            lo, left = 0.0, self.kind[0]
        else:
            lo, left = -math.inf, "("
        hi, right = (self.hi, self.kind[1]) if self.strict_hi else (math.inf, ")")
        return Range(lo, hi, left + right, self.strict_hi)


def _check(obj: object) -> None:
    """Every number finite and within its section's ``RANGES`` (each entry of a list)."""
    ranges: dict[str, Range] = type(obj).RANGES  # type: ignore[attr-defined]
    plan_file = _PLAN_FILE.get()
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if isinstance(value, bool | str):
            continue
        items = value if isinstance(value, tuple) else (value,)
        if isinstance(value, tuple) and len(value) > MAX_ITEMS and not plan_file:
            raise ParamError(f.name, f"takes at most {MAX_ITEMS} entries, got {len(value)}")
        for item in items:
            if isinstance(item, float) and not math.isfinite(item):
                raise ParamError(f.name, f"must be a finite number, got {item!r}")
            rng = ranges[f.name]  # every numeric parameter has one (tests/test_config.py)
            rng = rng.loose() if plan_file else rng
            if item not in rng:
                each = " (each entry)" if isinstance(value, tuple) else ""
                raise ParamError(
                    f.name,
                    f"must be in {rng.text()}{each}, got {item!r} (docs/configuration.md)",
                )


_ANGLE = Range(0.0, 90.0, "()", strict_hi=True)
_WEIGHT = Range(0.0, 1.0, strict_hi=True)
_PERCENT = Range(0.0, 100.0, strict_hi=True)
_RADIUS = Range(0.25, 50.0)  # turning radii: 5 path samples (0.05 m) .. a large tractor's
_DIRECTION = Range(-360.0, 360.0)  # a direction in degrees
_WEEDS = Range(0, 10_000_000)  # a survey size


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
    # The robot's camera (its detection footprint): width across track, length along track,
    # centre ahead (+) of the tool centre. Drone-surveyed weeds are found with it (planner.areas).
    camera_width_m: float = 1.2
    camera_length_m: float = 0.6
    camera_offset_m: float = 0.7
    # Area targets (planner.areas): a weed one pass of the tool cannot cover (r_i <= 0) with
    # sigma <= area_max_sigma_m is swept over its confidence disk at this level (0 = off).
    area_confidence: float = 0.99
    area_max_sigma_m: float = 2.0
    area_station_m: float = 0.1  # spacing of the sweep points along a row

    # Physical ranges of a field weeding robot (docs/configuration.md says why).
    RANGES: ClassVar[dict[str, Range]] = {
        "turning_radius_m": _RADIUS,
        "tool_width_m": Range(0.02, 40.0),
        "tool_length_m": Range(0.01, 3.0),
        "tracking_margin_m": Range(0.0, 1.0),
        "antenna_to_tool_m": Range(-10.0, 10.0),
        "v_straight_mps": Range(0.01, 10.0),
        "v_curved_mps": Range(0.01, 10.0),
        "curved_energy_factor": Range(0.0, 100.0),
        "thesis_turn_curve_m": Range(0.0, 100.0),
        "cusp_stop_s": Range(0.0, 600.0),
        "end_run_out_m": Range(0.0, 50.0),
        "steering_reserve": Range(0.0, 0.5, "[)", strict_hi=True),
        "camera_width_m": Range(0.02, 40.0),
        "camera_length_m": Range(0.01, 10.0),
        "camera_offset_m": Range(-10.0, 10.0),
        "area_confidence": Range(0.0, 0.9999, strict_hi=True),
        "area_max_sigma_m": Range(0.0, 50.0),
        "area_station_m": Range(0.02, 1.0),
    }

    def __post_init__(self) -> None:
        _check(self)
        if self.tracking_margin_m >= self.tool_width_m / 2.0:
            raise ParamError(
                "tracking_margin_m",
                f"must be < tool_width_m / 2 ({self.tool_width_m / 2.0:g}), "
                f"got {self.tracking_margin_m!r}",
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

    RANGES: ClassVar[dict[str, Range]] = {
        "cone_half_angle_deg": _ANGLE,
        "cone_min_range_m": Range(0.0, 100.0),
        "cone_max_range_m": Range(0.0, 1000.0, "(]"),
        "n_orientations": Range(1, 361),
        "orientation_span_deg": Range(0.0, 180.0, "[)", strict_hi=True),
        "n_candidates": Range(1, 50),
        "intermediate_end_min_m": Range(0.0, 100.0),
        "intermediate_min_spacing_m": Range(0.0, 100.0),
        "intermediate_max_offset_m": Range(0.0, 10.0),
        "turn_inner_factor": Range(0.0, 20.0, "(]"),
        "turn_outer_factor": Range(0.0, 50.0, "(]"),
        "turn_growth_m": Range(0.5, 100.0),
        "turn_outer_max_m": Range(0.0, 500.0, "(]"),
        "shift_threshold_pct": Range(0.0, 100.0, "()", strict_hi=True),
        "shift_pct_inner": _PERCENT,
        "shift_pct_outer": _PERCENT,
        "shift_rings": Range(1, 100),
        "dotsp_turn_radius_m": _RADIUS,
        "candidate_distance_weight": _WEIGHT,
        "turn_distance_weight": _WEIGHT,
    }

    def __post_init__(self) -> None:
        _check(self)
        if self.cone_max_range_m <= self.cone_min_range_m:
            raise ParamError(
                "cone_max_range_m",
                f"must be > cone_min_range_m ({self.cone_min_range_m:g}), "
                f"got {self.cone_max_range_m!r}",
            )
        if self.turn_outer_factor <= self.turn_inner_factor:
            raise ParamError(
                "turn_outer_factor",
                f"must be > turn_inner_factor ({self.turn_inner_factor:g}), "
                f"got {self.turn_outer_factor!r}",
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

    RANGES: ClassVar[dict[str, Range]] = {
        "buffer_distance_m": Range(0.0, 20.0),
        "safe_margin_m": Range(0.0, 20.0),
        "grid_cell_m": Range(0.1, 5.0),
        "graph_angle_deg": _ANGLE,
        "max_generations": Range(1, 200),
        "min_step_m": Range(0.1, 50.0),
        "step_reductions": Range(0, 20),
        "waypoint_distance_m": Range(0.1, 1000.0),
        "step_back_retries": Range(0, 20),
        "spur_overshoot_m": Range(0.0, 1.0, strict_hi=True),
    }

    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True)
class FieldParams:
    headland_margin_m: float = 6.0  # default field = weeds' bounding box grown by this

    RANGES: ClassVar[dict[str, Range]] = {"headland_margin_m": Range(0.0, 100.0)}

    def __post_init__(self) -> None:
        _check(self)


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
    # Dubins-aware relocate / reverse / chain moves on the chosen order.
    local_search: bool = True
    local_search_rounds: int = 2
    n_neighbours: int = 8
    # Or-opt: chains of 2 .. this many consecutive targets moved as one (0 or 1: none). Off
    # by default: on the 250-500-weed sets 3 saves 2.2 % of the summed energy but costs 38 %
    # more CPU (250/4), and compute is what misses its target there (docs/benchmarks.md).
    or_opt_max_chain: int = 0
    # Dense surveys' tours (clean-up of what the sweeps miss) have targets at about R apart,
    # where the Euclidean order is far from the Dubins one: more candidates find moves that
    # 8 do not (routes 3-12 % shorter on the thesis's 4000-10000-weed sets).
    dense_n_neighbours: int = 40
    # Dense surveys' tours: chains made 2000/1 and 2000/3 0.3 % / 0.1 % shorter for 23 % / 38 %
    # more CPU.
    dense_or_opt_max_chain: int = 0
    # Drop targets the path covers anyway, then re-plan: at most this many rounds.
    prune_rounds: int = 1
    sample_step_m: float = PATH_STEP_M

    RANGES: ClassVar[dict[str, Range]] = {
        "curved_weight": Range(0.0, 100.0),
        "turn_penalty_m": Range(0.0, 1000.0),
        "turn_min_deg": Range(0.0, 180.0),
        "offset_fraction": _WEIGHT,
        "heading_deltas_deg": Range(0.0, 180.0),
        "heading_grid": Range(0, 36),
        "strip_widths_m": Range(0.1, 100.0),
        "strip_angles_deg": _DIRECTION,
        "tour_skip_share": _WEIGHT,
        "corridor_widths_m": Range(0.1, 20.0),
        "corridor_angles_deg": _DIRECTION,
        "corridor_station_m": Range(0.1, 10.0),
        "corridor_lateral_step_m": Range(0.01, 1.0),
        "corridor_max_corner_deg": Range(0.0, 90.0, "(]"),
        "corridor_max_slope_deg": Range(0.0, 89.0),
        "corridor_overlap_m": Range(0.0, 10.0),
        "corridor_miss_penalty": Range(0.0, 10_000.0),
        "corridor_backbone_widths_m": Range(0.1, 50.0),
        "corridor_backbone_max_density": Range(0.0, 100.0),
        "corridor_backbone_min_area_share": _WEIGHT,
        "hybrid_min_weeds": _WEEDS,
        "dense_curved_weight": Range(0.0, 100.0),
        "dense_turn_penalty_m": Range(0.0, 1000.0),
        "tour_max_weeds": _WEEDS,
        "corridor_wide_m": Range(0.0, 100.0, "(]"),
        "dense_cell_m": Range(0.5, 100.0),
        "dense_min_density": Range(0.0, 100.0),
        "dense_levels_min_weeds": _WEEDS,
        "dense_min_weeds": Range(1, 10_000_000),
        "search_tries_per_target": Range(1, 100),
        "local_search_rounds": Range(0, 10),
        "n_neighbours": Range(1, 200),
        "or_opt_max_chain": Range(0, 10),
        "dense_n_neighbours": Range(1, 200),
        "dense_or_opt_max_chain": Range(0, 10),
        "prune_rounds": Range(0, 10),
        "sample_step_m": Range(0.01, 0.1, strict_hi=True),
    }

    def __post_init__(self) -> None:
        _check(self)
        plans = self.sweep_plans
        if plans > MAX_SWEEP_PLANS and not _PLAN_FILE.get():
            raise ParamError(
                "corridor_widths_m",
                f"with the other sweep lists makes {plans} corridor sweeps (dense_min_density "
                f"{len(self.dense_min_density)} x (corridor_widths_m "
                f"{len(self.corridor_widths_m)} + corridor_backbone_widths_m "
                f"{len(self.corridor_backbone_widths_m)}) x corridor_angles_deg "
                f"{len(self.corridor_angles_deg)}), at most {MAX_SWEEP_PLANS}",
            )

    @property
    def sweep_plans(self) -> int:
        """Corridor sweeps a dense survey's search builds at most: one per density level,
        width (narrow, wide or backbone) and direction (the work is about linear in it)."""
        widths = len(self.corridor_widths_m) + len(self.corridor_backbone_widths_m)
        return len(self.dense_min_density) * widths * len(self.corridor_angles_deg)


@dataclass(frozen=True)
class PlanParams:
    """All parameter sections together, as ``configs/robot.toml`` lays them out."""

    robot: RobotParams = field(default_factory=RobotParams)
    behavioral: BehavioralParams = field(default_factory=BehavioralParams)
    obstacles: ObstacleParams = field(default_factory=ObstacleParams)
    optimized: OptimizedParams = field(default_factory=OptimizedParams)
    field: FieldParams = field(default_factory=FieldParams)  # (shadows dataclasses.field below)
