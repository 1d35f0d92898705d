"""`mission run` on a plan with a reverse spur, against the simulated rover and tool.

An L-shaped obstacle with a weed in its inner corner, which no forward turn reaches: the
planner covers it with a reverse spur (drive in, stop, reverse out with the yaw unchanged).
The spur's tip lies past the weed, so the loop triggers it on the way in like any pass-by
and the tool (which times the extraction from its odometer, a distance travelled) acts
before the cusp, not while the rover backs away; nothing may be triggered from a track
extrapolated backwards. Ground truth is the simulator's STOPPED summary; the log must make
sense to `mission analyze`.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _plans import plan_dict, plan_document
from shapely.geometry import Polygon, box

from mission.geo import EnuFrame, Origin
from mission.planfile import write_plan
from mission.run.loop import CompanionLoop
from mission.simproc import running_sim, sim_argv
from planner.obstacles import mark_unreachable
from planner.params import PlanParams
from planner.pipeline import run_planner
from planner.problem import make_problem
from planner.types import Pose

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable

L_SHAPE = Polygon([(6, 6), (16, 6), (16, 10), (10, 10), (10, 18), (6, 18)])
CORNER_WEED = (11.6, 11.65)  # 0.2 / 0.25 m from the grown L's inner corner (11.4, 11.4)
OTHERS = [(18.5, 4.0), (4.0, 20.0), (14.0, 15.0), (19.0, 12.0), (3.0, 3.5)]


def _spur_plan(tmp: Path) -> Path:
    """Plan the field with the pipeline (default robot: a 0.3 m long tool) and write plan.json.

    The spur's tip lies ``obstacles.spur_overshoot_m`` past the corner weed, so the tool
    centre drives over the weed on the way in, as on any pass-by.
    """
    params = PlanParams()
    xy = np.array([CORNER_WEED, *OTHERS], dtype=float)
    ids = [f"W{i}" for i in range(len(xy))]
    field = box(0.0, 0.0, 22.0, 22.0)
    problem = make_problem(
        ids, xy, np.full(len(xy), 0.02), field, Pose(11.0, 2.0, 0.0), params.robot, L_SHAPE
    )
    problem = mark_unreachable(problem, params)
    outcome = run_planner(problem, params, "behavioral")
    assert outcome.validation.ok, outcome.validation.summary()
    spurs = outcome.result.trace["spurs"]
    assert spurs["weeds"] == [0] and spurs["at_cusp"] == []  # the corner weed needs the spur
    plan = plan_dict(
        outcome,
        problem,
        params,
        Origin(45.8, 15.96, 0.0),
        source="test_run_spur",
        obstacles=[L_SHAPE],
    )
    assert any(w.get("reverse") for w in plan["waypoints"])
    path = tmp / "plan.json"
    write_plan(path, plan)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("capacity", [None, 24], ids=["whole", "segments"])
def test_spur_weed_is_extracted_on_the_way_in_and_the_log_analyses(tmp_path, capacity):
    """Driven as one mission, and in segments of 24 items (six, seams around the spur)."""
    plan = _spur_plan(tmp_path)
    extra = [] if capacity is None else ["--capacity", str(capacity)]
    log = tmp_path / "run.mcap"
    argv = sim_argv(plan, 20.0, "--exit-when-done", "--duration", "3000")
    with running_sim(argv, cwd=ROOT) as sim:
        run = subprocess.Popen(
            [PY, "-m", "mission", "run", sim.addresses["mavlink"], "--plan", str(plan),
             "--can", sim.addresses["can"], "--log", str(log), "--timeout", "10", *extra],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            out, err = run.communicate(timeout=400)  # a safety net (lockstep: slow, not wrong)
        finally:
            if run.poll() is None:
                run.kill()
                out, err = run.communicate(timeout=10)
        try:
            sim.proc.wait(timeout=30)  # --exit-when-done: it stops by itself
        except subprocess.TimeoutExpired:
            pass  # running_sim stops it
    assert run.returncode == 0, err
    assert "mission complete" in out
    if capacity is not None:
        assert "segments 1," not in out
    truth = sim.stopped
    assert truth["reason"] == "mission complete"
    tool = truth["tool"]
    assert 0 in tool["extracted_weeds"], tool
    assert tool["extracted"] >= 5  # 6 planned; RTK noise may cost one
    # one trigger per weed (+ re-sends, + at most one refresh each)
    assert tool["triggers"] - tool["duplicates"] - tool["refreshed"] == 6, tool
    assert tool["refreshed"] <= 6, tool
    (spur,) = [a for a in tool["actuations"] if a["weed"] == 0]
    # the tool worked on the way in: the weed did not move away along the track while it
    # worked (backing out, the weed's along offset would grow by v * extraction time)
    assert spur["true_end_mm"][0] <= spur["true_start_mm"][0] + 10.0, spur

    analyze = subprocess.run(
        [PY, "-m", "mission", "analyze", str(log), "--json"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert analyze.returncode == 0, analyze.stderr
    result = json.loads(analyze.stdout)
    result = result[0] if isinstance(result, list) else result
    assert result["weeds_planned"] == 6
    assert result["weeds_extracted"] == tool["extracted"]
    assert result["cross_track_rmse_m"] < 0.1
    # the heading on the reverse legs is the body's, as the plan's yaw is: no 180° errors
    assert result["heading_max_deg"] < 30.0


# ---------------------------------------------------------------- the loop's pieces, no I/O


def _east_spur_plan():
    """East from x = 0 to S (x = 10), spur on to B (x = 12), back to S, on east to x = 20;
    weeds at x = 5 (on the way) and x = 12.1 (0.1 m beyond B: the spur's weed)."""
    legs = [(0.0, False), (10.0, False), (12.0, True), (10.0, False), (10.1, False), (20.0, False)]
    frame = EnuFrame(Origin(45.0, 7.0, 0.0))
    wps = []
    for i, (x, rev) in enumerate(legs):
        lat, lon, _ = frame.to_geodetic(x, 0.0)
        wps.append({"seq": i, "lat": float(lat), "lon": float(lon), "x": x, "y": 0.0,
                    "speed_mps": 0.4 if rev else 0.8, "curved": False, "reverse": rev})  # fmt: skip
    weeds = [{"id": "a", "x": 5.0, "y": 0.0}, {"id": "spur", "x": 12.1, "y": 0.0}]
    robot = {"robot": {"tool_width_m": 0.6, "tool_length_m": 0.3, "antenna_to_tool_m": 0.0}}
    origin = {"lat": 45.0, "lon": 7.0, "alt": 0.0}
    return plan_document({"origin": origin, "waypoints": wps, "weeds": weeds, "robot": robot})


class _Tool:
    """What the trigger policy reads of a ToolClient (mission.run.trigger_policy.ToolView)."""

    max_resends, ack_timeout_s, tool_state, pending = 2, 0.05, None, False

    def tool_alive(self) -> bool:
        return True


def _loop_at(x: float, v: float, target_wp: int) -> CompanionLoop:
    """A loop whose filter has the rover at (x, 0) facing east, moving at ``v`` (signed)."""
    loop = CompanionLoop(None, None, _east_spur_plan(), "unused.mcap")  # type: ignore[arg-type]
    loop.target_wp = target_wp
    est = loop.estimator
    for k in range(40):  # 4 s of fixes and headings at 10 Hz, ending at (x, 0)
        t = 0.1 * k
        est.update_heading(t, 0.0)
        est.update_fix(t, x + v * (t - 3.9), 0.0, 0.01, v)
    return loop


def test_the_forward_room_ends_at_the_cusp():
    loop = _loop_at(11.0, 0.4, target_wp=2)  # on the spur's way in, heading for B
    route, speed = loop.route, loop.estimator.speed
    assert route.forward_room(loop.target_wp, (11.0, 0.0)) == pytest.approx(1.0)
    assert not route.reversing(loop.target_wp, speed)
    loop.target_wp = 3  # backing out to S
    assert route.forward_room(loop.target_wp, (11.0, 0.0)) == float("inf")
    assert route.reversing(loop.target_wp, speed)
    loop.target_wp = 1  # before S: the cusp is S -> B further on
    assert route.forward_room(loop.target_wp, (8.0, 0.0)) == pytest.approx(4.0)


def test_ground_speed_is_signed_by_the_course_and_the_plan():
    loop = _loop_at(11.0, 0.4, target_wp=3)
    east, west = 9000, 27000  # course over ground, cdeg
    yaw = float(loop.estimator.state[2])  # the filter's heading (east)

    def sign(cog: int) -> float:
        return loop.route.speed_sign(cog, yaw, loop.target_wp)

    assert sign(east) == 1.0 and sign(west) == -1.0
    assert sign(65535) == -1.0  # no course (slow): the plan's leg is reversed
    loop.target_wp = 2
    assert sign(65535) == 1.0


def test_backing_out_the_filter_runs_backwards():
    loop = _loop_at(11.0, -0.4, target_wp=3)
    assert loop.estimator.speed == pytest.approx(-0.4, abs=0.02)
    x, _, yaw = loop.estimator.predict_pose(3.9 + 1.0)
    assert x == pytest.approx(10.6, abs=0.03) and yaw == pytest.approx(0.0, abs=1e-3)


def test_the_spur_weed_is_triggered_for_the_cusp_and_nothing_while_reversing():
    loop = _loop_at(11.85, 0.4, target_wp=2)  # 0.15 m before B, the weed 0.25 m ahead
    sends = loop.triggers.ahead(_Tool(), 3.9, 0.4, target_wp=loop.target_wp)
    ((weed, along, lateral),) = [(loop.weeds.ids[t.index], t.along_m, t.lateral_m) for t in sends]
    assert weed == "spur" and lateral == pytest.approx(0.0, abs=0.01)
    # the rover stops at B (0.15 m on): the tool's mark is short of it, not under the weed
    assert along == pytest.approx(0.15 - loop.cfg.cusp_slack_m, abs=0.02)

    # just backing out of the cusp, the weed not triggered yet (say the tool had rejected it):
    # it lies 0.15 m ahead of the body, but the rover moves away from it
    loop = _loop_at(11.95, -0.4, target_wp=3)
    assert loop.route.reversing(loop.target_wp, loop.estimator.speed)
    decision = loop.triggers.decide(_Tool(), 3.9, target_wp=loop.target_wp)
    assert decision.sends == ()
