"""Synthetic plans and run logs with known answers, for the tests and the analysis benchmark.

A synthetic run drives the plan's path on the plan's own speed profile, optionally offset
sideways (a constant lateral error), late (a constant time shift) or noisy, and triggers the
tool as it passes each weed; the outcome of each weed can be scripted. The log is written with
:class:`replay.logformat.RunLogWriter`, exactly as ``mission run`` writes one.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Polygon

from geodesy import TopocentricFrame
from geodesy.frames import along_lateral
from planner.metrics import compute_metrics
from planner.motion import reverse_runs
from planner.params import PlanParams
from planner.plandoc import PlanDocument
from planner.problem import make_problem
from planner.types import Path as PlannerPath
from planner.types import Pose
from replay.logformat import RunLogWriter
from replay.trajectory import path_reverse, plan_pose_at, planned_path, project

ORIGIN = (45.0, 7.0, 250.0)


def arc_chain(
    segments: list[tuple[str, float]],
    *,
    radius: float = 2.0,
    step: float = 0.05,
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Poses (M, 3) along straights 'S' and arcs 'L' / 'R' of ``radius``, ``step`` apart."""
    out = [np.asarray(start, dtype=float)[None, :]]
    pose = np.asarray(start, dtype=float)
    for kind, length in segments:
        kappa = {"S": 0.0, "L": 1.0 / radius, "R": -1.0 / radius}[kind]
        n = max(1, math.ceil(length / step))
        ds = np.linspace(0.0, length, n + 1)[1:]
        x, y, th = pose
        if kappa == 0.0:
            seg = np.column_stack([x + ds * np.cos(th), y + ds * np.sin(th), np.full_like(ds, th)])
        else:
            tt = th + kappa * ds
            seg = np.column_stack(
                [x + (np.sin(tt) - np.sin(th)) / kappa, y - (np.cos(tt) - np.cos(th)) / kappa, tt]
            )
        out.append(seg)
        pose = seg[-1]
    poses = np.concatenate(out)
    poses[:, 2] = (poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return poses


def lawnmower(rows: int, length: float, *, radius: float = 2.0, step: float = 0.05) -> np.ndarray:
    """Rows ``length`` m long, 2R apart, joined by half-circle U-turns."""
    segs: list[tuple[str, float]] = []
    for r in range(rows):
        segs.append(("S", length))
        if r < rows - 1:
            segs.append(("L" if r % 2 == 0 else "R", math.pi * radius))
    return arc_chain(segs, radius=radius, step=step)


def synthetic_plan(
    poses: np.ndarray,
    weeds_xy: np.ndarray,
    *,
    sigma: np.ndarray | None = None,
    params: PlanParams | None = None,
    origin: tuple[float, float, float] = ORIGIN,
    reverse: np.ndarray | None = None,
) -> dict[str, Any]:
    """A plan dict in the plan.json format (docs/plan-format.md) for a given path and weeds.

    ``reverse`` (M-1,): pieces driven backwards (a reverse spur), stored as
    ``path.reverse_runs``."""
    params = params or PlanParams()
    poses = np.asarray(poses, dtype=float)
    weeds_xy = np.asarray(weeds_xy, dtype=float).reshape(-1, 2)
    ids = [f"w{i}" for i in range(len(weeds_xy))]
    enu = TopocentricFrame(*origin)
    pts = np.vstack([poses[:, :2], weeds_xy])
    lo, hi = pts.min(axis=0) - 6.0, pts.max(axis=0) + 6.0
    ring = np.array(
        [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]], [lo[0], lo[1]]]
    )
    field = Polygon(ring)
    start = Pose(*poses[0])
    problem = make_problem(ids, weeds_xy, sigma, field, start, params.robot)
    rev = None if reverse is None else np.asarray(reverse, dtype=bool).reshape(-1)
    rev_samples = None if rev is None else np.concatenate([rev, rev[-1:]])
    metrics = compute_metrics(
        PlannerPath(poses, np.zeros(len(poses)), rev_samples),
        problem,
        params.robot,
        n_targets=len(ids),
        n_unreachable=len(problem.unreachable),
        compute_time_s=0.0,
    )
    wlat, wlon, _ = enu.to_geodetic(weeds_xy[:, 0], weeds_xy[:, 1])
    rlat, rlon, _ = enu.to_geodetic(ring[:, 0], ring[:, 1])
    wp_idx = np.unique(np.concatenate([np.arange(0, len(poses), 16), [len(poses) - 1]]))
    plat, plon, _ = enu.to_geodetic(poses[wp_idx, 0], poses[wp_idx, 1])
    pp = planned_path(poses, params.robot)
    curved = np.concatenate([pp.curved, [False]])
    path: dict[str, Any] = {"poses": poses.tolist()}
    if rev is not None and rev.any():
        path["reverse_runs"] = reverse_runs(rev)
    return {
        "format": "weed-mission-plan",
        "version": 1,
        "generator": "replay.synthetic",
        "frame": "ENU metres around origin: x east, y north, yaw radians CCW from east",
        "origin": {"lat": origin[0], "lon": origin[1], "alt": origin[2]},
        "planner": "synthetic",
        "survey": {"source": "synthetic", "weeds": len(ids)},
        "robot": {
            name: asdict(getattr(params, name))
            for name in ("robot", "behavioral", "obstacles", "field")
        },
        "start": {"x": start.x, "y": start.y, "yaw": start.yaw},
        "field": {"enu": ring.tolist(), "wgs84": np.column_stack([rlon, rlat]).tolist()},
        "obstacles": [],
        "weeds": [
            {
                "id": ids[i],
                "lat": float(wlat[i]),
                "lon": float(wlon[i]),
                "x": float(weeds_xy[i, 0]),
                "y": float(weeds_xy[i, 1]),
                "sigma": float(problem.weeds.sigma[i]),
                "radius": float(problem.weeds.radius[i]),
            }
            for i in range(len(ids))
        ],
        "unreachable": [
            {"id": u.weed_id, "reason": u.reason, "detail": u.detail} for u in problem.unreachable
        ],
        "targets": [],
        "route": [],
        "path": path,
        "waypoints": [
            {
                "seq": k,
                "lat": float(plat[k]),
                "lon": float(plon[k]),
                "x": float(poses[i, 0]),
                "y": float(poses[i, 1]),
                "speed_mps": params.robot.v_curved_mps
                if curved[min(i, len(curved) - 1)]
                else params.robot.v_straight_mps,
                "curved": bool(curved[min(i, len(curved) - 1)]),
            }
            for k, i in enumerate(wp_idx)
        ],
        "metrics": metrics.as_dict(),
        "validation": {"ok": True, "violations": 0, "min_clearance_m": None, "summary": ""},
        "warnings": [],
    }


