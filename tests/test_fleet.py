"""The fleet (issue 19): timing, the separation check, the strips, the split and the CLI."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from link.sim.fleet import PORT_STRIDE, TrackRecorder, robot_device
from mission.cli import main as mission
from mission.geo import EnuFrame, Origin
from planner.datasets import thesis_problem
from planner.fleet import FleetError, FleetSettings, Track, check_tracks, plan_fleet
from planner.fleet.plan import shed_work
from planner.fleet.separation import check_separation_value, closest_pair, footprint_radius
from planner.fleet.strips import Strips, clamp_seams, quantile_seams
from planner.fleet.timing import sample_times
from planner.metrics import covered_mask
from planner.params import PlanParams, RobotParams
from planner.path import path_through
from planner.pipeline import run_planner

# --- timing -------------------------------------------------------------------------------


def test_sample_times_follow_the_metrics_speed_model():
    robot = RobotParams()
    straight = path_through(np.array([[0.0, 0.0, 0.0], [8.0, 0.0, 0.0]]), 2.0)
    t = sample_times(straight, robot)
    assert t[0] == 0.0 and np.all(np.diff(t) >= 0)
    assert t[-1] == pytest.approx(8.0 / robot.v_straight_mps, rel=1e-9)
    # a half circle of radius R at v_curved, then its straight
    turn = path_through(np.array([[0.0, 0.0, 0.0], [0.0, 4.0, math.pi]]), 2.0)
    assert sample_times(turn, robot)[-1] == pytest.approx(
        math.pi * 2.0 / robot.v_curved_mps, rel=0.01
    )


def test_sample_times_end_at_the_plans_field_time():
    params = PlanParams()
    out = run_planner(thesis_problem(250, 2, params), params, "graph")
    t = sample_times(out.result.path, params.robot)
    assert t[-1] == pytest.approx(out.metrics.field_time_s, rel=0.01)


# --- the separation check -----------------------------------------------------------------


def _brute(a: Track, b: Track, t_end: float) -> float:
    ts = np.linspace(0.0, t_end, 200_001)
    return float(np.min(np.hypot(*(a.at(ts) - b.at(ts)).T)))


def test_closest_approach_is_exact_between_the_times():
    a = Track(np.array([0.0, 10.0]), np.array([[0.0, 0.0], [10.0, 0.0]]))
    b = Track(np.array([0.0, 10.0]), np.array([[5.0, -5.0], [5.0, 5.0]]))
    d, t, pa, pb = closest_pair(a, b)
    assert d == pytest.approx(0.0, abs=1e-12) and t == pytest.approx(5.0)
    assert pa == pytest.approx([5.0, 0.0]) and pb == pytest.approx([5.0, 0.0])
    # b one second late: they miss; the exact minimum is below every sampled one
    late = Track(np.array([1.0, 11.0]), b.xy)
    d, t, _, _ = closest_pair(a, late)
    assert d == pytest.approx(1.0 / math.sqrt(2.0), rel=1e-9)
    assert d <= _brute(a, late, 12.0) + 1e-9


def test_a_finished_robot_stays_parked_where_it_ended():
    a = Track(np.array([0.0, 1.0]), np.array([[0.0, 0.0], [1.0, 0.0]]))  # done at t = 1
    b = Track(np.array([0.0, 20.0]), np.array([[1.0, 20.0], [1.0, -20.0]]))  # passes at t = 10
    report = check_tracks([a, b], separation_m=3.0, footprint_radius_m=0.3)
    assert report.closest.distance_m == pytest.approx(0.0, abs=1e-9)
    assert report.closest.t_s == pytest.approx(10.0)
    assert not report.ok and report.as_dict()["closest"]["robots"] == [1, 2]


def test_tracks_that_stay_apart_pass_and_clearance_counts_the_footprints():
    a = Track(np.array([0.0, 5.0]), np.array([[0.0, 0.0], [0.0, 10.0]]))
    b = Track(np.array([0.0, 5.0]), np.array([[4.0, 10.0], [4.0, 0.0]]))
    r = check_tracks([a, b], separation_m=3.0, footprint_radius_m=0.5)
    assert r.ok and r.closest.distance_m == pytest.approx(4.0)
    assert r.footprint_clearance_m == pytest.approx(3.0)


def test_track_rejects_time_running_backwards():
    with pytest.raises(ValueError, match="decrease"):
        Track(np.array([0.0, 2.0, 1.0]), np.zeros((3, 2)))


def test_footprint_disk_and_separation_values():
    robot = RobotParams()
    assert footprint_radius(robot) == pytest.approx(math.hypot(0.15, 0.3))
    ahead = RobotParams(antenna_to_tool_m=0.5)
    assert footprint_radius(ahead) == pytest.approx(math.hypot(0.65, 0.3))
    assert check_separation_value(3.0, footprint_radius(robot)) == ""
    assert "touch" in check_separation_value(0.6, footprint_radius(robot))
    assert check_separation_value(-1.0, 0.3)


# --- strips -------------------------------------------------------------------------------


def test_strip_zones_and_regions():
    s = Strips(axis=0, lo=0.0, hi=90.0, seams=(30.0, 60.0), band_m=5.5, overhang_m=2.0)
    assert s.owner(np.array([0.0, 30.0, 30.01, 60.0, 89.0])).tolist() == [0, 0, 1, 1, 2]
    assert s.zone(0, np.array([10.0, 25.0])).tolist() == ["C", "E"]
    assert s.zone(1, np.array([31.0, 45.0, 59.0])).tolist() == ["W", "C", "E"]
    assert s.zone(2, np.array([61.0, 80.0])).tolist() == ["W", "C"]
    # the W phase of robot 2 may reach back past its seam by e, its C phase starts z inside
    assert s.region(1, "W") == (28.0, 54.5)
    assert s.region(1, "C") == (35.5, 54.5)
    assert s.region(1, "E") == (35.5, 62.0)
    # whatever the timing, robot 1's core keeps separation + margin from robot 2's W work
    sep_plus_margin = 3.5
    assert s.region(1, "W")[0] - s.region(0, "C")[1] >= sep_plus_margin - 1e-9
    assert s.region(1, "C")[0] - s.region(0, "E")[1] >= sep_plus_margin - 1e-9


def test_seams_at_equal_counts_and_clamped_to_room():
    u = np.arange(100.0)
    assert quantile_seams(u, np.ones(100), 4) == pytest.approx([24.5, 49.5, 74.5])
    free = [(-math.inf, math.inf)] * 2
    assert clamp_seams([1.0, 2.0], 0.0, 90.0, 15.0, free) == pytest.approx([15.0, 30.0])
    with pytest.raises(ValueError, match="strips need"):
        clamp_seams([30.0, 60.0], 0.0, 40.0, 15.0, free)


# --- the split ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fleet250():
    params = PlanParams()
    problem = thesis_problem(250, 3, params)
    return problem, params, plan_fleet(problem, params, 2, planner="graph")


def test_every_reachable_weed_is_one_robots(fleet250):
    problem, _, fleet = fleet250
    sets = [set(r.weeds.tolist()) for r in fleet.robots]
    assert not (sets[0] & sets[1])
    assert sets[0] | sets[1] == set(np.flatnonzero(problem.reachable_mask).tolist())
    for r in fleet.robots:  # each plan covers all of its weeds and is valid on the whole field
        assert r.outcome.validation.ok, r.outcome.validation.summary()
        assert covered_mask(r.outcome.result.path.xy, r.problem).all()
        assert r.problem.field.equals(problem.field)
    assert fleet.ok and not fleet.lost
    assert fleet.makespan_s == max(r.field_time_s for r in fleet.robots)


def test_the_fleet_check_is_recomputed_from_the_plans_alone(fleet250):
    _, params, fleet = fleet250
    tracks = [
        Track(sample_times(r.outcome.result.path, params.robot), r.outcome.result.path.xy)
        for r in fleet.robots
    ]
    again = check_tracks(tracks, 3.0, 0.3)
    assert again.closest.distance_m == pytest.approx(fleet.separation.closest.distance_m)
    assert again.ok
    # and the seam rule held: the east robot left its W zone before the west came
    for s in fleet.seams:
        assert s["ok"] and s["west_robot_arrives_s"] >= 1.25 * s["east_robot_leaves_s"]


def test_makespan_beats_one_robot(fleet250):
    problem, params, fleet = fleet250
    single = run_planner(problem, params, "graph").metrics.field_time_s
    assert fleet.makespan_s < 0.75 * single


def test_the_slowest_robot_sheds_weeds_to_its_faster_neighbour_first():
    strips = Strips(axis=0, lo=0.0, hi=90.0, seams=(30.0, 60.0), band_m=5.5, overhang_m=2.0)
    u = np.arange(0.5, 90.0, 1.0)  # one weed a metre: 30 per strip
    robots = [SimpleNamespace(strip=j, field_time_s=t) for j, t in enumerate((100.0, 200.0, 150.0))]
    proposals = shed_work(SimpleNamespace(strips=strips, robots=robots), u)
    # the west neighbour is the faster: the 10 weeds that even the pair at their times per
    # weed (100 s / (200/30 + 100/30) s) move west, the east seam stays
    assert proposals[0] == pytest.approx([40.0, 60.0])
    for seams in proposals:  # each proposal moves one seam, and only weeds out of strip 2
        moved = [j for j in range(2) if seams[j] != strips.seams[j]]
        assert len(moved) == 1
        assert np.sum(strips.owner(u) == 1) > np.sum(
            Strips(0, 0.0, 90.0, tuple(seams), 5.5, 2.0).owner(u) == 1
        )
    east = [p for p in proposals if p[1] != 60.0]
    assert east and east[0][1] == pytest.approx(60.0 - round(50.0 / (200 / 30 + 150 / 30)))
    assert proposals.index(east[0]) > 0  # after every west proposal


def test_refinement_keeps_a_fleet_only_when_faster():
    params = PlanParams()
    problem = thesis_problem(250, 4, params)
    once = FleetSettings(rebalance_rounds=1, refine_rounds=0)
    plain = plan_fleet(problem, params, 3, planner="graph", settings=once)
    fleet = plan_fleet(problem, params, 3, planner="graph", settings=replace(once, refine_rounds=3))
    assert fleet.ok and fleet.makespan_s <= plain.makespan_s
    assert len(fleet.rounds) > len(plain.rounds)
    # after the replanning of changed strips only, each robot's plan is still its own
    # strip's: exactly the reachable weeds the final seams give it, each covered once
    owner = fleet.strips.owner(fleet.strips.u_of(problem.weeds.xy))
    reach = problem.reachable_mask
    seen = np.zeros(len(problem.weeds), dtype=int)
    for r in fleet.robots:
        assert sorted(r.weeds.tolist()) == np.flatnonzero(reach & (owner == r.strip)).tolist()
        assert covered_mask(r.outcome.result.path.xy, r.problem).all()
        seen[r.weeds] += 1
    assert (seen[reach] == 1).all() and (seen[~reach] == 0).all()
    tracks = [r.track() for r in fleet.robots]
    assert check_tracks(tracks, 3.0, footprint_radius(params.robot)).ok


def test_split_errors():
    params = PlanParams()
    problem = thesis_problem(250, 1, params)
    with pytest.raises(FleetError, match="at least 1"):
        plan_fleet(problem, params, 0)
    with pytest.raises(FleetError, match="strips need"):
        plan_fleet(problem, params, 9, planner="graph")
    with pytest.raises(FleetError, match="touch"):
        plan_fleet(problem, params, 2, settings=FleetSettings(separation_m=0.5))
    with pytest.raises(FleetError, match="starts given"):
        plan_fleet(problem, params, 2, starts=[problem.start])


# --- the simulator's port scheme ------------------------------------------------------------


def test_robot_ports_and_track_recorder(tmp_path):
    assert robot_device("udpin:127.0.0.1:14550", 1) == "udpin:127.0.0.1:14550"
    assert robot_device("udpin:127.0.0.1:14550", 3) == f"udpin:127.0.0.1:{14550 + 2 * PORT_STRIDE}"
    assert robot_device("slcan-server:127.0.0.1:0", 2) == "slcan-server:127.0.0.1:0"
    assert robot_device("virtual:tool", 2) == "virtual:tool-2"
    with pytest.raises(ValueError):
        robot_device("udpin:127.0.0.1:65530", 2)

    class _Rover:
        def __init__(self):
            self.t = 0.0
            self.clock = self

        def now(self):
            return self.t

        def true_pose(self):
            return (self.t, 2.0 * self.t, 0.0)

    rover, rec = _Rover(), TrackRecorder(every_s=0.1)
    for i in range(26):
        rover.t = 0.02 * i
        rec(rover)
    rec.write(str(tmp_path / "track.json"))
    d = json.loads((tmp_path / "track.json").read_text())
    assert d["t"][0] == 0.0 and d["t"][-1] == pytest.approx(0.5)
    assert d["xy"][-1] == pytest.approx([0.5, 1.0])


# --- the command line -----------------------------------------------------------------------


def _survey(tmp_path):
    frame = EnuFrame(Origin(45.8, 15.96, 0.0))
    xs = np.arange(2.0, 35.0, 4.0)
    pts = [(x, y) for y in (0.0, 3.0) for x in xs]
    lines = ["id,lat,lon,sigma"]
    for i, (x, y) in enumerate(pts):
        lat, lon, _ = frame.to_geodetic(x, y)
        lines.append(f"F{i},{lat:.9f},{lon:.9f},0.02")
    path = tmp_path / "survey.csv"
    path.write_text("\n".join(lines) + "\n")
    return path, len(pts)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--robots", "2"], "needs --out-dir"),
        (["--robots", "0", "--out-dir", "D"], "at least 1"),
        (["--starts", "0,0,90", "--out-dir", "D"], "needs --robots"),
        (["--robots", "2", "--max-run-min", "10", "--out-dir", "D"], "not supported"),
        (["--robots", "2", "--out-dir", "D", "--starts", "1,2,90"], "1 poses for 2 robots"),
        (["--robots", "2", "--out-dir", "D", "--starts", "1,2,x;3,4,90"], "pose 1"),
        (["--robots", "2", "--out-dir", "D", "--starts", "1,2;3,4,90"], "pose 1"),
        (["--robots", "2", "--out-dir", "D", "--starts", "1,2,90;3,nan,90"], "finite"),
        (["--robots", "2", "--out-dir", "D", "--separation", "0.5"], "touch"),
        (["--robots", "2", "--out-dir", "D", "--plot", "p.png"], "one plan"),
        (["--robots", "2", "--out-dir", "D", "--starts", "1,2,90;500,0,90"], "outside the field"),
    ],
)
def test_fleet_plan_usage_errors_exit_2(tmp_path, capsys, extra, message):
    survey, _ = _survey(tmp_path)
    argv = ["plan", str(survey), "--planner", "graph"]
    argv += [str(tmp_path / a) if a == "D" else a for a in extra]
    assert mission(argv) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "D").exists()


def test_fleet_plan_writes_valid_plans_and_the_record(tmp_path, capsys):
    survey, n = _survey(tmp_path)
    out = tmp_path / "fleet"
    argv = ["plan", str(survey), "--planner", "graph", "--robots", "2", "--out-dir", str(out)]
    assert mission(argv) == 0
    record = json.loads((out / "fleet.json").read_text())
    assert record["format"] == "weed-mission-fleet" and record["robots"] == 2
    ids = [set(r["weeds"]) for r in record["plan"]]
    assert not (ids[0] & ids[1]) and len(ids[0] | ids[1]) == n
    assert record["makespan_s"] == max(record["field_time_s"])
    assert record["separation"]["ok"] and record["ok"]
    assert record["separation"]["closest"]["distance_m"] >= 3.0
    for k in (1, 2):
        plan = json.loads((out / f"robot-{k}.json").read_text())
        assert {w["id"] for w in plan["weeds"]} == ids[k - 1]
        assert plan["validation"]["ok"]
        assert mission(["validate", "--plan", str(out / f"robot-{k}.json")]) == 0
    # the sim refuses a fleet of another size, before starting anything
    assert mission(["sim", "--robots", "3", "--fleet", str(out)]) == 2
    assert "2 robots" in capsys.readouterr().err
    assert mission(["sim", "--fleet", str(out)]) == 2


def test_given_starts_keep_their_robot_numbers(tmp_path):
    survey, _ = _survey(tmp_path)
    out = tmp_path / "fleet"
    # robot 1 starts in the east, robot 2 in the west: robot 1 gets the east strip
    argv = ["plan", str(survey), "--planner", "graph", "--robots", "2", "--out-dir", str(out)]
    argv += ["--starts", "30,-1,90;4,-1,90", "-q"]
    assert mission(argv) == 0
    record = json.loads((out / "fleet.json").read_text())
    first, second = record["plan"]
    assert (first["start"]["x"], first["strip"]) == (30.0, 2)
    assert (second["start"]["x"], second["strip"]) == (4.0, 1)
    plan1 = json.loads((out / "robot-1.json").read_text())
    assert plan1["start"]["x"] == 30.0 and set(first["weeds"]) == {w["id"] for w in plan1["weeds"]}
