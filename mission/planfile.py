"""``plan.json``: writing a planning outcome, and reading it back for later commands.

The format is documented in docs/plan-format.md. Every coordinate is ENU metres around
``origin`` (x east, y north, yaw radians CCW from east); WGS84 copies are given where an
autopilot or a GIS tool needs them.
"""

from __future__ import annotations

import json
import math
import numbers
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path as FsPath
from typing import Any

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from mission import __version__
from mission.atomic import atomic_write_text
from mission.errors import InputError
from mission.fieldio import polygon_to_lonlat
from mission.geo import EnuFrame, Origin
from mission.jsonio import parse_json
from planner import pathcodec
from planner.motion import (
    direction_runs,
    flags_from_runs,
    has_reverse,
    reverse_pieces,
    reverse_runs,
)
from planner.param_values import params_from_sections
from planner.pipeline import PlanOutcome
from planner.plandoc import (
    FORMAT,
    VERSION,
    PlanDocError,
    PlanDocument,
    PlanOrigin,
    PlanPath,
    PlanPolygon,
    PlanSurvey,
    PlanTarget,
    PlanVerdict,
    PlanWeed,
    StartPose,
    UnreachableWeed,
    as_plan,
    check_version,
)
from planner.plandoc import Waypoint as DocWaypoint
from planner.types import Path, Pose, Problem

# Weeds and targets are rounded to micrometres on write. Path and route poses are written at
# full float precision: Dubins joins can leave samples nanometres apart, and rounding those
# would turn their chord headings into noise that the validator rightly flags on re-read.
XY_DECIMALS = 6
# A new survey refuses every C0/C1 control in an id (mission.survey). A plan or run log may
# come from a version that accepted them: only NUL is refused there (no C string, CAN frame or
# log viewer carries it intact), the rest is read with a warning.
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")


def _polygon_entry(poly: Polygon, frame: EnuFrame, **extra: Any) -> dict[str, Any]:
    """A polygon in both frames, oriented as GeoJSON wants (exterior CCW, holes CW).

    ENU at full precision: the validator judges field containment to 1e-6 m, so must the file.
    """
    poly = orient(poly, 1.0)
    rings = polygon_to_lonlat(poly, frame)
    entry: dict[str, Any] = dict(extra)
    entry["enu"] = [[float(x), float(y)] for x, y in poly.exterior.coords]
    entry["wgs84"] = rings[0]
    if poly.interiors:
        entry["holes_enu"] = [[[float(x), float(y)] for x, y in r.coords] for r in poly.interiors]
        entry["holes_wgs84"] = rings[1:]
    return entry


def _obstacle_polygons(geometry) -> list[Polygon]:
    if geometry is None or geometry.is_empty:
        return []
    if isinstance(geometry, Polygon):
        return [geometry]
    return [g for g in getattr(geometry, "geoms", []) if isinstance(g, Polygon)]


