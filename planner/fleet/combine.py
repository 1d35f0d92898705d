"""One robot's plan from its phases: the phase paths (and transits) end to end, measured,
validated and given waypoints as one plan of the robot's weeds over the whole field.

Each phase was planned from the previous phase's last pose, so the paths join exactly; the
joined path goes through the same metrics, the same validator and the same waypoint
builder as any single plan (planner/pipeline.py), on the robot's own problem (the whole
field, its weeds): the phase regions were only a planning device.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planner.metrics import compute_metrics
from planner.params import PlanParams
from planner.pipeline import PlanOutcome, mission_waypoints
from planner.types import Path, PlanResult, Problem, Route, Targets, Unreachable
from planner.validate import validate


@dataclass(frozen=True)
class Part:
    """A phase's outcome (weeds: robot-problem indices of its weeds, in its order), or a
    transit (outcome None: a path that covers nothing)."""

    name: str
    path: Path
    weeds: np.ndarray
    outcome: PlanOutcome | None = None


def join_paths(paths: list[Path]) -> tuple[Path, list[int]]:
    """The paths end to end (each starts where the previous ends) and the sample index at
    which each begins. Reverse flags are kept."""
    poses, curv, rev, starts = [], [], [], []
    n = 0
    for i, p in enumerate(paths):
        m = len(p.poses)
        flags = np.zeros(m, dtype=bool) if p.reverse is None else np.asarray(p.reverse, bool)
        last = i + 1 == len(paths)
        if i:
            gap = float(np.hypot(*(p.poses[0, :2] - paths[i - 1].poses[-1, :2])))
            if gap > 1e-6:
                raise ValueError(f"phase {i + 1} starts {gap:.3g} m from the end of phase {i}")
        starts.append(n)
        keep = m if last else m - 1  # the next path's first sample is this one's last
        poses.append(p.poses[:keep])
        curv.append(p.curvature[:keep])
        rev.append(flags[:keep])
        n += keep
    r = np.concatenate(rev)
    return (
        Path(
            poses=np.concatenate(poses),
            curvature=np.concatenate(curv),
            reverse=r if r.any() else None,
        ),
        starts,
    )


def combine(
    parts: list[Part], problem: Problem, params: PlanParams, planner: str
) -> tuple[PlanOutcome, list[int]]:
    """The robot's plan from its parts, and the path sample at which each part begins."""
    path, starts = join_paths([p.path for p in parts])
    route_poses, txy, trad, members, unreachable, repaired = [], [], [], [], [], []
    behaviors, phases = [], []
    compute, repair_m = 0.0, 0.0
    for part in parts:
        if part.outcome is None:
            route_poses.append(part.path.poses[[0, -1]])
            phases.append({"phase": part.name, "weeds": 0, "route_m": round(part.path.length, 2)})
            continue
        res = part.outcome.result
        to_robot = part.weeds
        route_poses.append(res.route.poses)
        txy.append(res.targets.xy)
        trad.append(res.targets.radius)
        members += [tuple(int(to_robot[j]) for j in m) for m in res.targets.members]
        unreachable += [replace(u, weed_index=int(to_robot[u.weed_index])) for u in res.unreachable]
        repaired += [int(to_robot[j]) for j in res.repaired_weeds]
        behaviors += list(res.trace.get("behaviors", []))
        compute += res.compute_time_s
        repair_m += res.repair_length_m
        phases.append(
            {
                "phase": part.name,
                "weeds": len(to_robot),
                "route_m": round(res.path.length, 2),
                "unreachable": len(res.unreachable),
            }
        )
    targets = Targets(
        xy=np.concatenate(txy) if txy else np.zeros((0, 2)),
        radius=np.concatenate(trad) if trad else np.zeros(0),
        members=tuple(members),
    )
    result = PlanResult(
        planner=planner,
        targets=targets,
        route=Route(poses=np.concatenate(route_poses)),
        path=path,
        unreachable=unreachable,
        compute_time_s=compute,
        trace={"behaviors": behaviors, "fleet_phases": phases},
        repaired_weeds=repaired,
        repair_length_m=repair_m,
    )
    judged = replace(problem, unreachable=tuple(unreachable))
    metrics = compute_metrics(
        path,
        judged,
        params.robot,
        n_targets=len(targets),
        n_unreachable=len(unreachable),
        compute_time_s=compute,
    )
    report = validate(path, judged, params, unreachable)
    waypoints = mission_waypoints(path, result.route, judged, params, unreachable)
    return PlanOutcome(
        result=result, metrics=metrics, validation=report, waypoints=waypoints
    ), starts


def lost_weeds(unreachable: list[Unreachable]) -> list[int]:
    return sorted({u.weed_index for u in unreachable})
