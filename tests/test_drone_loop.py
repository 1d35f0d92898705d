"""A drone survey through the whole loop: `mission plan` sweeps the uncertain weeds, `mission
sim` places the true weeds (--truth) and simulates the camera, `mission run` refines each
weed from the camera's detections and triggers on the estimate, `mission analyze` reports
the camera's figures. Started and stopped as in test_run_loop (lockstep, bounded, every
process stopped); ground truth from the simulator's STOPPED line.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from test_run_loop import PY, drive_to_end, truth

from mission.cli import main as mission
from mission.geo import EnuFrame, Origin
from mission.planfile import load_plan, plan_origin
from replay.logformat import read_run_log

pytestmark = pytest.mark.slow
SIGMA = 0.3


def _drone_plan(tmp, n: int = 5):
    """n weeds along a row, the last two a pair 0.45 m apart (their 0.3 m fixes overlap),
    fixes with sigma 0.3 m; truth: each fix moved by a seeded draw, the pair's placed."""
    frame = EnuFrame(Origin(45.8, 15.96, 0.0))
    x = 2.0 + 3.0 * np.arange(n)
    y = 0.2 * np.sin(np.arange(n))
    x[-1], y[-1] = x[-2] + 0.4, y[-2] + 0.2
    lat, lon, _ = frame.to_geodetic(x, y)
    survey = tmp / "survey.csv"
    survey.write_text(
        "id,lat,lon,sigma\n"
        + "".join(f"D{i},{lat[i]:.9f},{lon[i]:.9f},{SIGMA}\n" for i in range(n))
    )
    plan = tmp / "plan.json"
    argv = ["plan", str(survey), "--planner", "graph", "--set", "field.headland_margin_m=10"]
    assert mission([*argv, "-o", str(plan), "-q"]) == 0
    rng = np.random.default_rng(5)
    tx, ty = x + rng.normal(0, SIGMA, n), y + rng.normal(0, SIGMA, n)
    # the pair: weed n-2 lies nearer weed n-1's fix (0.14 m) than its own (0.32 m), weed n-1
    # 0.18 m from its own: one detection at a time the first seen would take the wrong fix,
    # the joint assignment gives each its own
    tx[-2], ty[-2] = x[-2] + 0.3, y[-2] + 0.1
    tx[-1], ty[-1] = x[-2] + 0.55, y[-2] + 0.3
    tlat, tlon, _ = frame.to_geodetic(tx, ty)
    true = tmp / "truth.csv"
    true.write_text(
        "id,lat,lon\n" + "".join(f"D{i},{tlat[i]:.9f},{tlon[i]:.9f}\n" for i in range(n))
    )
    return plan, true, n


def test_drone_survey_is_found_by_the_camera_and_extracted(tmp_path):
    plan, true, n = _drone_plan(tmp_path, 6)
    doc = load_plan(plan)
    assert not doc.unreachable and doc.metrics["areas"]["weeds"] == n
    log = tmp_path / "run.mcap"
    code, run, sim = drive_to_end(
        plan, log, "--truth", str(true), "--seed", "2", run_extra=("--json",)
    )
    assert code == 0, run.err
    t = truth(sim)
    cam = t["camera"]
    assert cam["detections_sent"] > 0 and cam["detected_passes"] <= cam["passes"]
    # The tool (ground truth) extracted the weeds where they really are, off their fixes:
    # the triggers came from the camera's estimates. Every weed the camera saw (the pair
    # too: each its own fix) is extracted by the end of the run, its revisit pass included
    # (a weed seen but missed is revisited at its refined position): a loss in association,
    # refinement or triggering fails here.
    summary = json.loads(run.out[run.out.index("{") :])
    assert summary["camera"]["area_targets"] == n
    assert summary["camera"]["detected"] + len(summary["camera"]["not_detected"]) == n
    assert len(summary["camera"]["not_detected"]) <= 1
    nd = set(summary["camera"]["not_detected"])
    seen = {i for i, w in enumerate(doc.weeds) if w.id not in nd}
    assert seen <= set(t["tool"]["extracted_weeds"]), (seen, t["tool"]["extracted_weeds"])
    assert summary["passes"][0]["kind"] == "plan"
    assert sum(p["extracted"] for p in summary["passes"]) == summary["extracted_reachable"]
    rl = read_run_log(log)
    assert len(rl.detections) > 0
    matched = rl.detections["weed_index"] >= 0
    assert matched.mean() > 0.9

    analyze = subprocess.run(
        [PY, "-m", "mission", "analyze", str(log), "--json", "--truth", str(true)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert analyze.returncode == 0, analyze.stderr
    a = json.loads(analyze.stdout)["camera"]
    assert a["area_targets"] == n and a["detection_rate"] >= (n - 1) / n
    assert a["removal_rate"] == pytest.approx(t["tool"]["extracted"] / n)
    # the camera's estimate is far closer to the truth than the drone fix
    assert a["fix_error_m"]["mean"] > 3 * a["refinement_error_m"]["mean"]
    # every weed's last estimate within 6 cm of a true weed: its own, but the pair's two
    # fixes overlap and may be taken the other way round (its two estimates then still sit
    # on the two true weeds; the tool extracted both, above)
    det = rl.detections
    frame = EnuFrame(plan_origin(doc))
    tl = [ln.split(",") for ln in true.read_text().splitlines()[1:]]
    tx, ty, _ = frame.to_enu([float(r[1]) for r in tl], [float(r[2]) for r in tl])
    last = {}
    for i, ex, ey in zip(det["weed_index"], det["est_x"], det["est_y"], strict=True):
        if i >= 0:
            last[int(i)] = (float(ex), float(ey))
    err = [np.hypot(tx - ex, ty - ey).min() for ex, ey in last.values()]
    assert len(last) >= n - 1 and max(err) < 0.06, err