def build_plan(
    outcome: PlanOutcome,
    problem: Problem,
    *,
    origin: Origin,
    weed_lat: np.ndarray,
    weed_lon: np.ndarray,
    params_dict: dict[str, Any],
    survey_source: str,
    obstacle_polygons: Sequence[Polygon] = (),
    obstacle_names: Sequence[str] = (),
    warnings: Sequence[str] = (),
    far_origin: bool = False,
) -> PlanDocument:
    """The plan document (see docs/plan-format.md).

    ``far_origin``: the weeds lie beyond geo.FRAME_RADIUS_M of the origin and the user said
    so (``--far-origin``); recorded so that the validator warns instead of refusing.
    """
    frame = EnuFrame(origin)
    result = outcome.result
    weeds = problem.weeds
    ids = weeds.ids

    runs = reverse_runs(reverse_pieces(result.path)) if has_reverse(result.path) else None
    any_reverse = any(w.reverse for w in outcome.waypoints)

    wp_x = np.array([w.x for w in outcome.waypoints])
    wp_y = np.array([w.y for w in outcome.waypoints])
    # The exact inverse of the weeds' conversion (the 2-D plan frame, docs/geometry.md).
    wp_lat, wp_lon, _ = frame.to_geodetic(wp_x, wp_y)

    # The polygons as the user drew them (repaired), with their names; else the merged shape.
    obstacles = list(obstacle_polygons) or _obstacle_polygons(problem.obstacles)
    names = (
        list(obstacle_names)
        if len(obstacle_names) == len(obstacles)
        else [f"obstacle {i + 1}" for i in range(len(obstacles))]
    )
    metrics = outcome.metrics.as_dict()
    metrics["behaviors"] = result.trace.get("behaviors", [])
    if "shift_percentage" in result.trace:
        metrics["shift_percentage"] = result.trace["shift_percentage"]
    metrics["repaired_weeds"] = [ids[i] for i in result.repaired_weeds]
    metrics["repair_length_m"] = round(result.repair_length_m, 4)
    if "areas" in result.trace:  # area targets (planner.areas): only when the survey has them
        metrics["areas"] = {
            k: round(v, 4) if isinstance(v, float) else v for k, v in result.trace["areas"].items()
        }

    # The typed parts directly (not a dict read back by from_dict: at 100 000 weeds that
    # round trip was seconds); tests/test_planfile.py checks both give the same document.
    path_doc = PlanPath(
        pieces=pathcodec.encode(result.path.poses, result.path.curvature, result.path.reverse),
        reverse_runs=tuple((r[0], r[1]) for r in runs or ()),
        omitted=frozenset() if runs is not None else frozenset({"reverse_runs"}),
    )
    wx = _rounded(weeds.xy, XY_DECIMALS)
    wr = _rounded(weeds.radius, XY_DECIMALS)
    wlat, wlon = np.asarray(weed_lat, dtype=float).tolist(), np.asarray(weed_lon, dtype=float)
    wsig = weeds.sigma.astype(float).tolist()
    txy = _rounded(result.targets.xy, XY_DECIMALS)
    trad = _rounded(result.targets.radius, XY_DECIMALS)
    wp_rev = frozenset() if any_reverse else frozenset({"reverse"})
    glat = _rounded(wp_lat, 9)
    glon = _rounded(wp_lon, 9)
    field_poly = _polygon_part(_polygon_entry(problem.field, frame))
    return PlanDocument(
        format=FORMAT,
        version=VERSION,
        generator=f"weed-mission {__version__}",
        created=datetime.now(UTC).isoformat(timespec="seconds"),
        frame="ENU metres around origin: x east, y north, yaw radians CCW from east",
        origin=PlanOrigin(
            lat=origin.lat,
            lon=origin.lon,
            alt=origin.alt,
            far_origin=far_origin,
            omitted=frozenset() if far_origin else frozenset({"far_origin"}),
        ),
        planner=result.planner,
        survey=PlanSurvey(source=survey_source, weeds=len(weeds)),
        robot=params_from_sections(params_dict),
        robot_sections=params_dict,
        start=StartPose(x=problem.start.x, y=problem.start.y, yaw=problem.start.yaw),
        field=field_poly,
        obstacles=tuple(
            _polygon_part(_polygon_entry(p, frame, name=n))
            for p, n in zip(obstacles, names, strict=True)
        ),
        weeds=tuple(
            PlanWeed(
                id=ids[i],
                lat=wlat[i],
                lon=float(wlon[i]),
                x=wx[i][0],
                y=wx[i][1],
                sigma=wsig[i],
                radius=wr[i],
            )
            for i in range(len(weeds))
        ),
        unreachable=tuple(
            UnreachableWeed(id=u.weed_id, reason=u.reason, detail=u.detail)
            for u in result.unreachable
        ),
        targets=tuple(
            PlanTarget(
                x=txy[k][0],
                y=txy[k][1],
                radius=trad[k],
                weeds=tuple(ids[j] for j in result.targets.members[k]),
            )
            for k in range(len(result.targets))
        ),
        route=result.route.poses,
        path=path_doc,
        waypoints=tuple(
            DocWaypoint(
                seq=i,
                lat=glat[i],
                lon=glon[i],
                x=round(w.x, 4),
                y=round(w.y, 4),
                speed_mps=w.speed_mps,
                curved=w.curved,
                reverse=w.reverse,
                omitted=wp_rev,
            )
            for i, w in enumerate(outcome.waypoints)
        ),
        metrics=metrics,
        validation=_verdict(outcome.validation),
        warnings=tuple(warnings),
        omitted=frozenset({"autopilot"}),
    )


