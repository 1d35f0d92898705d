"""A battery split driven part by part: each part file is a plan that `mission sim` starts at
(the start pose, then the depot pose the previous part ended in) and `mission run` drives;
`mission analyze` of each part's log, over all parts, finds every planned weed extracted once.

The example survey's split is too long for the suite (about 45 min of field time in 6 parts):
``benchmarks/battery_bench.py`` drives it, results in docs/benchmarks.md.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from mission.cli import main as mission
from mission.geo import EnuFrame, Origin
from mission.planfile import load_plan
from mission.simproc import drive_plan
from replay.logformat import read_run_log

pytestmark = pytest.mark.slow
RUN_WALL_S = 400  # per part: a safety net (lockstep: a loaded machine only slows a run)


def _survey(tmp, rows: int = 2, per_row: int = 4) -> str:
    """Weeds in rows 6 m apart, 3 m along each, slightly off a straight line."""
    frame = EnuFrame(Origin(45.8, 15.96, 0.0))
    x = np.tile(3.0 + 3.0 * np.arange(per_row), rows)
    y = np.repeat(2.0 + 6.0 * np.arange(rows), per_row) + 0.2 * np.sin(np.arange(x.size))
    lat, lon, _ = frame.to_geodetic(x, y)
    path = tmp / "survey.csv"
    path.write_text(
        "id,lat,lon,sigma\n"
        + "".join(f"S{i},{lat[i]:.9f},{lon[i]:.9f},0.02\n" for i in range(x.size))
    )
    return str(path)


def test_a_split_mission_driven_part_by_part_extracts_every_weed_once(tmp_path, capsys):
    survey = _survey(tmp_path)
    whole = tmp_path / "plan.json"
    assert mission(["plan", survey, "-o", str(whole), "-q"]) == 0
    minutes = 0.6 * load_plan(whole).metrics["field_time_s"] / 60.0
    out = tmp_path / "parts"
    assert mission(["plan", survey, "--max-run-min", f"{minutes:.3f}", "--out-dir", str(out)]) == 0
    index = json.loads((out / "parts.json").read_text())
    assert len(index["parts"]) >= 2
    planned = [w for p in index["parts"] for w in p["weeds"]]
    assert len(planned) == len(set(planned)) == 8  # no weed in two parts, none left out
    capsys.readouterr()

    extracted: dict[str, int] = {}
    for entry in index["parts"]:
        plan_file = out / entry["file"]
        log = tmp_path / f"run-{entry['part']}.mcap"
        done = drive_plan(plan_file, log, speedup=30, sim_extra=("--seed", "3"),
                          timeout_s=RUN_WALL_S)  # fmt: skip
        assert done.returncode == 0, done.stderr
        assert done.stopped.get("reason") == "mission complete", done.stopped
        # the simulator put the rover where the part starts: the start, then the depot
        first = read_run_log(log).telemetry
        assert len(first) > 0
        part = load_plan(plan_file)
        assert np.hypot(first["x"][0] - part.start.x, first["y"][0] - part.start.y) < 0.3
        assert abs(np.angle(np.exp(1j * (first["yaw"][0] - part.start.yaw)))) < 0.1
        assert mission(["analyze", str(log), "--json"]) == 0
        result = json.loads(capsys.readouterr().out)
        assert result["weeds_planned"] == len(entry["weeds"])
        assert result["extracted_not_planned_ids"] == []
        assert result["weeds_extracted"] == done.stopped["tool"]["extracted"]  # ground truth
        missed = {m["id"] for m in result["missed"]}
        mine = set(entry["weeds"]) - missed
        assert len(mine) == result["weeds_extracted"]
        for w in mine:
            extracted[w] = extracted.get(w, 0) + 1
    assert all(n == 1 for n in extracted.values())  # no weed extracted in two parts
    assert len(extracted) >= 0.995 * len(planned)
    # the same in one call over the parts' logs: the mission's result (weeds matched by id)
    logs = [str(tmp_path / f"run-{entry['part']}.mcap") for entry in index["parts"]]
    assert mission(["analyze", *logs, "--json"]) == 0
    whole = json.loads(capsys.readouterr().out)["mission"]
    assert whole["weeds_planned"] == len(planned)
    assert whole["weeds_extracted"] == len(extracted)
    assert whole["weeds_extracted_twice"] == 0 and whole["triggers_after_extracted"] == 0
