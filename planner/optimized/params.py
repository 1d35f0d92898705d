"""Tuning of the optimized planner, in one frozen section (``[optimized]`` in robot.toml).

Defaults are the values that won on the thesis benchmark (``benchmarks/optimized_bench.py``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class OptimizedParams:
    # Cost the search minimises: metres + curved_weight * curved metres + turn_penalty per arc
    # turning at least turn_min_deg. curved_weight 3 makes it the actual-geometry energy
    # (straight + 4 x curved); the penalty stands in for the thesis's per-turn energy.
    curved_weight: float = 3.0
    turn_penalty_m: float = 6.0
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
    corridor_widths_m: tuple[float, ...] = (0.9, 1.0, 1.2)
    corridor_angles_deg: tuple[float, ...] = (0.0, 90.0)
    corridor_station_m: float = 0.7  # polyline stations along a strip
    corridor_lateral_step_m: float = 0.05  # lateral grid of the strip DP
    corridor_max_corner_deg: float = 14.0  # per station (the fillet must fit between them)
    corridor_max_slope_deg: float = 35.0  # off the strip direction
    corridor_overlap_m: float = 0.3  # a strip's path may reach this far into its neighbours
    corridor_miss_penalty: float = 60.0  # per weed a strip leaves to the clean-up tour
    # Mixed fields: corridor chunks on dense grid cells, a tour for the rest.
    hybrid_min_weeds: int = 800  # smaller surveys are always one tour
    dense_cell_m: float = 5.0
    # weeds per square metre for a cell to count as dense; surveys of at least
    # dense_levels_min_weeds try every level, smaller ones the first
    dense_min_density: tuple[float, ...] = (0.2, 0.45)
    dense_levels_min_weeds: int = 3000
    dense_min_weeds: int = 100  # smallest dense component worth a sweep
    # CPU-time budget of the local search: base + per target (it stops there, still valid).
    time_base_s: float = 0.2
    time_per_target_s: float = 0.002
    # Dubins-aware relocate / reverse moves on the chosen order.
    local_search: bool = True
    local_search_rounds: int = 2
    n_neighbours: int = 8
    # Drop targets the path covers anyway, then re-plan: at most this many rounds.
    prune_rounds: int = 1
    sample_step_m: float = 0.05