def _verdict(report) -> PlanVerdict:
    """The validator's verdict as written; none yet (the caller validates the path as the
    file holds it: ``mission plan``): not ok, until it has."""
    if report is None:
        return PlanVerdict(ok=False, violations=0, min_clearance_m=None, summary="not validated")
    return PlanVerdict(
        ok=report.ok,
        violations=len(report.violations),
        min_clearance_m=report.min_clearance_m,
        summary=report.summary(),
    )


def _rounded(values: np.ndarray, decimals: int) -> list:
    """Python's correctly rounded ``round`` of every value (numpy's differs in the last
    digit now and then), as nested lists."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 2:
        return [[round(v, decimals) for v in row] for row in arr.tolist()]
    return [round(v, decimals) for v in arr.tolist()]


def _polygon_part(entry: dict[str, Any]) -> PlanPolygon:
    """A :func:`_polygon_entry` as the document's part (what from_dict would make of it)."""
    return PlanPolygon.from_dict(entry)


def dumps_plan(plan: PlanDocument | Mapping[str, Any]) -> str:
    """Readable JSON: indented structure, but each pose / ring point on one line. A mapping
    is laid out as given (any JSON object; tests write partial ones)."""
    if isinstance(plan, PlanDocument):
        data = plan.to_dict()
        # The pose arrays straight from numpy, not through lists of lists (see _dump).
        if "route" in data:
            data["route"] = plan.route
        if "poses" in data["path"]:
            data["path"]["poses"] = plan.path.poses
    else:
        data = plan
    return _dump(data, 0) + "\n"


# One encoder each, made once: json.dumps with non-default separators builds a new encoder
# per call, which at 10^5 weeds and 10^6 poses was most of the writing time.
_ROW = json.JSONEncoder(separators=(",", ":"))
_FLAT = json.JSONEncoder(separators=(", ", ": "), allow_nan=False)
_LIST = json.JSONEncoder(separators=(", ", ": "))


def _is_leaf_list(value: Any) -> bool:
    return isinstance(value, list) and all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in value
    )


_SCALAR_TYPES = frozenset({str, int, float, bool, type(None)})


def _is_scalar(value: Any) -> bool:
    return type(value) in _SCALAR_TYPES or isinstance(value, str | int | float | bool)


def _finite(record: dict[str, Any]) -> bool:
    return all(
        not (isinstance(v, float) and not math.isfinite(v))
        for v in record.values()
        if type(v) is not str
    )


def _dump_lines(value: dict[str, Any], level: int) -> str:
    pad = "  " * (level + 1)
    items = [f"{pad}{json.dumps(k)}: {_dump(v, level + 1)}" for k, v in value.items()]
    return "{\n" + ",\n".join(items) + "\n" + "  " * level + "}"


def _rows(rows: list, level: int) -> str:
    """A list of number lists, one per line: encoded in one call, then broken at the row
    joints (a number's JSON text holds no bracket)."""
    pad = "  " * (level + 1)
    body = _ROW.encode(rows)[1:-1].replace("],[", "],\n" + pad + "[")
    return "[\n" + pad + body + "\n" + "  " * level + "]"


def _dump(value: Any, level: int) -> str:
    pad = "  " * (level + 1)
    end = "  " * level
    if isinstance(value, np.ndarray):  # (M, 3) poses of a document: finite floats
        return _rows(value.tolist(), level) if len(value) else "[]"
    if isinstance(value, dict):
        if not value:
            return "{}"
        if level >= 2 and all(_is_scalar(v) or _is_leaf_list(v) for v in value.values()):
            return _FLAT.encode(value) if _finite(value) else _dump_lines(value, level)
        return _dump_lines(value, level)
    if isinstance(value, list):
        if not value:
            return "[]"
        if _is_leaf_list(value) or all(isinstance(v, str) for v in value):
            return _LIST.encode(value)
        if all(_is_leaf_list(v) for v in value):
            if all(map(_finite_row, value)):
                return _rows(value, level)
            return (
                "[\n"
                + ",\n".join(pad + json.dumps(v, separators=(",", ":")) for v in value)
                + "\n"
                + end
                + "]"
            )
        return "[\n" + ",\n".join(pad + _dump(v, level + 1) for v in value) + "\n" + end + "]"
    if isinstance(value, float) and not math.isfinite(value):
        return "null"
    return json.dumps(value)


def _finite_row(row: list) -> bool:
    return all(not (isinstance(v, float) and not math.isfinite(v)) for v in row)


