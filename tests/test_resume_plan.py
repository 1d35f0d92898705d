"""The pieces of `mission run --resume` / `--revisit` without a simulator: the plan for the rest
(mission/replan.py), the weed book's guard, the prior logs, and the command line's checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _synthetic import arc_chain, synthetic_plan, write_synthetic_run

from mission.certify import certify
from mission.cli import main
from mission.errors import MissionError
from mission.planfile import load_plan, write_plan
from mission.replan import DONE_REASON, plan_rest, remaining_ids
from mission.run.resume import read_prior_runs
from mission.run.revisit import left_over
from mission.run.weeds import WeedBook
from planner.geometry import within_reach
from planner.plandoc import PlanDocument
from planner.types import Pose


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    """A real plan (`mission plan`): 8 weeds in two rows."""
    from mission.geo import EnuFrame, Origin

    d = tmp_path_factory.mktemp("resume")
    frame = EnuFrame(Origin(45.8, 15.96, 0.0))
    x = np.tile(2.0 + 3.0 * np.arange(4), 2)
    y = np.repeat([0.0, 6.0], 4)
    lat, lon, _ = frame.to_geodetic(x, y)
    survey = d / "survey.csv"
    survey.write_text(
        "id,lat,lon,sigma\n" + "".join(f"W{i},{lat[i]:.9f},{lon[i]:.9f},0.02\n" for i in range(8))
    )
    out = d / "plan.json"
    assert main(["plan", str(survey), "--planner", "graph", "-o", str(out), "-q"]) == 0
    return load_plan(out)


def test_the_rest_keeps_the_weeds_in_order_and_covers_only_what_is_left(plan):
    done = {"W0", "W1", "W5"}
    start = Pose(6.0, 0.5, 0.0)
    rest = plan_rest(plan, done, start)
    assert [w.id for w in rest.weeds] == [w.id for w in plan.weeds]
    assert {u.id for u in rest.unreachable if u.reason == DONE_REASON} == done
    assert remaining_ids(rest, ()) == [w for w in remaining_ids(plan, ()) if w not in done]
    assert (rest.start.x, rest.start.y, rest.start.yaw) == (6.0, 0.5, 0.0)
    assert math.hypot(rest.path.poses[0][0] - 6.0, rest.path.poses[0][1] - 0.5) < 1e-6
    assert rest.acceptance_radius_m == plan.acceptance_radius_m
    cert = certify(rest)
    assert cert.ok, cert.summary()
    # every weed left is within reach of the new path
    left = [i for i, w in enumerate(rest.weeds) if w.id not in done]
    xy = np.array([[rest.weeds[i].x, rest.weeds[i].y] for i in left])
    r = np.array([rest.weeds[i].radius for i in left])
    hit, _ = within_reach(xy, r, np.asarray(rest.path.poses)[:, :2])
    assert hit.all()


def test_a_start_outside_the_field_is_refused(plan):
    with pytest.raises(MissionError, match="outside the plan's field"):
        plan_rest(plan, set(), Pose(-500.0, 0.0, 0.0))


def test_the_validator_accepts_done_weeds_but_no_other_unknown_reason(plan):
    rest = plan_rest(plan, {"W2"}, Pose(6.0, 0.5, 0.0))
    assert certify(rest).ok
    doc = rest.to_dict()
    doc["unreachable"] = [dict(u, reason="gone") for u in doc["unreachable"]]
    assert not certify(PlanDocument.from_dict(doc)).ok


def test_the_weed_book_never_lets_an_extracted_weed_be_triggered(plan):
    rest = plan_rest(plan, {"W1"}, Pose(6.0, 0.5, 0.0))
    book = WeedBook(plan)
    assert all(book.may_trigger(i) for i in range(len(book)))
    book.replan(rest, frozenset({"W3"}))
    ids = book.ids
    assert not book.may_trigger(ids.index("W1")) and not book.may_trigger(ids.index("W3"))
    assert book.done[ids.index("W1")] and book.done[ids.index("W3")]
    assert book.reachable == len(ids) - 1  # W1 is listed done; W3 only known from a log
    book.extracted.add("W4")  # extracted in this run
    assert not book.may_trigger(ids.index("W4"))
    book.again(ids.index("W4"))
    assert not book.may_trigger(ids.index("W4"))
    assert ids.index("W4") not in left_over(book) and ids.index("W0") in left_over(book)
    shuffled = PlanDocument.from_dict(
        dict(plan.to_dict(), weeds=list(reversed(plan.to_dict()["weeds"])))
    )
    with pytest.raises(ValueError, match="keep the mission's weeds"):
        book.replan(shuffled)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    d = tmp_path_factory.mktemp("prior")
    doc = synthetic_plan(arc_chain([("S", 20.0)]), np.array([[3.0, 0.0], [8.0, 0.1], [12.0, 0.0]]))
    plan_file = d / "plan.json"
    write_plan(plan_file, doc)
    part = d / "part.mcap"
    write_synthetic_run(part, doc, outcomes={"w1": "missed", "w2": "skip"})
    full = d / "full.mcap"
    write_synthetic_run(full, doc)
    return {"dir": d, "plan": plan_file, "part": part, "full": full}


def test_prior_runs_say_what_is_done(synthetic):
    plan = load_plan(synthetic["plan"])
    prior = read_prior_runs([str(synthetic["part"])], plan, str(synthetic["dir"] / "new.mcap"))
    assert prior.extracted == {"w0"} and prior.remaining == ("w1", "w2")
    assert "1 weeds reported extracted" in prior.describe()


def _run(synthetic, *extra: str) -> int:
    return main(
        [
            "run",
            "--plan",
            str(synthetic["plan"]),
            "--can",
            "virtual:resume-test",
            "--log",
            str(synthetic["dir"] / "new.mcap"),
            "--timeout",
            "1",
            *extra,
        ]
    )


def test_a_finished_mission_needs_no_run(synthetic, capsys):
    assert _run(synthetic, "--resume", str(synthetic["full"])) == 0
    assert "nothing to drive" in capsys.readouterr().err
    assert not (synthetic["dir"] / "new.mcap").exists()


def test_bad_resume_input_exits_2(synthetic, tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    assert _run(synthetic, "--resume", str(junk)) == 2
    assert "junk.mcap" in capsys.readouterr().err
    assert _run(synthetic, "--resume", str(tmp_path / "missing.mcap")) == 2
    assert _run(synthetic, "--revisit", "-1") == 2
    # a log of another mission: none of the plan's weeds
    other = synthetic_plan(arc_chain([("S", 10.0)]), np.array([[3.0, 0.0]]))
    other["weeds"][0]["id"] = "elsewhere"
    foreign = tmp_path / "foreign.mcap"
    write_synthetic_run(foreign, other)
    assert _run(synthetic, "--resume", str(foreign)) == 2
    assert "another mission" in capsys.readouterr().err
