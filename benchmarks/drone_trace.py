"""Where a drone-survey loop lost its weeds (issue 20): one cause per weed not extracted.

Reads a run log (``mission run --log``), the true weeds (a survey file, matched by id) and
the simulator's extracted weeds (its STOPPED line, as benchmarks/drone_bench.py keeps it in
result.json), and for each weed the tool did not extract says which step failed first:

- ``never_detected``: no detection within 0.1 m of its true position (never in view, or the
  camera's 2 % per pass);
- ``unmatched``: it was detected, but every detection of it was matched to no fix (its
  drone fix lies outside the disk the association gates by: ``robot.area_confidence``);
- ``swapped``: detections of it went to another weed's fix (the association failed);
- ``not_triggered``: its own detections refined it, but no trigger was sent for it;
- ``triggered_missed``: triggered (the tool answered ``missed`` or nothing), at an estimate
  the table gives the error of.

Usage: python benchmarks/drone_trace.py RUN.mcap TRUE.csv [RESULT.json]
(without RESULT.json: a run cut short, judged on the weeds its track has passed)
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.geo import EnuFrame  # noqa: E402
from mission.planfile import plan_origin  # noqa: E402
from mission.survey import read_survey  # noqa: E402
from planner.plandoc import PlanDocument  # noqa: E402
from replay.logformat import read_run_log  # noqa: E402


def trace(log_path: str, truth_path: str, result_path: str | None, reach_m: float = 0.25) -> dict:
    """The causes; ``result_path`` None: a run cut short, judged on the weeds the tool's
    track has passed so far (its estimate within ``reach_m`` of the true weed), the tool's
    own answers (the simulated tool answers from the truth) saying which were extracted."""
    log = read_run_log(log_path)
    plan = PlanDocument.from_dict(log.plan)
    frame = EnuFrame(plan_origin(plan))
    survey = read_survey(truth_path)
    by_id = {w: (la, lo) for w, la, lo in zip(survey.ids, survey.lat, survey.lon, strict=True)}
    ids = [w.id for w in plan.weeds]
    lat = np.array([by_id[i][0] for i in ids])
    lon = np.array([by_id[i][1] for i in ids])
    tx, ty, _ = frame.to_enu(lat, lon)
    true = np.column_stack([tx, ty])
    judged = np.ones(len(ids), dtype=bool)
    if result_path is not None:
        res = json.loads(Path(result_path).read_text())
        extracted = {ids[k] for k in res["sim"]["tool"]["extracted_weeds"]}  # (plan indices)
    else:
        ts = log.tool_status
        extracted = {
            ids[int(k)]
            for k, r in zip(ts["weed_index"], ts["result"], strict=True)
            if r == "extracted" and 0 <= int(k) < len(ids)
        }
        est = np.column_stack([np.asarray(log.estimates["x"]), np.asarray(log.estimates["y"])])
        from scipy.spatial import cKDTree

        judged = cKDTree(est).query(true)[0] <= reach_m
    det = log.detections
    dxy = np.column_stack([np.asarray(det["x"], float), np.asarray(det["y"], float)])
    dw = np.asarray(det["weed_index"], int)
    trig = set(np.asarray(log.triggers["weed_index"], int).tolist()) if len(log.triggers) else set()
    causes: Counter = Counter()
    rows = []
    for i, wid in enumerate(ids):
        if not judged[i] or wid in extracted or wid in plan.unreachable_ids():
            continue
        near = np.hypot(*(dxy - true[i]).T) <= 0.1 if len(dxy) else np.zeros(0, bool)
        own = near & (dw == i)
        if not near.any():
            cause = "never_detected"
        elif not (dw[near] >= 0).any():
            cause = "unmatched"
        elif not own.any():
            cause = "swapped"
        elif i not in trig:
            cause = "not_triggered"
        else:
            cause = "triggered_missed"
        est = det["est_x"][dw == i], det["est_y"][dw == i]
        err = (
            float(np.hypot(est[0][-1] - true[i, 0], est[1][-1] - true[i, 1]))
            if (dw == i).any()
            else float("nan")
        )
        causes[cause] += 1
        rows.append({"id": wid, "cause": cause, "estimate_error_m": round(err, 3)})
    listed = plan.unreachable_ids()
    n = sum(1 for i, w in enumerate(ids) if judged[i] and w not in listed)
    got = sum(1 for i, w in enumerate(ids) if judged[i] and w not in listed and w in extracted)
    return {"weeds": n, "extracted": got, "causes": dict(causes), "lost": rows}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("log")
    ap.add_argument("truth")
    ap.add_argument("result", nargs="?", help="result.json; without: a run cut short")
    a = ap.parse_args()
    print(json.dumps(trace(a.log, a.truth, a.result), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