def write_synthetic_run(
    path: str | Path,
    plan: dict[str, Any],
    *,
    rate_hz: float = 10.0,
    lateral_offset_m: float = 0.0,
    time_shift_s: float = 0.0,
    clock_start_s: float = 1000.0,
    noise_m: float = 0.0,
    seed: int = 0,
    stop_at_s: float | None = None,
    outcomes: dict[str, str] | None = None,
    extracted_unplanned: tuple[int, ...] = (),
    log_accuracy: bool = True,
    yaw_offset_rad: float = 0.0,
    log_yaw: bool = True,
) -> None:
    """Drive ``plan`` and log it. Run time 0 is ``clock_start_s`` on the log clock; the vehicle
    leaves the start ``time_shift_s`` later and then follows the plan's speed profile.

    ``outcomes`` maps weed ids to "extracted" | "missed" | "fault" | "rejected" | "no_ack" |
    "silent" (trigger, no answer at all) | "skip" (never triggered); unlisted weeds get what the
    tool footprint decides at the trigger pose (extracted or missed). Weeds the tool passes
    more than a tool width away are never triggered. ``stop_at_s`` ends the run
    early (run time). ``extracted_unplanned`` logs extractions for these weed indices even if
    the plan lists them unreachable. ``yaw_offset_rad`` is added to the logged heading (a
    crabbing vehicle, or a misaligned compass); the positions stay on the path.
    ``log_yaw`` False: telemetry without a heading (the analysis takes the course instead).
    The plan's reverse pieces are driven backwards, yaw unchanged, at the plan's timing.
    """
    doc = PlanDocument.from_dict(plan)
    robot = doc.robot.robot
    poses = doc.path.poses
    pp = planned_path(poses, robot, path_reverse(doc, len(poses)))
    o = doc.origin
    enu = TopocentricFrame(o.lat, o.lon, o.alt)
    rng = np.random.default_rng(seed)
    end = pp.duration + time_shift_s + 2.0
    if stop_at_s is not None:
        end = min(end, stop_at_s)
    tr = np.arange(0.0, end, 1.0 / rate_hz)
    q = plan_pose_at(pp, tr - time_shift_s)
    q[:, 2] += yaw_offset_rad
    normal = np.column_stack([-np.sin(q[:, 2]), np.cos(q[:, 2])])
    xy = q[:, :2] + lateral_offset_m * normal
    meas = xy + rng.normal(0.0, noise_m, xy.shape) if noise_m > 0 else xy
    lat, lon, alt = enu.to_geodetic(meas[:, 0], meas[:, 1])
    moving = (tr >= time_shift_s) & (tr - time_shift_s <= pp.duration)
    speed_plan = (
        np.gradient(np.interp(tr - time_shift_s, pp.t, pp.s), tr) if len(tr) > 1 else tr * 0
    )
    d = robot.antenna_to_tool_m
    tool = xy + d * np.column_stack([np.cos(q[:, 2]), np.sin(q[:, 2])])

    jobs: list[tuple[float, int, Callable[[RunLogWriter], None]]] = []
    order = 0

    def at(t: float, fn: Callable[[RunLogWriter], None]) -> None:
        nonlocal order
        jobs.append((clock_start_s + t, order, fn))
        order += 1

    for k in range(len(tr)):
        hdg = (90.0 - math.degrees(q[k, 2])) % 360.0
        acc = noise_m if log_accuracy and noise_m > 0 else (0.01 if log_accuracy else None)

        def step(w: RunLogWriter, k: int = k, hdg: float = hdg, acc: float | None = acc) -> None:
            w.fix(lat[k], lon[k], alt[k], horizontal_accuracy_m=acc)
            w.telemetry(
                lat=lat[k],
                lon=lon[k],
                alt=alt[k],
                x=meas[k, 0],
                y=meas[k, 1],
                yaw=q[k, 2] if log_yaw else math.nan,
                heading_deg=hdg if log_yaw else math.nan,
                ground_speed_mps=speed_plan[k],
                mission_seq=0,
                mode="AUTO" if moving[k] else "HOLD",
                armed=True,
                gps_fix_type=6,
                satellites=18,
            )
            w.estimate(tool[k, 0], tool[k, 1], q[k, 2], np.diag([1e-4, 1e-4, 1e-4]))

        at(tr[k], step)

    weeds = doc.weeds
    unreachable = doc.unreachable_ids()
    wxy = np.array([[w.x, w.y] for w in weeds], dtype=float).reshape(-1, 2)
    outcomes = outcomes or {}
    if len(weeds):
        proj = project(wxy, pp)
        t_pass = np.interp(proj.s, pp.s, pp.t) + time_shift_s
        for i, w in enumerate(weeds):
            if w.id in unreachable and i not in extracted_unplanned:
                continue
            t_w = float(t_pass[i])
            if t_w >= end or outcomes.get(w.id) == "skip":
                continue
            k = min(int(round(t_w * rate_hz)), len(tr) - 1)
            x, y, yaw = tool[k, 0], tool[k, 1], q[k, 2]
            along, lateral = (float(v) for v in along_lateral((x, y, yaw), wxy[i]))
            if abs(lateral) > robot.tool_width_m:
                continue  # the companion triggers only weeds it is about to pass over
            inside = (
                abs(along) <= robot.tool_length_m / 2 and abs(lateral) <= robot.tool_width_m / 2
            )
            result = outcomes.get(w.id, "extracted" if inside else "missed")
            seq = i % 256
            tk = tr[k]
            at(
                tk,
                lambda wr, i=i, w=w, seq=seq, x=x, y=y, yaw=yaw, la=lateral, al=along: wr.trigger(
                    weed_index=i,
                    weed_id=w.id,
                    can_seq=seq,
                    attempt=1,
                    lateral_mm=1000 * la,
                    along_mm=1000 * al,
                    x=x,
                    y=y,
                    yaw=yaw,
                ),
            )
            if result == "silent":
                continue
            if result == "no_ack":
                at(
                    tk + 0.3,
                    lambda wr, i=i, w=w, seq=seq: wr.trigger(
                        weed_index=i,
                        weed_id=w.id,
                        can_seq=seq,
                        attempt=2,
                        lateral_mm=0,
                        along_mm=0,
                        x=float("nan"),
                        y=float("nan"),
                        yaw=float("nan"),
                    ),
                )
            elif result in ("fault", "rejected"):
                at(
                    tk + 0.02,
                    lambda wr, i=i, w=w, seq=seq, r=result: wr.tool_status(
                        weed_index=i,
                        weed_id=w.id,
                        can_seq=seq,
                        state="fault" if r == "fault" else "busy",
                        result=r,
                        fault="actuator_stall" if r == "fault" else "none",
                    ),
                )
                continue
            else:
                at(
                    tk + 0.02,
                    lambda wr, i=i, w=w, seq=seq: wr.tool_status(
                        weed_index=i, weed_id=w.id, can_seq=seq, state="busy", result="accepted"
                    ),
                )
            final = "no_ack" if result == "no_ack" else result
            at(
                tk + 0.6,
                lambda wr, i=i, w=w, seq=seq, r=final: wr.tool_status(
                    weed_index=i,
                    weed_id=w.id,
                    can_seq=seq,
                    state="busy" if r == "no_ack" else "ready",
                    result=r,
                ),
            )

    jobs.sort(key=lambda j: (j[0], j[1]))
    now = [clock_start_s]
    with RunLogWriter(path, plan=plan, clock=lambda: now[0]) as writer:
        writer.event("info", "synthetic run started")
        for t, _, fn in jobs:
            now[0] = t
            fn(writer)
        writer.event("info", "synthetic run ended")