def write_plan(path: str | FsPath, plan: PlanDocument | Mapping[str, Any]) -> None:
    """``plan.json``, atomically (mission.atomic)."""
    atomic_write_text(path, dumps_plan(plan))


# --------------------------------------------------------------------------- reading


def load_plan(path: str | FsPath) -> PlanDocument:
    """Read and check a plan file; bad files raise InputError naming file and field."""
    p = FsPath(path)
    if not p.exists():
        raise InputError(
            "plan file not found (run `mission plan SURVEY.csv` first, or pass --plan)", file=str(p)
        )
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read plan: {exc}", file=str(p)) from None
    plan = parse_json(text, str(p))
    del text  # tens of megabytes at field scale: gone before the document is built
    check_plan_document(plan, str(p))
    return document(plan, str(p))


def document(plan: Any, file: str) -> PlanDocument:
    """The typed document of a parsed plan (checked by :func:`check_plan_document`); an
    error is an InputError naming ``file`` and the field."""
    try:
        return PlanDocument.from_dict(plan)
    except PlanDocError as exc:
        raise InputError(str(exc), file=file, column=exc.field) from None


def check_plan_document(plan: Any, file: str) -> None:
    """A parsed plan document (plan.json, or the copy a run log carries) is one this tool
    reads: format, version, required fields, then :func:`check_plan`."""
    try:
        check_version(plan)
    except PlanDocError as exc:
        raise InputError(str(exc), file=file, column=exc.field) from None
    for key in ("origin", "robot", "weeds", "path", "waypoints", "field", "start"):
        if key not in plan:
            raise InputError("missing required field", file=file, column=key)
    check_plan(plan, file)


def _number(
    value: Any, file: str, where: str, lo: float = -math.inf, hi: float = math.inf
) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise InputError(f"must be a finite number, got {value!r}", file=file, column=where)
    if not lo <= value <= hi:
        raise InputError(f"{value} is outside [{lo:g}, {hi:g}]", file=file, column=where)
    return float(value)


def _ring(value: Any, file: str, where: str) -> list[tuple[float, float]]:
    if not isinstance(value, list):
        raise InputError("must be a list of [x, y] pairs", file=file, column=where)
    pts = []
    for i, p in enumerate(value):
        if not isinstance(p, list | tuple) or len(p) != 2:
            raise InputError("must be a pair of numbers", file=file, column=f"{where}[{i}]")
        pts.append(
            (_number(p[0], file, f"{where}[{i}][0]"), _number(p[1], file, f"{where}[{i}][1]"))
        )
    if len(pts) >= 2 and pts[0] == pts[-1]:
        pts = pts[:-1]  # closed or open rings are both fine
    if len(set(pts)) < 3:
        raise InputError("a polygon needs at least 3 distinct vertices", file=file, column=where)
    return pts


def _holes(entry: dict[str, Any], file: str, where: str) -> None:
    """``holes_enu`` rings, then the whole polygon: the writer only writes valid ones, and the
    geometry the commands build from an invalid one fails deep inside GEOS."""
    holes = entry.get("holes_enu", [])
    if not isinstance(holes, list):
        raise InputError("must be a list of rings", file=file, column=f"{where}.holes_enu")
    for k, hole in enumerate(holes):
        _ring(hole, file, f"{where}.holes_enu[{k}]")
    poly = Polygon(entry["enu"], holes)
    if not poly.is_valid:
        from shapely.validation import explain_validity

        raise InputError(
            f"not a valid polygon ({explain_validity(poly)})", file=file, column=f"{where}.enu"
        )


def _check_id(wid: str, file: str, i: int) -> list[str]:
    """NUL refused; ``[column]`` if the id holds another control character (warned about)."""
    if "\x00" in wid:
        raise InputError(
            f"{wid!r:.60} contains the control character NUL; re-plan from a survey without it",
            file=file,
            column=f"weeds[{i}].id",
        )
    return [f"weeds[{i}].id"] if _CONTROL.search(wid) else []


def _warn_odd_ids(columns: list[str], file: str) -> None:
    more = f" and {len(columns) - 1} more" if len(columns) > 1 else ""
    print(
        f"warning: {file}: {columns[0]}{more} hold control characters (tab, CR, ...), which "
        "surveys no longer accept; the plan is read as written",
        file=sys.stderr,
    )


