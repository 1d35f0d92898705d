"""From ``plan.json`` to MAVLink mission and fence items.

Mission: one NAV_WAYPOINT per plan waypoint (lat/lon as int degrees x 1e7, altitude 0 relative
to home), a DO_CHANGE_SPEED first and wherever the planned speed changes (straight 0.8 <->
curved 0.4 m/s). A waypoint's ``speed_mps`` is the planned speed from that waypoint on
(docs/plan-format.md); where its DO_CHANGE_SPEED goes differs between PX4 and ArduPilot
(see plan_mission_items). ArduPilot keeps its home at seq 0, so for ArduPilot a home item (the
plan origin) comes first; PX4 has none. Reverse legs (reverse spurs, waypoint ``reverse``) get
a DO_SET_REVERSE (param1 1 = backwards, 0 = forwards) wherever the direction changes, placed
like the speed changes; PX4 rover missions cannot reverse, so such a plan is refused for PX4.

Fence (see docs/mavlink.md): the autopilot checks its position estimate, which may sit up to
``margin_m`` from the planned path. So the inclusion polygon is the field grown wherever the
path comes closer than ``margin_m`` to its edge, and each obstacle's exclusion is shrunk away
from the path to keep ``margin_m`` clear. Polygons beyond our 70-vertex cap are
simplified outward (an inclusion only grows, so it still holds the path; an exclusion only
grows, and never closer than ``margin_m`` to the path).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from shapely.geometry import LineString, MultiPolygon, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from link.mavlink.fence import ARDUPILOT_MAX_VERTICES, fence_items
from link.mavlink.items import Cmd, Frame, MissionItem
from mission.errors import InputError, MissionError
from mission.fieldio import polygon_to_lonlat
from mission.geo import EnuFrame, Origin
from mission.planfile import load_plan, plan_origin
from planner.plandoc import PlanDocument, Waypoint, as_plan

DEFAULT_FENCE_MARGIN_M = 0.5  # position error + tracking error the fence must tolerate
_EXCLUSION_SLACK_M = 0.2  # room an exclusion may grow by when simplified


# ---------------------------------------------------------------------- reading the plan


# The plan is read and checked in one place (mission.planfile); this name stays for callers.
read_plan = load_plan


# ---------------------------------------------------------------------- mission items


def _change_speed(speed: float, seq: int = 0) -> MissionItem:
    # param1 1 = ground speed, param3 -1 = throttle unchanged, param4 0 = absolute speed.
    return MissionItem(
        seq=seq,
        command=Cmd.DO_CHANGE_SPEED,
        frame=Frame.MISSION,
        param1=1.0,
        param2=float(speed),
        param3=-1.0,
    )


def _set_reverse(reverse: bool, seq: int = 0) -> MissionItem:
    # param1 1 = drive backwards, 0 = forwards (ArduPilot Rover's DO_SET_REVERSE).
    return MissionItem(
        seq=seq, command=Cmd.DO_SET_REVERSE, frame=Frame.MISSION, param1=1.0 if reverse else 0.0
    )


def home_item(plan: PlanDocument | Mapping[str, Any]) -> MissionItem:
    """Seq 0 for ArduPilot: the plan origin (ArduPilot replaces it with its own home).

    Altitude 0 relative to home: the origin's altitude is ellipsoidal (GNSS), and a
    Frame.GLOBAL item would read it as above mean sea level, tens of metres off (the geoid).
    """
    o = as_plan(plan).origin
    return MissionItem.at(
        float(o.lat), float(o.lon), Cmd.NAV_WAYPOINT, frame=Frame.GLOBAL_RELATIVE_ALT, z=0.0
    )


@dataclass(frozen=True)
class MissionLayout:
    """Where the DO items of a mission for some waypoints go: after the NAV item of each
    key (an index into those waypoints), the speed change / DO_SET_REVERSE it maps to.
    :func:`plan_mission_items` builds the items from it, :func:`mission_item_count` counts
    them (segment sizes, mission.run.segments), so the two cannot disagree."""

    first_speed: float
    changes: dict[int, float]
    flips: dict[int, bool]


def mission_layout(waypoints: Sequence[Waypoint], *, ardupilot: bool) -> MissionLayout:
    """The layout of the mission for ``waypoints`` (non-empty); see plan_mission_items."""
    speed = float(waypoints[0].speed_mps)
    first_speed = speed
    lag = 1 if ardupilot else 0
    changes: dict[int, float] = {}  # NAV index after which a change is placed -> speed
    reversing = False
    flips: dict[int, bool] = {}  # NAV index after which a DO_SET_REVERSE is placed -> reverse
    for i, w in enumerate(waypoints[:-1]):
        s = float(w.speed_mps)
        if not math.isclose(s, speed, rel_tol=1e-6):
            changes[i + lag] = s
            speed = s
        r = bool(w.reverse)
        if r != reversing:
            flips[i + lag] = r
            reversing = r
    return MissionLayout(first_speed, changes, flips)


def mission_item_count(waypoints: Sequence[Waypoint], *, ardupilot: bool) -> int:
    """``len(plan_mission_items(...))`` for a plan with these waypoints, without building
    the items: home (ArduPilot), the first speed, the waypoints and the DO items."""
    if not waypoints:
        return int(ardupilot)
    layout = mission_layout(waypoints, ardupilot=ardupilot)
    return int(ardupilot) + 1 + len(waypoints) + len(layout.changes) + len(layout.flips)


def plan_mission_items(
    plan: PlanDocument | Mapping[str, Any], *, ardupilot: bool
) -> list[MissionItem]:
    """The mission for the plan's waypoints, numbered from 0 (see the module docstring).

    Where a DO_CHANGE_SPEED goes depends on the autopilot. PX4 runs DO items in sequence,
    after reaching the NAV item before them, so the speed for the leg from waypoint k follows
    NAV k. ArduPilot starts the DO items that follow a NAV item as soon as that NAV item
    becomes the target (AP_Mission), so the same change must follow NAV k+1: it then fires on
    reaching waypoint k, for the leg to k+1. A DO_SET_REVERSE for the leg from waypoint k goes
    in the same place (before the speed change there). PX4 has no reverse in rover missions:
    a plan with reverse legs raises MissionError for it.
    """
    plan = as_plan(plan)
    wps = plan.waypoints
    n_reverse = sum(1 for w in wps[:-1] if w.reverse)
    if n_reverse and not ardupilot:
        raise MissionError(
            f"the plan has {n_reverse} reverse legs (reverse spurs into corners no forward turn "
            "reaches) and PX4 rover missions cannot drive backwards; re-plan with "
            "`--set obstacles.reverse_spurs=false` (those weeds are then listed no_turn_room) "
            "or use ArduPilot Rover"
        )
    out: list[MissionItem] = [home_item(plan)] if ardupilot else []  # seq 0
    layout = mission_layout(wps, ardupilot=ardupilot)
    # each item numbered as it is made (its index in the list): no second copy of 10^5 items
    out.append(_change_speed(layout.first_speed, len(out)))  # also the approach to wp 0
    for i, w in enumerate(wps):
        out.append(
            MissionItem.at(
                float(w.lat),
                float(w.lon),
                Cmd.NAV_WAYPOINT,
                seq=len(out),
                frame=Frame.GLOBAL_RELATIVE_ALT,
                z=0.0,
            )
        )
        if i in layout.flips:
            out.append(_set_reverse(layout.flips[i], len(out)))
        if i in layout.changes:
            out.append(_change_speed(layout.changes[i], len(out)))
    return out


# ---------------------------------------------------------------------- fence geometry


@dataclass(frozen=True)
class FenceGeometry:
    """Fence polygons in ENU metres, ready to convert; ``path`` is what they were sized for."""

    inclusion: Polygon
    exclusions: tuple[Polygon, ...]
    path: BaseGeometry
    margin_m: float


def _vertex_count(poly: Polygon) -> int:
    return len(poly.exterior.coords) - 1


def simplify_outward(
    poly: Polygon,
    max_vertices: int,
    *,
    keep_clear_of: BaseGeometry | None = None,
    clearance_m: float = 0.0,
    name: str = "polygon",
) -> Polygon:
    """A polygon with at most ``max_vertices`` that contains ``poly`` (only ever enlarges it).

    Grows ``poly`` by a mitred buffer ``t`` and Douglas-Peucker simplifies by less than ``t``,
    with ``t`` increasing until the vertex count fits; each candidate is checked to contain
    ``poly`` and to stay ``clearance_m`` from ``keep_clear_of``.
    """
    poly = Polygon(poly.exterior)
    if _vertex_count(poly) <= max_vertices:
        return poly
    scale = math.sqrt(max(poly.area, 1e-6))
    tol = 1e-4 * scale
    for _ in range(60):
        grown = poly.buffer(tol, join_style="mitre", mitre_limit=4.0)
        cand = grown.simplify(0.9 * tol, preserve_topology=True)
        if isinstance(cand, MultiPolygon):
            cand = max(cand.geoms, key=lambda g: g.area)
        cand = Polygon(cand.exterior)
        if keep_clear_of is not None and cand.distance(keep_clear_of) < clearance_m - 1e-9:
            break
        if cand.is_valid and cand.covers(poly) and _vertex_count(cand) <= max_vertices:
            return cand
        tol *= 1.4
    hull = poly.convex_hull
    if (
        isinstance(hull, Polygon)
        and _vertex_count(hull) <= max_vertices
        and (keep_clear_of is None or hull.distance(keep_clear_of) >= clearance_m - 1e-9)
    ):
        return hull
    raise MissionError(
        f"cannot reduce {name} to {max_vertices} vertices without bringing it within "
        f"{clearance_m:g} m of the planned path; simplify it in the survey"
    )


def _plan_path_geometry(plan: PlanDocument) -> BaseGeometry:
    xy = np.asarray(plan.path.poses[:, :2], dtype=float)  # millions of samples: no tuples
    if len(xy) < 2:
        xy = [(float(w.x), float(w.y)) for w in plan.waypoints]
    if len(xy) == 1:
        return Point(xy[0])
    return LineString(xy)


def _corridor(path: BaseGeometry, distance: float) -> BaseGeometry:
    """Everything within ``distance`` of ``path`` (a superset: mitred joins, square caps).

    Round buffers are inscribed polygons that fall short of the distance between vertices.
    """
    return path.buffer(
        distance * (1 + 1e-9), join_style="mitre", cap_style="square", mitre_limit=5.0
    )


def fence_geometry(
    plan: PlanDocument | Mapping[str, Any],
    *,
    margin_m: float = DEFAULT_FENCE_MARGIN_M,
    max_vertices: int = ARDUPILOT_MAX_VERTICES,
) -> FenceGeometry:
    """Inclusion and exclusion polygons (ENU) for the plan; see the module docstring."""
    if margin_m < 0:
        raise InputError(f"fence margin must be >= 0, got {margin_m}")
    plan = as_plan(plan)
    path = _plan_path_geometry(plan)
    corridor = _corridor(path, margin_m) if margin_m > 0 else path
    field = Polygon(plan.field.enu).buffer(0)
    inc = unary_union([field, corridor])
    if isinstance(inc, MultiPolygon):
        inc = inc.convex_hull  # the path leaves the field and comes back elsewhere: stay simple
    inc = Polygon(inc.exterior)  # a hole in the inclusion would be an unfenced obstacle
    inc = simplify_outward(inc, max_vertices, name="the field boundary")
    exclusions: list[Polygon] = []
    keep_out = _corridor(path, margin_m + _EXCLUSION_SLACK_M)
    # Holes in the field (a pond, a building) are kept out like obstacles.
    areas = [(ob.name or f"obstacle {i + 1}", ob.enu) for i, ob in enumerate(plan.obstacles)]
    areas += [(f"hole {j + 1} of the field", hole) for j, hole in enumerate(plan.field.holes_enu)]
    for name, ring in areas:
        raw = Polygon(ring).buffer(0)
        shrunk = raw.difference(keep_out)
        parts = [shrunk] if isinstance(shrunk, Polygon) else list(getattr(shrunk, "geoms", []))
        for part in parts:
            if not isinstance(part, Polygon) or part.is_empty or part.area < 1e-4:
                continue
            if part.interiors:
                raise MissionError(f"the planned path runs inside {name}; no exclusion fence fits")
            exclusions.append(
                simplify_outward(
                    part, max_vertices, keep_clear_of=path, clearance_m=margin_m, name=name
                )
            )
    return FenceGeometry(inc, tuple(exclusions), path, margin_m)


def _latlon_ring(poly: Polygon, frame: EnuFrame) -> list[tuple[float, float]]:
    """The exterior as an open (lat, lon) ring, counter-clockwise (fence polygons have no holes)."""
    exterior = polygon_to_lonlat(Polygon(poly.exterior), frame)[0][:-1]
    return [(lat, lon) for lon, lat in exterior]


def fence_latlon(
    geometry: FenceGeometry, origin: Origin
) -> tuple[list[list[tuple[float, float]]], list[list[tuple[float, float]]]]:
    """(inclusions, exclusions) as (lat, lon) vertex lists."""
    frame = EnuFrame(origin)
    return (
        [_latlon_ring(geometry.inclusion, frame)],
        [_latlon_ring(p, frame) for p in geometry.exclusions],
    )


def plan_fence_items(
    plan: PlanDocument | Mapping[str, Any],
    *,
    margin_m: float = DEFAULT_FENCE_MARGIN_M,
    max_vertices: int = ARDUPILOT_MAX_VERTICES,
) -> list[MissionItem]:
    """FENCE items for the plan (inclusion first, then one polygon per exclusion)."""
    plan = as_plan(plan)
    geometry = fence_geometry(plan, margin_m=margin_m, max_vertices=max_vertices)
    inclusions, exclusions = fence_latlon(geometry, plan_origin(plan))
    return fence_items(inclusions, exclusions)
