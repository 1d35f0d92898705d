"""How well a run followed its plan, and what happened to the weeds: one pass over a run log.

:func:`analyze` turns a :class:`~replay.logformat.RunLog` (and its plan) into an
:class:`Analysis`: a flat JSON-ready ``summary`` (the keys documented in ``docs/analysis.md``)
plus the per-sample arrays the report plots. It reads nothing from disk itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from geodesy import TopocentricFrame
from planner.geometry import distance_to_polyline
from planner.plandoc import PlanDocError, PlanDocument
from replay.camera import camera_figures
from replay.logformat import RunLog, RunLogError
from replay.trajectory import (
    FIX_SIGMA_M,
    PlannedPath,
    Projection,
    Stats,
    Track,
    ate,
    estimate_time_offset,
    heading_error,
    interp_angle,
    moving_mask,
    path_reverse,
    planned_path,
    project,
    rpe,
    rts_smooth,
    window_motion,
)
from replay.weeds import WeedOutcomes, weed_outcomes

RPE_DELTAS_M = (1.0, 10.0)


@dataclass(frozen=True)
class Analysis:
    summary: dict[str, Any]
    plan: PlanDocument
    path: PlannedPath
    raw_xy: np.ndarray  # (N, 2) logged positions, ENU
    track: Track  # analysed tool-centre track (smoothed unless disabled)
    projection: Projection
    ate_m: np.ndarray  # (N,)
    time_offset_s: float
    weeds: WeedOutcomes
    coverage_t: np.ndarray  # (N,) track times, for the curves below
    covered_frac: np.ndarray  # (N,) planned weeds the tool has passed within r_i by then
    removed_frac: np.ndarray  # (N,) planned weeds extracted by then
    # (log time, pass number, kind) of each /mission/pass: where a resumed or revisit pass
    # starts (the plots mark them)
    passes: tuple[tuple[float, int, str], ...] = ()


def analyze(
    log: RunLog,
    plan: PlanDocument | None = None,
    *,
    smooth: bool = True,
    accel_sigma: float | None = None,
    truth: dict[int, tuple[float, float]] | None = None,
) -> Analysis:
    """Analyse a run against ``plan`` (default: the plan the log carries); ``truth``: the true
    weed positions by plan index, for the camera's refinement error (replay.camera)."""
    plan_source = "log" if plan is None else "given"
    if plan is None:
        if log.plan is None:
            raise RunLogError(f"{log.path}: the log carries no plan; pass --plan")
        try:
            plan = PlanDocument.from_dict(log.plan)
        except PlanDocError as exc:
            where = f" ({exc.field})" if exc.field else ""
            raise RunLogError(f"{log.path}: the log's plan is unusable{where}: {exc}") from None
    robot = plan.robot.robot
    try:
        poses = plan.path.poses
        pp = planned_path(poses, robot, path_reverse(plan, len(poses)))
    except ValueError as exc:
        raise RunLogError(f"plan path unusable: {exc}") from None

    t, xy, sigma, yaw_logged, source = _positions(log, plan)
    if len(t) < 2:
        raise RunLogError(f"{log.path}: fewer than two usable positions: nothing to analyse")
    if smooth and len(t) >= 3:
        kw = {} if accel_sigma is None else {"accel_sigma": accel_sigma}
        xy_s, _ = rts_smooth(t, xy, sigma, **kw)
    else:
        xy_s = xy.copy()
    speed, travel = window_motion(t, xy_s)
    moving = moving_mask(t, speed)
    course = travel  # direction of travel, held through stops where it is undefined
    if moving.any():
        idx = np.maximum.accumulate(np.where(moving, np.arange(len(t)), 0))
        idx[: np.argmax(moving)] = np.argmax(moving)
        course = course[idx]
    if yaw_logged is not None:
        yaw = yaw_logged  # where the body faces: backwards, the course is opposite to it
        backwards = moving & (np.cos(travel - yaw) < 0.0)
    else:
        # only the course is known: on the plan's reverse pieces the body faces the other way
        backwards = pp.backwards[project(xy_s, pp, course, np.zeros(len(t), bool)).segment]
        yaw = course + np.pi * backwards
    d = robot.antenna_to_tool_m
    tool_xy = xy_s + d * np.column_stack([np.cos(yaw), np.sin(yaw)])
    track = Track(t=t, xy=tool_xy, yaw=yaw, speed=np.where(moving, speed, 0.0))

    proj = project(tool_xy, pp, yaw, backwards)
    tau = estimate_time_offset(t, tool_xy, pp, proj)
    ate_m = ate(t, tool_xy, pp, tau)
    head = heading_error(track, proj)
    weeds = weed_outcomes(plan, log.triggers, log.tool_status, t, tool_xy, robot)
    covered_frac, removed_frac, coverage_driven = _coverage_curves(plan, weeds, track)

    seg = np.hypot(*np.diff(tool_xy, axis=0).T)
    curved_seg = proj.curved[:-1]
    mv = np.flatnonzero(moving)
    field_time = float(t[mv[-1]] - t[mv[0]]) if len(mv) >= 2 else 0.0
    straight_m = float(seg[~curved_seg].sum())
    curved_m = float(seg[curved_seg].sum())
    pm = plan.metrics

    ct = Stats.of(proj.cross_track, signed=True)
    at = Stats.of(ate_m)
    hd = Stats.of(np.degrees(head), signed=True)
    summary: dict[str, Any] = {
        "log": log.path,
        "log_complete": log.complete,
        "plan_source": plan_source,
        "trajectory_source": source,
        "smoothed": bool(smooth and len(t) >= 3),
        "samples": len(t),
        "duration_s": float(t[-1] - t[0]),
        "time_offset_s": tau,
        "cross_track_rmse_m": ct.rmse,
        "cross_track_mean_m": ct.mean,
        "cross_track_p95_m": ct.p95,
        "cross_track_max_m": ct.max,
        "ate_rmse_m": at.rmse,
        "ate_mean_m": at.mean,
        "ate_median_m": at.median,
        "ate_max_m": at.max,
    }
    for delta in RPE_DELTAS_M:
        tr, rot = rpe(track, proj, delta)
        st, sr = Stats.of(tr), Stats.of(np.degrees(rot))
        key = f"rpe_{delta:g}m"
        summary |= {
            f"{key}_rmse_m": st.rmse,
            f"{key}_mean_m": st.mean,
            f"{key}_max_m": st.max,
            f"{key}_rot_rmse_deg": sr.rmse,
            f"{key}_pairs": st.n,
        }
    summary |= {
        "heading_rmse_deg": hd.rmse,
        "heading_mean_deg": hd.mean,
        "heading_p95_deg": hd.p95,
        "heading_max_deg": hd.max,
    }
    summary |= weeds.counts()
    summary |= {
        "coverage_driven": coverage_driven,
        "coverage_planned": _f(pm.get("coverage")),
        "field_time_s": field_time,
        "field_time_planned_s": _f(pm.get("field_time_s", pp.duration)),
        "distance_m": float(seg.sum()),
        "straight_m": straight_m,
        "curved_m": curved_m,
        "energy": straight_m + robot.curved_energy_factor * curved_m,
        "route_length_planned_m": _f(pm.get("route_length_m", pp.length)),
        "straight_planned_m": _f(pm.get("straight_length_m")),
        "curved_planned_m": _f(pm.get("curved_length_m")),
        "energy_planned": _f(pm.get("energy")),
        "missed": [{"id": weeds.ids[i], "reason": r} for i, r in enumerate(weeds.reason) if r],
        "extracted_not_planned_ids": list(weeds.extracted_not_planned),
        "warnings": list(log.warnings) + weeds.warnings,
    }
    p = log.passes
    passes = tuple((float(p.t[k]), int(p["pass"][k]), str(p["kind"][k])) for k in np.argsort(p.t))
    camera = camera_figures(plan, log, weeds, truth)
    if camera is not None:
        summary["camera"] = camera
    return Analysis(
        summary, plan, pp, xy, track, proj, ate_m, tau, weeds, t, covered_frac, removed_frac, passes
    )