def check_plan(plan: dict[str, Any], file: str) -> None:
    """Type and range checks of every field a command reads; InputError names the field."""
    o = plan.get("origin")
    if not isinstance(o, dict):
        raise InputError("must be an object with lat, lon, alt", file=file, column="origin")
    _number(o.get("lat"), file, "origin.lat", -90, 90)
    _number(o.get("lon"), file, "origin.lon", -180, 180)
    _number(o.get("alt", 0.0), file, "origin.alt")
    wps = plan.get("waypoints")
    if not isinstance(wps, list) or not wps:
        raise InputError("must be a non-empty list", file=file, column="waypoints")
    for i, w in enumerate(() if _waypoints_fine(wps) else wps):
        where = f"waypoints[{i}]"
        if not isinstance(w, dict):
            raise InputError("must be an object", file=file, column=where)
        for key in ("lat", "lon", "x", "y", "speed_mps"):
            if key not in w:
                raise InputError("missing", file=file, column=f"{where}.{key}")
        _number(w["lat"], file, f"{where}.lat", -90, 90)
        _number(w["lon"], file, f"{where}.lon", -180, 180)
        _number(w["x"], file, f"{where}.x")
        _number(w["y"], file, f"{where}.y")
        speed = _number(w["speed_mps"], file, f"{where}.speed_mps")
        if speed <= 0:
            raise InputError(
                f"must be positive, got {speed}", file=file, column=f"{where}.speed_mps"
            )
        if not isinstance(w.get("reverse", False), bool):
            raise InputError(
                f"must be true or false, got {w['reverse']!r}", file=file, column=f"{where}.reverse"
            )
    field = plan.get("field")
    if not isinstance(field, dict) or "enu" not in field:
        raise InputError("must be an object with an 'enu' ring", file=file, column="field")
    _ring(field["enu"], file, "field.enu")
    if "wgs84" in field:
        _ring(field["wgs84"], file, "field.wgs84")
    _holes(field, file, "field")
    obstacles = plan.get("obstacles", [])
    if not isinstance(obstacles, list):
        raise InputError("must be a list", file=file, column="obstacles")
    for i, ob in enumerate(obstacles):
        if not isinstance(ob, dict) or "enu" not in ob:
            raise InputError(
                "must be an object with an 'enu' ring", file=file, column=f"obstacles[{i}]"
            )
        _ring(ob["enu"], file, f"obstacles[{i}].enu")
        _holes(ob, file, f"obstacles[{i}]")
    path = plan.get("path")
    _check_reverse_runs(
        path.get("reverse_runs", []) if isinstance(path, dict) else [],
        _path_samples(path, file),
        file,
    )
    weeds = plan.get("weeds", [])
    if not isinstance(weeds, list):
        raise InputError("must be a list", file=file, column="weeds")
    odd_ids: list[str] = []
    for i, w in enumerate(() if _weeds_fine(weeds) else weeds):
        if not isinstance(w, dict):
            raise InputError("must be an object", file=file, column=f"weeds[{i}]")
        if "id" not in w:
            raise InputError("missing", file=file, column=f"weeds[{i}].id")
        wid = w["id"]
        if isinstance(wid, bool) or not isinstance(wid, str | int):
            raise InputError(
                f"must be a string, got {wid!r:.60}", file=file, column=f"weeds[{i}].id"
            )
        if isinstance(wid, str):
            odd_ids += _check_id(wid, file, i)
        _number(w.get("lat"), file, f"weeds[{i}].lat", -90, 90)
        _number(w.get("lon"), file, f"weeds[{i}].lon", -180, 180)
        _number(w.get("x"), file, f"weeds[{i}].x")
        _number(w.get("y"), file, f"weeds[{i}].y")
        if _number(w.get("sigma", 0.0), file, f"weeds[{i}].sigma") < 0:
            raise InputError("must be >= 0", file=file, column=f"weeds[{i}].sigma")
    if odd_ids:
        _warn_odd_ids(odd_ids, file)
    start = plan.get("start")
    if not isinstance(start, dict):
        raise InputError("must be an object with x, y, yaw", file=file, column="start")
    for key in ("x", "y", "yaw"):
        _number(start.get(key), file, f"start.{key}")
    ids = {w["id"] for w in weeds}
    unreachable = plan.get("unreachable", [])
    if not isinstance(unreachable, list):
        raise InputError("must be a list", file=file, column="unreachable")
    for i, u in enumerate(unreachable):
        if not isinstance(u, dict) or not isinstance(u.get("reason"), str):
            raise InputError(
                "must be an object with id and reason", file=file, column=f"unreachable[{i}]"
            )
        if (
            isinstance(u.get("id"), bool)
            or not isinstance(u.get("id"), str | int)
            or (u["id"] not in ids)
        ):
            raise InputError(
                f"names weed {u.get('id')!r}, which is not in 'weeds'",
                file=file,
                column=f"unreachable[{i}].id",
            )
    if not isinstance(plan.get("robot"), dict):
        raise InputError("must be an object of parameter sections", file=file, column="robot")
    from mission.config import params_from_dict

    params_from_dict(plan["robot"], source=file)  # here, so an error names this file
    if "autopilot" in plan:
        ap = plan["autopilot"]
        if not isinstance(ap, dict):
            raise InputError("must be an object", file=file, column="autopilot")
        if "acceptance_radius_m" in ap:
            _number(ap["acceptance_radius_m"], file, "autopilot.acceptance_radius_m", 0.0)


