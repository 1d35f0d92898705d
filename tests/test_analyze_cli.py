"""`mission analyze`: JSON keys, report files, several logs, --plan, damaged and foreign files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from _plans import path_poses
from _synthetic import arc_chain, synthetic_plan, write_synthetic_run

from mission.cli import main
from mission.planfile import write_plan
from replay.logformat import RunLogWriter

ROOT = Path(__file__).resolve().parent.parent
REQUIRED_KEYS = {
    "removal_rate",
    "ate_rmse_m",
    "cross_track_rmse_m",
    "cross_track_p95_m",
    "weeds_planned",
    "weeds_extracted",
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("analyze")
    poses = arc_chain([("S", 12.0), ("L", math.pi * 2.0), ("S", 12.0)])
    weeds = np.array([[3.0, 0.0], [8.0, 0.1], [6.0, 4.0], [30.0, 30.0]])
    plan = synthetic_plan(poses, weeds)
    good, off = d / "good.mcap", d / "offset.mcap"
    write_synthetic_run(good, plan, noise_m=0.01)
    write_synthetic_run(off, plan, lateral_offset_m=0.1, outcomes={"w1": "fault"})
    plan_file = d / "plan.json"
    write_plan(plan_file, plan)
    return {"dir": d, "plan": plan, "good": good, "offset": off, "plan_file": plan_file}


def _json(capsys, *argv) -> dict:
    assert main(["analyze", *map(str, argv), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_has_the_documented_keys(runs, capsys):
    out = _json(capsys, runs["offset"])
    assert REQUIRED_KEYS <= set(out)
    assert out["cross_track_rmse_m"] == pytest.approx(0.10, abs=2e-3)
    assert out["weeds_planned"] == 4 and out["weeds_extracted"] == 2  # w1 fault, w3 far away
    assert out["removal_rate"] == pytest.approx(0.5)
    assert {m["id"]: m["reason"] for m in out["missed"]} == {
        "w1": "tool_fault",
        "w3": "never_reached",
    }
    doc = (ROOT / "docs" / "analysis.md").read_text(encoding="utf-8")
    undocumented = [k for k in out if f"`{k}`" not in doc]
    assert not undocumented, f"keys missing from docs/analysis.md: {undocumented}"
    for k in out["missed_by_reason"]:
        assert f"`{k}`" in doc


def test_human_summary_and_comparison_of_several_logs(runs, capsys):
    assert main(["analyze", str(runs["good"]), str(runs["offset"])]) == 0
    text = capsys.readouterr().out
    assert "cross-track" in text and "removal rate" in text
    assert "| good.mcap |" in text and "| offset.mcap |" in text
    out = _json(capsys, runs["good"], runs["offset"])
    assert [Path(r["log"]).name for r in out["runs"]] == ["good.mcap", "offset.mcap"]


def test_report_files(runs, capsys, tmp_path):
    rep = tmp_path / "report"
    assert main(["analyze", str(runs["good"]), str(runs["offset"]), "--report", str(rep)]) == 0
    names = sorted(p.name for p in rep.iterdir())
    assert names == sorted(
        ["report.md"]
        + [
            f"{s}-{k}.png"
            for s in ("good", "offset")
            for k in ("trajectory", "cross_track", "coverage")
        ]
    )
    for p in rep.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
    md = (rep / "report.md").read_text(encoding="utf-8")
    assert "## Comparison" in md and "![trajectory](good-trajectory.png)" in md
    assert "`w1` (tool_fault)" in md


def test_smoothing_can_be_turned_off(runs, capsys):
    on = _json(capsys, runs["good"])
    off = _json(capsys, runs["good"], "--no-smooth")
    assert on["smoothed"] and not off["smoothed"]
    assert on["cross_track_rmse_m"] < off["cross_track_rmse_m"]


def test_plan_override(runs, capsys, tmp_path):
    out = _json(capsys, runs["offset"], "--plan", runs["plan_file"])
    assert out["cross_track_rmse_m"] == pytest.approx(0.10, abs=2e-3)
    poses = np.asarray(path_poses(runs["plan"]))
    moved = poses.copy()  # the path 0.1 m to its left: where the offset run drove
    moved[:, 0] -= 0.1 * np.sin(poses[:, 2])
    moved[:, 1] += 0.1 * np.cos(poses[:, 2])
    other = dict(runs["plan"], path={"poses": moved.tolist()})
    other_file = tmp_path / "other.json"
    write_plan(other_file, other)
    out = _json(capsys, runs["offset"], "--plan", other_file)
    assert out["cross_track_rmse_m"] < 2e-3  # the other plan is where the vehicle drove
    assert any("not the plan this run logged" in w for w in out["warnings"])


def test_truncated_log_is_analysed_with_a_warning(runs, capsys, tmp_path):
    data = runs["good"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    assert main(["analyze", str(cut), "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert not out["log_complete"] and any("truncated" in w for w in out["warnings"])
    assert "warning: " in captured.err and "truncated" in captured.err
    assert out["samples"] > 100


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 a zip, not a log", b'{"format": 1}'])
def test_foreign_files_exit_2(tmp_path, capsys, content):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    assert main(["analyze", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "not an MCAP file" in err and "bad.mcap" in err


def test_missing_file_exits_2(tmp_path, capsys):
    assert main(["analyze", str(tmp_path / "nope.mcap")]) == 2


def test_log_without_plan_or_positions_exits_2_unless_given_a_plan(runs, tmp_path, capsys):
    empty = tmp_path / "empty.mcap"
    RunLogWriter(empty, plan=runs["plan"], clock=lambda: 0.0).close()
    assert main(["analyze", str(empty)]) == 2
    assert "nothing to analyse" in capsys.readouterr().err

    from mcap.writer import Writer

    noplan = tmp_path / "noplan.mcap"
    with open(noplan, "wb") as fh:  # a log from another tool: positions, but no plan
        w = Writer(fh)
        w.start()
        w.finish()
    assert main(["analyze", str(noplan)]) == 2
    assert "no plan" in capsys.readouterr().err
    assert main(["analyze", str(noplan), "--plan", str(runs["plan_file"])]) == 2
    assert "nothing to analyse" in capsys.readouterr().err