def _f(v: Any) -> float | None:
    return None if v is None else float(v)


def _positions(log: RunLog, plan: PlanDocument):
    """Positions to analyse: GNSS fixes (ENU via the plan's origin), else telemetry x, y.

    Returns t, xy, per-sample 1-sigma (m), logged yaw at those times (or None), source name.
    """
    tel = log.telemetry
    if len(log.fixes) >= 2:
        f = log.fixes
        o = plan.origin
        frame = TopocentricFrame(o.lat, o.lon, o.alt)
        # The plan frame is 2-D (docs/geometry.md): latitude/longitude on the origin's height
        # surface, as the planner placed the weeds and the run loop places the fixes; the
        # fix's height does not move it sideways.
        x, y, _ = frame.to_enu(f["lat"], f["lon"])
        t = f.t
        sigma = np.sqrt(f["h_var"])
        source = "fix"
    else:
        t, x, y = tel.t, tel["x"], tel["y"]
        sigma = np.full(len(t), FIX_SIGMA_M)
        source = "telemetry"
    ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(y)
    t, xy, sigma = t[ok], np.column_stack([x[ok], y[ok]]), sigma[ok]
    yaw = None
    if len(tel) >= 2:
        good = np.isfinite(tel["yaw"]) & np.isfinite(tel.t)
        if good.sum() >= 2:
            yaw = interp_angle(t, tel.t[good], tel["yaw"][good])
    return t, xy, sigma, yaw, source


def _coverage_curves(
    plan: PlanDocument, weeds: WeedOutcomes, track: Track
) -> tuple[np.ndarray, np.ndarray, float]:
    """Fractions of planned weeds covered (tool within r_i) and extracted, at each track time.

    Final coverage is exact (distance to the driven polyline); the time a weed became covered
    is that of the first track sample within r_i + half a median step (for the curve).
    """
    n_t = len(track)
    planned = weeds.planned
    n = int(planned.sum())
    if n == 0:
        return np.zeros(n_t), np.zeros(n_t), float("nan")
    radius = np.array([w.radius for w in plan.weeds], dtype=float)[planned]
    wxy = weeds.xy[planned]
    covered = distance_to_polyline(wxy, track.xy) <= radius + 1e-6
    step = float(np.median(np.hypot(*np.diff(track.xy, axis=0).T))) if n_t > 1 else 0.0
    tree = cKDTree(track.xy)
    lists = tree.query_ball_point(wxy, np.maximum(radius, 0.0) + step / 2)
    first = np.array([min(c) if len(c) else n_t for c in lists], dtype=np.int64)
    first = np.where(covered, np.minimum(first, n_t - 1), n_t)
    count = np.bincount(first[first < n_t], minlength=n_t)
    covered_frac = np.cumsum(count) / n
    te = weeds.t_extracted[planned & weeds.extracted]
    removed_frac = np.searchsorted(np.sort(te), track.t, side="right") / n
    return covered_frac, removed_frac, float(covered.mean())


def json_ready(summary: dict[str, Any]) -> dict[str, Any]:
    """NaN / inf become null: strict JSON for machines."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        if isinstance(v, np.generic):
            return clean(v.item())
        return v

    return clean(summary)