def _path_samples(path: Any, file: str) -> int:
    """The number of samples of ``path``: its ``poses`` (version 1) or its ``pieces``
    (version 2, planner.pathcodec), checked for shape and finiteness."""
    if isinstance(path, dict) and "pieces" in path:
        if "poses" in path:
            raise InputError(
                "holds both 'poses' and 'pieces'; a plan gives one", file=file, column="path"
            )
        arr = _numbers(path["pieces"], 6)
        if arr is None:
            raise InputError(
                "must be a list of [x, y, yaw, kappa, ds, n] numbers",
                file=file,
                column="path.pieces",
            )
        n = arr[:, 5] if arr.size else np.zeros(0)
        bad = np.flatnonzero((n < 1) | (n != np.floor(n)))
        if len(bad):
            raise InputError(
                f"sample count {path['pieces'][int(bad[0])][5]!r} is not a positive integer",
                file=file,
                column=f"path.pieces[{int(bad[0])}][5]",
            )
        return int(n.sum())
    arr = _numbers(path.get("poses") if isinstance(path, dict) else None, 3)
    if arr is None:
        raise InputError("must be a list of [x, y, yaw] numbers", file=file, column="path.poses")
    return len(arr)


def _numbers(rows: Any, width: int) -> np.ndarray | None:
    """``rows`` as a finite (k, width) float array, or None when it is not one."""
    try:
        arr = np.asarray(rows, dtype=float)
    except (TypeError, ValueError, OverflowError):
        return None
    if arr.size == 0:
        return arr.reshape(0, width)
    if arr.ndim != 2 or arr.shape[1] != width or not np.isfinite(arr).all():
        return None
    return arr


# A plan of 10^5 weeds and waypoints is checked in bulk first: when every record is a plain
# object of plain finite numbers in range (what `mission plan` writes), the per-record loop,
# which names the first bad field, is skipped; otherwise it runs and finds it.
def _column_fine(rows: list, key: str, lo: float, hi: float, default: Any = None) -> bool:
    try:
        col = [r[key] for r in rows] if default is None else [r.get(key, default) for r in rows]
    except KeyError:
        return False
    if not all(type(v) is float or type(v) is int for v in col):  # not bool, not None
        return False
    try:
        a = np.array(col, dtype=float)
    except OverflowError:
        return False
    return bool(np.isfinite(a).all() and (a >= lo).all() and (a <= hi).all())


def _waypoints_fine(wps: list) -> bool:
    """Every waypoint passes check_plan's per-waypoint checks (bulk)."""
    inf = math.inf
    return (
        all(type(w) is dict for w in wps)
        and _column_fine(wps, "lat", -90, 90)
        and _column_fine(wps, "lon", -180, 180)
        and _column_fine(wps, "x", -inf, inf)
        and _column_fine(wps, "y", -inf, inf)
        and _column_fine(wps, "speed_mps", math.ulp(0.0), inf)
        and all(type(w.get("reverse", False)) is bool for w in wps)
    )


def _weeds_fine(weeds: list) -> bool:
    """Every weed passes check_plan's per-weed checks, ids without control characters."""
    inf = math.inf
    if not all(type(w) is dict and type(w.get("id")) is str for w in weeds):
        return False
    if _CONTROL.search("|".join(w["id"] for w in weeds)):  # the loop warns or refuses
        return False
    return (
        _column_fine(weeds, "lat", -90, 90)
        and _column_fine(weeds, "lon", -180, 180)
        and _column_fine(weeds, "x", -inf, inf)
        and _column_fine(weeds, "y", -inf, inf)
        and _column_fine(weeds, "sigma", 0.0, inf, default=0.0)
    )


