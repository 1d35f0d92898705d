"""The camera's figures of a run with area targets: detection rate, refinement error, removal.

Area targets are the plan's drone fixes it swept (``planner.problem.area_mask`` on the plan's
weeds and robot, less the weeds it lists unreachable). From ``/camera/detection``:

- *detection rate*: the share of area targets with at least one matched detection;
- *refinement error*: with the true positions (``mission analyze --truth``), the distance
  from each detected area target's last estimate to its true position, beside the drone
  fix's own distance to it (what the camera bought); without them only the estimate's shift
  from the fix is known;
- *removal rate*: the share of area targets the tool reports extracted.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from planner.plandoc import PlanDocument
from planner.problem import area_mask, coverage_radius
from replay.logformat import RunLog
from replay.weeds import WeedOutcomes


def area_targets(plan: PlanDocument) -> np.ndarray:
    """Mask of the plan's area targets (in its weed order)."""
    robot = plan.robot.robot
    sigma = np.array([w.sigma for w in plan.weeds], dtype=float)
    listed = plan.unreachable_ids()
    keep = np.array([w.id not in listed for w in plan.weeds], dtype=bool)
    return area_mask(sigma, coverage_radius(sigma, robot), robot) & keep


def _stats(d: np.ndarray) -> dict[str, float | None]:
    if len(d) == 0:
        return {"mean": None, "p95": None, "max": None}
    return {
        "mean": float(d.mean()),
        "p95": float(np.percentile(d, 95)),
        "max": float(d.max()),
    }


def camera_figures(
    plan: PlanDocument,
    log: RunLog,
    weeds: WeedOutcomes,
    truth: dict[int, tuple[float, float]] | None = None,
) -> dict[str, Any] | None:
    """The figures (None when the plan has no area target)."""
    area = area_targets(plan)
    if not area.any():
        return None
    det = log.detections
    n = len(plan.weeds)
    est = np.full((n, 2), np.nan)
    seen = np.zeros(n, dtype=int)
    if len(det):
        idx = det["weed_index"].astype(int)
        for k in range(len(det)):  # in time order: the last estimate wins
            i = int(idx[k])
            if 0 <= i < n:
                seen[i] += 1
                est[i] = (det["est_x"][k], det["est_y"][k])
    fix = np.array([[w.x, w.y] for w in plan.weeds], dtype=float).reshape(-1, 2)
    detected = area & (seen > 0)
    out: dict[str, Any] = {
        "area_targets": int(area.sum()),
        "detected": int(detected.sum()),
        "detection_rate": float(detected.sum() / area.sum()),
        "detections": int(len(det)),
        "unmatched_detections": int((det["weed_index"] < 0).sum()) if len(det) else 0,
        "not_detected_ids": [plan.weeds[i].id for i in np.flatnonzero(area & (seen == 0))],
        "removal_rate": float((weeds.extracted & area).sum() / area.sum()),
        "estimate_shift_m": _stats(np.hypot(*(est[detected] - fix[detected]).T)),
    }
    if truth is not None:
        have = np.array([i in truth for i in range(n)], dtype=bool) & detected
        t = np.array([truth.get(i, (np.nan, np.nan)) for i in range(n)], dtype=float)
        out["refinement_error_m"] = _stats(np.hypot(*(est[have] - t[have]).T))
        out["fix_error_m"] = _stats(np.hypot(*(fix[have] - t[have]).T))
    return out
