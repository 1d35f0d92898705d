"""`mission plan` and the shared check (mission.certify): a plan it writes is one
validate/upload/run accept, at the acceptance radius stored in it; what it cannot make valid
it refuses, saying why."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from mission.certify import certify, fit_acceptance_radius, plan_acceptance_radius
from mission.cli import main as mission
from mission.geo import EnuFrame, Origin
from planner.legs import max_acceptance_radius

ORIGIN = Origin(45.8, 15.96, 0.0)


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    """Two rows of weeds: the path turns between them, so its arcs have corners."""
    tmp = tmp_path_factory.mktemp("certify_plan")
    frame = EnuFrame(ORIGIN)
    x = np.concatenate([2.0 + 2.5 * np.arange(6), 2.0 + 2.5 * np.arange(6)])
    y = np.concatenate([np.zeros(6), np.full(6, 6.0)])
    lat, lon, _ = frame.to_geodetic(x, y)
    rows = [f"W{i},{lat[i]:.10f},{lon[i]:.10f},0.02" for i in range(len(x))]
    path = tmp / "survey.csv"
    path.write_text("id,lat,lon,sigma\n" + "\n".join(rows) + "\n")
    return path


def _plan(survey, out, *extra):
    argv = ["plan", str(survey), "--origin", "45.8,15.96,0", "-o", str(out), "-q", *extra]
    return mission(argv)


def test_max_acceptance_radius_is_the_largest_the_corner_cut_check_passes():
    from shapely.geometry import box

    from planner.legs import validate_legs
    from planner.params import PlanParams
    from planner.problem import make_problem
    from planner.types import Pose

    base = PlanParams()
    params = dataclasses.replace(
        base, robot=dataclasses.replace(base.robot, tracking_margin_m=0.012)
    )
    th = np.radians(np.arange(0, 90, 12.0))
    xy = np.column_stack([2.0 * np.sin(th), 2.0 * (1 - np.cos(th))])
    rev = np.zeros(len(xy) - 1, dtype=bool)
    budget = params.robot.tracking_margin_m
    rho = max_acceptance_radius(xy, rev, budget, 0.007)
    assert 0.0 < rho < 0.25
    problem = make_problem(
        ["W"], np.array([[0.0, 0.0]]), np.zeros(1), box(-5, -5, 5, 5), Pose(0, 0, 0), params.robot
    )

    def cut_kinds(r):
        rep = validate_legs(xy, rev, problem, params, [], acceptance_radius_m=r, wire_slack_m=0.007)
        return {v.kind for v in rep.violations}

    assert "leg_corner_cut" not in cut_kinds(rho * 0.999)
    assert "leg_corner_cut" in cut_kinds(rho * 1.01)
    assert max_acceptance_radius(xy, rev, 0.005, 0.007) is None  # rounding alone exceeds it
    straight = np.column_stack([np.arange(5.0), np.zeros(5)])
    assert max_acceptance_radius(straight, np.zeros(4, dtype=bool), budget, 0.007) == np.inf


def test_small_tracking_margin_lowers_the_stored_acceptance_radius(survey, tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert _plan(survey, out, "--set", "robot.tracking_margin_m=0.02") == 0
    assert "acceptance radius lowered to" in capsys.readouterr().err
    plan = json.loads(out.read_text())
    radius = plan_acceptance_radius(plan)
    assert 0.0 < radius < 0.25
    assert certify(plan).ok
    # at the old fixed 0.25 m the same plan's corners are cut too deep: validate says so
    cert = certify(plan, acceptance_radius_m=0.25)
    assert "leg_corner_cut" in cert.counts()
    assert mission(["validate", "--plan", str(out)]) == 0
    assert mission(["validate", "--plan", str(out), "--acceptance-radius", "0.25"]) == 1


def test_default_margin_keeps_the_default_radius(survey, tmp_path):
    out = tmp_path / "plan.json"
    assert _plan(survey, out) == 0
    plan = json.loads(out.read_text())
    assert plan["autopilot"] == {"acceptance_radius_m": 0.25}
    assert fit_acceptance_radius(plan) >= 0.25


def test_plan_refuses_what_certify_rejects_and_says_why(survey, tmp_path, capsys):
    out = tmp_path / "plan.json"
    # margin 0: the wire's rounding alone exceeds it, no acceptance radius helps
    assert _plan(survey, out, "--set", "robot.tracking_margin_m=0") == 1
    err = capsys.readouterr().err
    assert not out.exists()
    assert "leg_corner_cut" in err and "no acceptance radius makes the mission" in err
    # an explicit radius too large for the margin is refused, naming the one that fits
    assert _plan(survey, out, "--acceptance-radius", "3") == 1
    err = capsys.readouterr().err
    assert not out.exists()
    assert "leg_corner_cut" in err and "--acceptance-radius 3 m cuts corners deeper" in err


def test_stored_acceptance_radius_is_checked_on_load(survey, tmp_path):
    out = tmp_path / "plan.json"
    assert _plan(survey, out) == 0
    plan = json.loads(out.read_text())
    plan["autopilot"]["acceptance_radius_m"] = -1
    out.write_text(json.dumps(plan))
    assert mission(["validate", "--plan", str(out)]) == 2


def test_segments_as_sent_are_certified_and_tampering_is_named(survey, tmp_path):
    from dataclasses import replace

    from link.mavlink.items import Cmd, Frame, MissionItem
    from mission.certify import check_segments, require_segments
    from mission.errors import MissionError
    from mission.run.segments import plan_segments

    out = tmp_path / "plan.json"
    assert _plan(survey, out) == 0
    plan = json.loads(out.read_text())
    segs = plan_segments(plan, 30, ardupilot=True)
    assert len(segs) >= 3
    assert check_segments(plan, segs, ardupilot=True) == []
    assert check_segments(plan, plan_segments(plan, 30, ardupilot=False), ardupilot=False) == []

    # a NAV item of the second segment moved by 1e-6 deg (11 cm north)
    items = list(segs[1].items)
    j = next(i for i, it in enumerate(items) if it.command == Cmd.NAV_WAYPOINT and i > 3)
    items[j] = replace(items[j], x=items[j].x + 10)
    moved = [segs[0], replace(segs[1], items=tuple(items)), *segs[2:]]
    bad = check_segments(plan, moved, ardupilot=True)
    assert len(bad) == 1 and "segment 2" in bad[0].detail and "not at those" in bad[0].detail

    # a DO_SET_REVERSE 1 slipped in: the segment drives a leg backwards the plan drives forwards
    rev = MissionItem(seq=0, command=Cmd.DO_SET_REVERSE, frame=Frame.MISSION, param1=1.0)
    items = list(segs[2].items)
    items = [*items[: j + 1], rev, *items[j + 1 :]]
    flipped = [*segs[:2], replace(segs[2], items=tuple(items)), *segs[3:]]
    bad = check_segments(plan, flipped, ardupilot=True)
    assert any("backwards; the plan says otherwise" in v.detail for v in bad)

    # a segment that does not start on the previous one's seam leaves waypoints undriven
    gap = [segs[0], replace(segs[1], first=segs[1].first + 1), *segs[2:]]
    assert any("seam" in v.detail for v in check_segments(plan, gap, ardupilot=True))

    with pytest.raises(MissionError, match="not the validated mission"):
        require_segments(plan, moved, ardupilot=True, force=False, event=None)
    logged = []
    require_segments(plan, moved, ardupilot=True, force=True, event=lambda *a: logged.append(a))
    assert logged and logged[0][0] == "warning"


@pytest.mark.parametrize("command", [["run", "--can", "virtual:x"], ["upload"]])
def test_run_and_upload_report_a_bad_acceptance_radius_before_reading_the_plan(
    command, tmp_path, capsys
):
    missing = tmp_path / "none.json"
    argv = [command[0], "udp:127.0.0.1:1", *command[1:], "--plan", str(missing)]
    assert mission([*argv, "--acceptance-radius", "-1"]) == 2
    assert "--acceptance-radius must be" in capsys.readouterr().err


def test_upload_rechecks_the_px4_items_it_sends(survey, tmp_path, monkeypatch):
    """`upload` judges ArduPilot's items before connecting; a PX4 gets other items (no home,
    other DO timing), judged again once the vehicle says what it is."""
    import contextlib
    from dataclasses import replace
    from types import SimpleNamespace

    import mission.commands.upload as upload
    from link.mavlink.items import Cmd

    out = tmp_path / "plan.json"
    assert _plan(survey, out) == 0
    sent: list = []

    @contextlib.contextmanager
    def px4_client(args):
        target = SimpleNamespace(is_ardupilot=False, armed=False, in_auto=False, name="PX4")
        yield SimpleNamespace(target=target)

    monkeypatch.setattr(upload, "open_client", px4_client)
    monkeypatch.setattr(upload, "_upload", lambda client, items, *a: sent.append(items))
    argv = ["upload", "udpout:127.0.0.1:9", "--plan", str(out)]
    assert mission(argv) == 0
    assert len(sent) == 1
    loaded = json.loads(out.read_text())
    assert sent[0] == upload.plan_mission_items(loaded, ardupilot=False)
    assert sent[0] != upload.plan_mission_items(loaded, ardupilot=True)

    real = upload.plan_mission_items

    def px4_moved(plan, *, ardupilot):
        items = real(plan, ardupilot=ardupilot)
        if not ardupilot:  # one PX4 NAV item 11 cm north of its waypoint
            j = next(i for i, it in enumerate(items) if it.command == Cmd.NAV_WAYPOINT and i > 2)
            items[j] = replace(items[j], x=items[j].x + 10)
        return items

    monkeypatch.setattr(upload, "plan_mission_items", px4_moved)
    sent.clear()
    assert mission(argv) == 1
    assert sent == []


def test_the_decoded_mission_gives_the_items_own_verdict(survey, tmp_path):
    """`mission plan` hands certify and fit_acceptance_radius the decoded items (``sent``)
    instead of the item list: the same radius and the same certificate, also on a plan whose
    items do not match its waypoints (a waypoint moved after planning)."""
    from mission.certify import decode_mission
    from mission.mission_items import plan_mission_items
    from planner.plandoc import PlanDocument

    out = tmp_path / "plan.json"
    assert _plan(survey, out, "--set", "robot.tracking_margin_m=0.02") == 0
    doc = json.loads(out.read_text())
    plan = PlanDocument.from_dict(doc)
    items = plan_mission_items(plan, ardupilot=True)
    assert [it.seq for it in items] == list(range(len(items)))  # numbered as made
    sent = decode_mission(items, ardupilot=True)
    assert fit_acceptance_radius(plan, sent=sent) == fit_acceptance_radius(plan, items=items)
    a, b = certify(plan, items=items), certify(plan, sent=sent)
    assert a.ok and b.ok and a.summary() == b.summary()
    doc["waypoints"][3]["lat"] += 2e-6  # about 0.2 m north: the file and the items disagree
    moved = PlanDocument.from_dict(doc)
    items = plan_mission_items(moved, ardupilot=True)
    a = certify(moved, items=items)
    b = certify(moved, sent=decode_mission(items, ardupilot=True))
    assert not a.ok and a.violations == b.violations