def _check_reverse_runs(runs: Any, m: int, file: str) -> None:
    """``path.reverse_runs``: [first, end) piece ranges, ascending, apart, within the path."""
    where = "path.reverse_runs"
    if not isinstance(runs, list):
        raise InputError("must be a list of [first, end] piece ranges", file=file, column=where)
    prev_end = -1
    for i, r in enumerate(runs):
        ok = (
            isinstance(r, list)
            and len(r) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in r)
        )
        if not ok:
            raise InputError("must be a pair of integers", file=file, column=f"{where}[{i}]")
        first, end = r
        if not (prev_end < first < end <= m - 1):
            raise InputError(
                f"[{first}, {end}] must satisfy {prev_end} < first < end <= {m - 1} "
                "(ascending, apart, pieces of the path)",
                file=file,
                column=f"{where}[{i}]",
            )
        prev_end = end


def plan_origin(plan: PlanDocument | Mapping[str, Any]) -> Origin:
    """The plan frame's origin. A mapping is read for its ``origin`` only: the run loop
    (mission.run.loop) still holds the plan as a dict, its tests a partial one."""
    o = plan.origin if isinstance(plan, PlanDocument) else PlanOrigin.from_dict(plan["origin"])
    return Origin(float(o.lat), float(o.lon), float(o.alt))


def plan_path(plan: PlanDocument | Mapping[str, Any]) -> Path:
    """The sampled path of a plan, with its reverse pieces. Curvature is re-derived from the
    geometry (per run of one direction, so a cusp reads as no bend), never stored."""
    from planner.geometry import discrete_curvature

    doc_path = as_plan(plan).path
    # The document's own poses, read-only (plandoc): shared, not copied (millions of samples
    # at field scale); a consumer that wrote to them would fail loudly, not change the plan.
    poses = np.asarray(doc_path.poses, dtype=float)
    if poses.flags.writeable:
        poses = poses.copy()
    m = len(poses)
    reverse = flags_from_runs([list(r) for r in doc_path.reverse_runs], m)
    curvature = np.zeros(m)
    if m >= 2:
        rev = np.zeros(m - 1, dtype=bool) if reverse is None else reverse[: m - 1]
        for s0, s1, _ in direction_runs(rev, m):
            curvature[s0:s1] = discrete_curvature(poses[s0 : s1 + 1])
        curvature[-1] = curvature[-2]
    return Path(poses=poses, curvature=curvature, reverse=reverse)


def _polygon(entry: PlanPolygon) -> Polygon:
    return Polygon(entry.enu, entry.holes_enu)


def plan_problem(plan: PlanDocument | Mapping[str, Any]) -> tuple[Problem, list]:
    """Rebuild the Problem (and the listed unreachable weeds) a plan was made for."""
    from planner.problem import make_problem
    from planner.types import Unreachable

    doc = as_plan(plan)
    ids = [w.id for w in doc.weeds]
    xy = np.array([[w.x, w.y] for w in doc.weeds], dtype=float).reshape(-1, 2)
    sigma = np.array([w.sigma for w in doc.weeds], dtype=float)
    field = _polygon(doc.field)
    obstacles = None
    if doc.obstacles:
        from shapely.ops import unary_union

        obstacles = unary_union([_polygon(o) for o in doc.obstacles])
    s = doc.start
    problem = make_problem(ids, xy, sigma, field, Pose(s.x, s.y, s.yaw), doc.robot.robot, obstacles)
    index = {w: i for i, w in enumerate(ids)}
    unreachable = [
        Unreachable(weed_index=index[u.id], weed_id=u.id, reason=u.reason, detail=u.detail)
        for u in doc.unreachable
        if u.id in index
    ]
    # The plan's own list is what the validator must judge, so the problem carries it.
    return replace(problem, unreachable=tuple(unreachable)), unreachable


__all__ = [
    "build_plan",
    "dumps_plan",
    "write_plan",
    "load_plan",
    "check_plan_document",
    "document",
    "plan_origin",
    "plan_path",
    "plan_problem",
]
