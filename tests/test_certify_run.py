"""`mission run --force` drives a plan that fails validation, and says so in the MCAP and the
summary (issue 14, part 2). Closed loop against `mission sim`, like tests/test_run_loop.py."""

from __future__ import annotations

import json

from _plans import path_poses, set_path_poses
from test_run_loop import _make_plan, drive_to_end

from replay.logformat import read_run_log


def test_forced_run_is_logged_and_summarised(tmp_path):
    plan_file = _make_plan(tmp_path, n=3)
    plan = json.loads(plan_file.read_text())
    # The edit: path.poses shifted by 3 m (the waypoints, which the rover drives, not)
    set_path_poses(plan, [[x + 3.0, y, yaw] for x, y, yaw in path_poses(plan)])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(plan))
    log = tmp_path / "run.mcap"
    code, run, sim = drive_to_end(bad, log, run_extra=("--force", "--json"), wall_s=120)
    assert code == 0, run.err
    assert "fails validation; driving anyway (--force)" in run.err
    summary = json.loads(run.out.strip().splitlines()[-1])
    assert summary["forced"] is True and summary["validation"].startswith("INVALID")
    events = read_run_log(log).events
    forced = [e for e in events if e.name == "certify"]
    assert len(forced) == 1 and forced[0].level == "warning"
    assert "driven anyway (--force)" in forced[0].text and "INVALID" in forced[0].text
    assert forced[0].t <= min(e.t for e in events)  # the first thing in the log
