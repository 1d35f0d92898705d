"""Runs that fit a battery (planner/split.py, `mission plan --max-run-min`): every part within
the bound, a valid plan from where the robot stands back to the depot, the weeds an exact
partition, and clear errors where the split cannot be done."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from mission.certify import certify
from mission.cli import main as mission
from mission.planfile import load_plan
from planner.params import PlanParams, RobotParams
from planner.pipeline import run_planner
from planner.problem import make_problem
from planner.split import SplitError, check_bound, check_depot, split_mission
from planner.types import Pose
from planner.validate import validate

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "pasture"


def _problem(obstacles=None, n: int = 30, seed: int = 4):
    rng = np.random.default_rng(seed)
    field = box(0.0, 0.0, 40.0, 24.0)
    xy = np.column_stack([rng.uniform(3, 37, n), rng.uniform(4, 21, n)])
    if obstacles is not None:  # one weed inside the keep-out: listed unreachable
        c = obstacles.representative_point()
        xy = np.vstack([xy, [c.x, c.y]])
    sigma = np.full(len(xy), 0.02)
    sigma[0] = 0.3  # r_i <= 0: unreachable ("uncertainty"; point weeds only, no area targets)
    params = PlanParams(robot=RobotParams(area_confidence=0.0))
    ids = [f"W{i}" for i in range(len(xy))]
    start = Pose(20.0, 2.0, math.pi / 2)
    problem = make_problem(ids, xy, sigma, field, start, params.robot, obstacles)
    if obstacles is not None:
        from planner.obstacles import mark_unreachable

        problem = mark_unreachable(problem, params)
    return problem, params


@pytest.fixture(scope="module")
def planned():
    problem, params = _problem(obstacles=box(17.0, 10.0, 23.0, 14.0))
    outcome = run_planner(problem, params, "behavioral")
    assert outcome.validation.ok
    return problem, params, outcome


def _listed(problem, outcome) -> set[int]:
    return {u.weed_index for u in problem.unreachable} | {
        u.weed_index for u in outcome.result.unreachable
    }


def _check_parts(problem, params, outcome, split, depot) -> None:
    listed = _listed(problem, outcome)
    seen: list[int] = []
    start = problem.start.as_array()
    for k, part in enumerate(split.parts, 1):
        assert part.number == k
        assert part.field_time_s <= split.max_run_s + 1e-9
        path = part.outcome.result.path
        # the same independent validator every plan goes through, on the whole part
        report = validate(path, part.problem, params, part.outcome.result.unreachable)
        assert report.ok, report.summary()
        assert np.allclose(path.poses[0], start)  # from where the robot stands
        assert np.hypot(*(path.poses[-1, :2] - np.asarray(depot))) < 1e-6  # back at the depot
        start = path.poses[-1]
        ids = set(part.problem.weeds.ids)
        assert {problem.weeds.ids[i] for i in part.weeds} <= ids
        if k == 1:  # the mission's unreachable weeds are listed (with reasons) in part 1
            assert {u.weed_id for u in part.outcome.result.unreachable} == {
                problem.weeds.ids[i] for i in listed
            }
        else:
            assert not part.outcome.result.unreachable
            assert ids == {problem.weeds.ids[i] for i in part.weeds}
        seen.extend(part.weeds)
    reachable = set(range(len(problem.weeds))) - listed
    assert len(seen) == len(set(seen))  # no weed in two parts
    assert set(seen) == reachable  # every reachable weed in one


def test_parts_fit_the_bound_and_partition_the_weeds(planned):
    problem, params, outcome = planned
    max_s = 0.3 * outcome.metrics.field_time_s
    split = split_mission(problem, params, outcome, max_run_s=max_s)
    assert len(split.parts) >= 4
    assert _listed(problem, outcome) >= {0, len(problem.weeds) - 1}  # both unreachable
    _check_parts(problem, params, outcome, split, (problem.start.x, problem.start.y))
    assert split.unsplit.field_time_s == outcome.metrics.field_time_s
    assert split.field_time_s == pytest.approx(sum(p.field_time_s for p in split.parts))


def test_balanced_parts_are_as_many_and_no_longer(planned):
    problem, params, outcome = planned
    max_s = 0.3 * outcome.metrics.field_time_s
    greedy = split_mission(problem, params, outcome, max_run_s=max_s, balance=False)
    even = split_mission(problem, params, outcome, max_run_s=max_s)
    assert greedy.cut_to_s is None and even.max_run_s == greedy.max_run_s == max_s
    assert len(even.parts) == len(greedy.parts)
    longest = max(p.field_time_s for p in even.parts)
    assert longest <= max(p.field_time_s for p in greedy.parts) + 1e-9
    if even.cut_to_s is not None:
        assert longest <= even.cut_to_s + 1e-9 < max_s
    _check_parts(problem, params, outcome, even, (problem.start.x, problem.start.y))
    _check_parts(problem, params, outcome, greedy, (problem.start.x, problem.start.y))


def test_a_depot_elsewhere_and_a_bound_that_holds_the_whole_mission(planned):
    problem, params, outcome = planned
    depot = (36.0, 20.0)
    split = split_mission(problem, params, outcome, max_run_s=0.35 * 3600, depot=depot)
    assert len(split.parts) == 1  # everything fits: one part, from the start to the depot
    _check_parts(problem, params, outcome, split, depot)
    split = split_mission(
        problem, params, outcome, max_run_s=0.4 * outcome.metrics.field_time_s, depot=depot
    )
    assert len(split.parts) >= 3
    _check_parts(problem, params, outcome, split, depot)


# a dead-end slot narrower than 2R (tests/test_spurs.py): its weed only a reverse spur reaches
U_SHAPE = Polygon([(8, 8), (28, 8), (28, 24), (21, 24), (21, 16), (15, 16), (15, 24), (8, 24)])
SLOT = [(18.0, 17.5), (25, 25), (35, 5), (5, 38), (20, 30), (33, 20), (17.5, 30), (28, 17.8)]


@pytest.mark.parametrize("minutes", [3.2, 4.0, 5.0])
def test_a_part_keeps_a_reverse_spur_whole(minutes):
    params = PlanParams()
    xy = np.array(SLOT, dtype=float)
    ids = [f"w{i}" for i in range(len(xy))]
    field, start = box(0.0, 0.0, 40.0, 40.0), Pose(35.0, 2.0, np.pi / 2)
    problem = make_problem(ids, xy, None, field, start, params.robot, U_SHAPE)
    outcome = run_planner(problem, params, "behavioral")
    assert outcome.validation.ok and outcome.metrics.cusps >= 2  # the plan has a spur
    split = split_mission(problem, params, outcome, max_run_s=60.0 * minutes)
    assert len(split.parts) >= 2
    _check_parts(problem, params, outcome, split, (start.x, start.y))
    rev = outcome.result.path.reverse
    for part in split.parts:
        c0, c1 = part.span
        assert not rev[max(c0 - 1, 0)] and not rev[c0] and not rev[c1 - 1]  # cut forwards
    spur = [p for p in split.parts if p.outcome.metrics.cusps]
    assert len(spur) == 1 and 0 in spur[0].weeds  # the slot's weed, spur and all
    assert spur[0].outcome.metrics.cusps == outcome.metrics.cusps


def test_errors_name_the_option(planned):
    problem, params, outcome = planned
    with pytest.raises(SplitError, match="round trip to weed") as exc:
        split_mission(problem, params, outcome, max_run_s=20.0)
    assert exc.value.option == "--max-run-min"
    for depot, text in (
        ((50.0, 5.0), "outside the field"),
        ((20.0, 12.0), "inside an obstacle"),
        ((float("nan"), 1.0), "not finite"),
    ):
        with pytest.raises(SplitError, match=text) as exc:
            split_mission(problem, params, outcome, max_run_s=600.0, depot=depot)
        assert exc.value.option == "--depot"
    with pytest.raises(SplitError, match="positive"):
        split_mission(problem, params, outcome, max_run_s=0.0)


def test_the_check_before_planning_is_a_lower_bound(planned):
    problem, params, outcome = planned
    depot = (problem.start.x, problem.start.y)
    with pytest.raises(SplitError, match="at least") as exc:
        check_bound(problem, params, depot, 20.0)
    assert exc.value.option == "--max-run-min"
    # the shortest bound the split accepts passes the early check
    lo, hi = 20.0, outcome.metrics.field_time_s
    for _ in range(6):
        mid = 0.5 * (lo + hi)
        try:
            split_mission(problem, params, outcome, max_run_s=mid)
            hi = mid
        except SplitError:
            lo = mid
    check_bound(problem, params, depot, hi)
    check_depot(problem, params, depot)


def test_a_depot_cut_off_by_a_wall_is_refused():
    wall = box(-1.0, 12.0, 41.0, 13.0)  # across the whole field
    problem, params = _problem(obstacles=wall, n=10)
    outcome = run_planner(problem, params, "behavioral")
    with pytest.raises(SplitError, match="cut off from the start") as exc:
        split_mission(problem, params, outcome, max_run_s=600.0, depot=(20.0, 20.0))
    assert exc.value.option == "--depot"


# ------------------------------------------------------------------ the command line

EXAMPLE_ARGS = [
    str(EXAMPLE / "survey.csv"),
    "--field",
    str(EXAMPLE / "field.geojson"),
    "--obstacles",
    str(EXAMPLE / "obstacles.geojson"),
    # (point weeds only: R008, sigma 0.2 m, is listed unreachable, not an area target; a plan
    # with area targets is not split, planner.split)
    "--set",
    "robot.area_confidence=0",
]


@pytest.fixture(scope="module")
def example_split(tmp_path_factory):
    out = tmp_path_factory.mktemp("parts")
    (out / "part-99.json").write_text("{}")  # left by an earlier, longer split
    code = mission(["plan", *EXAMPLE_ARGS, "--max-run-min", "8", "--out-dir", str(out), "-q"])
    assert code == 0
    return out


def test_the_example_split_writes_valid_parts_and_an_index(example_split, tmp_path):
    out = example_split
    index = json.loads((out / "parts.json").read_text())
    assert index["format"] == "weed-mission-parts" and index["version"] == 1
    assert index["max_run_min"] == 8
    times = [p["field_time_s"] for p in index["parts"]]
    assert index["cut_to_min"] is not None and max(times) <= 60 * index["cut_to_min"] < 8 * 60
    k = index["totals"]["parts"]
    assert k == len(index["parts"]) >= 4
    assert sorted(f.name for f in out.iterdir()) == sorted(
        ["parts.json", *(f"part-{i}.json" for i in range(1, k + 1))]
    )  # part-99.json from the earlier split is gone
    whole = tmp_path / "plan.json"
    assert mission(["plan", *EXAMPLE_ARGS, "-o", str(whole), "-q"]) == 0
    plan = load_plan(whole)
    reachable = {w.id for w in plan.weeds} - plan.unreachable_ids()
    assert [u["id"] for u in index["unreachable"]] == sorted(plan.unreachable_ids())
    assert index["depot"]["x"] == pytest.approx(plan.start.x)
    assert index["depot"]["y"] == pytest.approx(plan.start.y)
    seen: list[str] = []
    start = plan.start
    for entry in index["parts"]:
        part = load_plan(out / entry["file"])
        assert certify(part).ok  # what validate, upload and run check
        assert part.start == start  # the depot pose the previous part ended in
        assert entry["field_time_s"] <= 8 * 60 + 1e-6
        assert entry["field_time_s"] == pytest.approx(part.metrics["field_time_s"], abs=1e-3)
        assert entry["route_length_m"] == pytest.approx(part.metrics["route_length_m"], abs=1e-3)
        assert set(entry["weeds"]) == {w.id for w in part.weeds} - part.unreachable_ids()
        end = part.path.poses[-1]
        assert math.hypot(end[0] - plan.start.x, end[1] - plan.start.y) < 1e-6
        assert entry["end"]["yaw"] == pytest.approx(end[2])
        start = type(start)(x=entry["end"]["x"], y=entry["end"]["y"], yaw=entry["end"]["yaw"])
        seen.extend(entry["weeds"])
    assert len(seen) == len(set(seen)) and set(seen) == reachable
    assert index["totals"]["weeds"] == len(reachable)
    assert index["unsplit"]["field_time_s"] == pytest.approx(plan.metrics["field_time_s"], 1e-3)
    ratio = index["totals"]["field_time_s"] / index["unsplit"]["field_time_s"]
    assert index["overhead"]["field_time_ratio"] == pytest.approx(ratio, abs=1e-4)


@pytest.mark.parametrize(
    ("extra", "text"),
    [
        (["--max-run-min", "5"], "--out-dir"),
        (["--depot", "1,2", "-o", "x.json"], "needs --max-run-min"),
        (["--out-dir", "d"], "needs --max-run-min"),
        (["--max-run-min", "5", "--out-dir", "d", "--depot", "1;2"], "X,Y"),
        (["--max-run-min", "-1", "--out-dir", "d"], "positive"),
        (["--max-run-min", "nan", "--out-dir", "d"], "positive"),
        (["--max-run-min", "5", "--out-dir", "d", "--plot", "p.png"], "--plot"),
        (["--max-run-min", "5", "--out-dir", "d", "--depot", "500,0"], "outside the field"),
        (["--max-run-min", "0.2", "--out-dir", "d"], "round trip"),  # before planning
        (["--max-run-min", "5", "--out-dir", "afile"], "not a folder"),
    ],
)
def test_bad_split_options_exit_2_and_write_nothing(tmp_path, monkeypatch, capsys, extra, text):
    monkeypatch.chdir(tmp_path)
    Path("afile").write_text("x")
    assert mission(["plan", *EXAMPLE_ARGS, *extra]) == 2
    err = capsys.readouterr().err
    assert text in err
    assert "planning" not in err  # refused before the planner ran
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_a_depot_in_a_keep_out_exits_2(tmp_path, capsys):
    obstacles = json.loads((EXAMPLE / "obstacles.geojson").read_text())
    plan = tmp_path / "plan.json"
    assert mission(["plan", *EXAMPLE_ARGS, "-o", str(plan), "-q"]) == 0
    ring = load_plan(plan).obstacles[0].enu
    x, y = np.mean(np.asarray(ring)[:-1], axis=0)
    assert obstacles["features"]
    code = mission(
        ["plan", *EXAMPLE_ARGS, "--max-run-min", "5", "--out-dir", str(tmp_path / "d")]
        + ["--depot", f"{x:.3f},{y:.3f}"]
    )
    assert code == 2
    assert "inside an obstacle" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_the_set_is_written_all_or_nothing(tmp_path, capsys):
    out = tmp_path / "parts"
    out.mkdir()
    (out / "parts.json").write_text("old index")
    (out / "part-2.json").mkdir()  # cannot be replaced by a file: the write must fail
    code = mission(["plan", *EXAMPLE_ARGS, "--max-run-min", "8", "--out-dir", str(out), "-q"])
    assert code == 2
    assert "part-2.json" in capsys.readouterr().err
    assert (out / "parts.json").read_text() == "old index"  # nothing replaced
    assert sorted(p.name for p in out.iterdir()) == ["part-2.json", "parts.json"]
