"""One mission over several logs (replay/chain.py, `mission analyze A B --json`): weeds matched
by id across plans, a weed's state combined over the logs, the per-run and per-pass split,
and the two counts that must be 0 (extracted twice, triggered after extracted)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from _synthetic import arc_chain, synthetic_plan, write_synthetic_run

from mission.cli import main
from replay.chain import chain_result, reported_extracted
from replay.logformat import RunLogWriter, read_run_log

WEEDS = np.array([[3.0, 0.0], [8.0, 0.1], [12.0, 0.0], [16.0, -0.1]])


@pytest.fixture(scope="module")
def plan():
    return synthetic_plan(arc_chain([("S", 20.0)]), WEEDS)


def _rest(plan: dict, done: list[str]) -> dict:
    """The plan for the rest: the same weeds, the done ones listed `extracted` (mission.replan)."""
    rest = copy.deepcopy(plan)
    rest["unreachable"] = [{"id": w, "reason": "extracted", "detail": "earlier"} for w in done]
    return rest


def _mission(capsys, *logs: Path) -> dict:
    assert main(["analyze", *map(str, logs), "--json"]) == 0
    return json.loads(capsys.readouterr().out)["mission"]


def test_a_resumed_mission_is_one_result_over_both_logs(plan, tmp_path, capsys):
    a, b = tmp_path / "run-1.mcap", tmp_path / "run-2.mcap"
    # run 1 is stopped after w1 (missed): w2, w3 never triggered
    write_synthetic_run(a, plan, outcomes={"w1": "missed", "w2": "skip", "w3": "skip"})
    write_synthetic_run(b, _rest(plan, ["w0"]), clock_start_s=5000.0)
    assert set(reported_extracted(read_run_log(a))) == {"w0"}
    m = _mission(capsys, a, b)
    assert m["weeds_planned"] == 4 and m["weeds_extracted"] == 4
    assert m["removal_rate"] == pytest.approx(1.0)
    assert m["weeds_extracted_twice"] == 0 and m["triggers_after_extracted"] == 0
    assert [r["weeds_planned"] for r in m["runs"]] == [4, 3]  # run 2 plans the rest only
    assert [r["weeds_extracted"] for r in m["runs"]] == [1, 3]
    assert [r["removal_after"] for r in m["runs"]] == pytest.approx([0.25, 1.0])
    # the single-log analysis of run 1 is unchanged, and its chain is itself
    one = _mission(capsys, a)
    assert one["removal_rate"] == pytest.approx(0.25) and len(one["passes"]) == 1


def test_a_weed_extracted_again_is_counted(plan, tmp_path, capsys):
    """A chain that re-drives the whole plan: w0 is triggered and extracted a second time."""
    a, b = tmp_path / "run-1.mcap", tmp_path / "run-2.mcap"
    write_synthetic_run(a, plan, outcomes={"w1": "missed", "w2": "skip", "w3": "skip"})
    write_synthetic_run(b, plan, clock_start_s=5000.0)
    m = _mission(capsys, a, b)
    assert m["weeds_extracted"] == 4
    assert m["weeds_extracted_twice"] == 1 and m["triggers_after_extracted"] == 1


def test_logs_of_disjoint_plans_are_matched_by_id(plan, tmp_path, capsys):
    """Two robots (or battery parts): different plans, different weeds, one mission."""
    other = synthetic_plan(arc_chain([("S", 20.0)]), WEEDS + [0.0, 0.05])
    for w in other["weeds"]:
        w["id"] = "r2-" + w["id"]
    a, b = tmp_path / "robot-1.mcap", tmp_path / "robot-2.mcap"
    write_synthetic_run(a, plan, outcomes={"w3": "missed"})
    write_synthetic_run(b, other, outcomes={"r2-w0": "no_ack"})
    m = _mission(capsys, a, b)
    assert m["weeds_planned"] == 8 and m["weeds_extracted"] == 6
    assert m["removal_rate"] == pytest.approx(6 / 8)
    assert [r["weeds_extracted"] for r in m["runs"]] == [3, 3]
    assert m["triggers_after_extracted"] == 0


def test_passes_split_a_log_by_time(plan, tmp_path):
    """/mission/pass: triggers and answers after a pass message belong to that pass."""
    path = tmp_path / "run.mcap"
    t = [100.0]
    with RunLogWriter(path, plan=plan, clock=lambda: t[0]) as log:
        log.telemetry(
            lat=45.0, lon=7.0, alt=0.0, x=0.0, y=0.0, yaw=0.0, heading_deg=90.0,
            ground_speed_mps=0.0, mission_seq=0, mode="AUTO", armed=True, gps_fix_type=6,
            satellites=12,
        )  # fmt: skip
        log.mission_pass(1, "plan", ["w0", "w1", "w2", "w3"], 10)

        def shot(i: int, seq: int, result: str, at: float) -> None:
            log.trigger(
                weed_index=i, weed_id=f"w{i}", can_seq=seq, attempt=1, lateral_mm=0.0,
                along_mm=0.0, x=0.0, y=0.0, yaw=0.0, t=at,
            )  # fmt: skip
            log.tool_status(
                weed_index=i, weed_id=f"w{i}", can_seq=seq, state="ready", result=result,
                t=at + 0.1,
            )  # fmt: skip

        for i, r in enumerate(("extracted", "missed", "extracted", "missed")):
            shot(i, i, r, 101.0 + i)
        log.mission_pass(2, "revisit", ["w1", "w3"], 5, t=110.0)
        shot(1, 4, "extracted", 111.0)
        shot(3, 5, "missed", 112.0)
    m = chain_result([read_run_log(path)])
    assert [(p["pass"], p["kind"], p["weeds"]) for p in m["passes"]] == [
        (1, "plan", 4),
        (2, "revisit", 2),
    ]
    assert [p["triggered"] for p in m["passes"]] == [4, 2]
    assert [p["extracted"] for p in m["passes"]] == [2, 1]
    assert [p["removal_after"] for p in m["passes"]] == pytest.approx([0.5, 0.75])
    assert m["weeds_extracted_twice"] == 0 and m["triggers_after_extracted"] == 0
