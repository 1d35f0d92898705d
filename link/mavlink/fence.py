"""Geofence polygons as MAVLink FENCE items (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_*).

Geometry-free: takes vertex lists in degrees, already sized and simplified by the caller.
Each polygon is a run of items with param1 = its vertex count; inclusion polygons carry an
inclusion group in param2 (all ours are group 0). autocontinue is 0: a vertex is never
executed, and ArduPilot stores no autocontinue for fence items (it sends 0 back).
"""

from __future__ import annotations

from collections.abc import Sequence

from link.mavlink.items import Cmd, Frame, MissionItem, MissionType

# Our own conservative cap on vertices per polygon, not an ArduPilot rule: ArduPilot limits the
# total number of fence items by its fence storage (MissionItemProtocol_Fence::max_items) and
# rejects only absurd vertex counts; 70 keeps a field and a few obstacles well inside that.
ARDUPILOT_MAX_VERTICES = 70


def polygon_items(
    vertices: Sequence[tuple[float, float]], *, inclusion: bool, group: int = 0
) -> list[MissionItem]:
    """Items for one polygon; ``vertices`` are (lat, lon) degrees, open ring (no repeat)."""
    vs = list(vertices)
    if len(vs) >= 2 and tuple(vs[0]) == tuple(vs[-1]):
        vs = vs[:-1]
    if len(vs) < 3:
        raise ValueError(f"a fence polygon needs at least 3 vertices, got {len(vs)}")
    cmd = (
        Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION
        if inclusion
        else Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION
    )
    return [
        MissionItem.at(
            lat,
            lon,
            cmd,
            frame=Frame.GLOBAL,
            param1=float(len(vs)),
            param2=float(group) if inclusion else 0.0,
            autocontinue=0,
            mission_type=MissionType.FENCE,
        )
        for lat, lon in vs
    ]


def fence_items(
    inclusions: Sequence[Sequence[tuple[float, float]]],
    exclusions: Sequence[Sequence[tuple[float, float]]] = (),
) -> list[MissionItem]:
    """All polygons as one FENCE list, numbered from 0."""
    out: list[MissionItem] = []
    for poly in inclusions:
        out.extend(polygon_items(poly, inclusion=True))
    for poly in exclusions:
        out.extend(polygon_items(poly, inclusion=False))
    return [it.with_seq(i) for i, it in enumerate(out)]


def fence_polygons(items: Sequence[MissionItem]) -> list[tuple[bool, list[tuple[float, float]]]]:
    """Back from FENCE items to (inclusion, [(lat, lon), ...]) polygons; ignores other items."""
    polys: list[tuple[bool, list[tuple[float, float]]]] = []
    i = 0
    items = list(items)
    while i < len(items):
        it = items[i]
        if it.command not in (
            Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
        ):
            i += 1
            continue
        n = max(int(it.param1), 1)
        run = items[i : i + n]
        polys.append(
            (it.command == Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, [(v.lat, v.lon) for v in run])
        )
        i += n
    return polys
