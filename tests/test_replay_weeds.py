"""Weed outcomes from scripted runs: every way a weed can be missed, with the right reason."""

from __future__ import annotations

import numpy as np
import pytest
from _plans import plan_document
from _synthetic import arc_chain, synthetic_plan, write_synthetic_run

from planner.params import PlanParams, RobotParams
from replay.analysis import analyze
from replay.logformat import TOPIC_TOOL_STATUS, TOPIC_TRIGGER, Table, read_run_log
from replay.weeds import weed_outcomes

WEEDS = np.array(
    [
        [5, 0.05],  # w0 extracted
        [10, 0.0],  # w1 tool fault
        [15, -0.05],  # w2 no answer, companion gives up: no_ack
        [20, 0.0],  # w3 trigger, no answer at all (log ends that way): no_ack
        [25, 0.0],  # w4 rejected
        [30, 0.1],  # w5 never triggered though passed: not_triggered
        [35, 0.5],  # w6 triggered 0.5 m off the track: the tool misses, out_of_reach
        [40, 0.0],  # w7 tool says missed although the logged pose had it in reach
        [45, 0.0],  # w8 unreachable in the plan (sigma), yet extracted
        [55, 0.0],  # w9 beyond the point where the run stopped: never_reached
        [57, 0.2],  # w10 likewise
    ]
)
SIGMA = np.array([0.0] * 8 + [0.2] + [0.0] * 2)
SCRIPT = {
    "w1": "fault",
    "w2": "no_ack",
    "w3": "silent",
    "w4": "rejected",
    "w5": "skip",
    "w7": "missed",
}


@pytest.fixture(scope="module")
def scripted(tmp_path_factory):
    poses = arc_chain([("S", 60.0)])
    # w8 is unreachable by its sigma (a point-weed plan: area targets off, tests/test_areas.py)
    params = PlanParams(robot=RobotParams(area_confidence=0.0))
    plan = synthetic_plan(poses, WEEDS, sigma=SIGMA, params=params)
    path = tmp_path_factory.mktemp("weeds") / "run.mcap"
    write_synthetic_run(path, plan, outcomes=SCRIPT, extracted_unplanned=(8,), stop_at_s=50.0 / 0.8)
    return analyze(read_run_log(path))


def test_every_weed_gets_its_reason(scripted):
    w = scripted.weeds
    reasons = dict(zip(w.ids, w.reason, strict=True))
    assert reasons == {
        "w0": "",
        "w1": "tool_fault",
        "w2": "no_ack",
        "w3": "no_ack",
        "w4": "rejected",
        "w5": "not_triggered",
        "w6": "out_of_reach",
        "w7": "tool_missed",
        "w8": "",
        "w9": "never_reached",
        "w10": "never_reached",
    }
    assert w.extracted_not_planned == ("w8",)


def test_counts_and_removal_rate(scripted):
    s = scripted.summary
    assert s["weeds_planned"] == 10 and s["weeds_unplanned"] == 1
    assert s["weeds_extracted"] == 1
    assert s["removal_rate"] == pytest.approx(0.1)
    assert s["weeds_triggered"] == 7  # w0-w4, w6, w7
    assert s["weeds_acknowledged"] == 5  # w0, w1, w4, w6, w7 answered
    assert s["weeds_in_reach_at_trigger"] == 6  # all triggered but w6
    assert s["weeds_missed"] == 9
    assert s["missed_by_reason"] == {
        "never_reached": 2,
        "not_triggered": 1,
        "no_ack": 2,
        "tool_fault": 1,
        "rejected": 1,
        "out_of_reach": 1,
        "tool_missed": 1,
    }
    assert s["extracted_not_planned"] == 1 and s["extracted_not_planned_ids"] == ["w8"]
    assert {m["id"] for m in s["missed"]} == {f"w{i}" for i in (1, 2, 3, 4, 5, 6, 7, 9, 10)}


def test_coverage_curves_end_at_the_driven_coverage(scripted):
    s = scripted.summary
    # the run stopped at x = 50: w9, w10 not covered; w6 is 0.5 m off (r = 0.25 m)
    assert s["coverage_driven"] == pytest.approx(7 / 10)
    assert scripted.covered_frac[-1] == pytest.approx(7 / 10)
    assert scripted.removed_frac[-1] == pytest.approx(1 / 10)
    assert np.all(np.diff(scripted.covered_frac) >= 0)


def _table(topic: str, **cols) -> Table:
    n = len(next(iter(cols.values())))
    cols.setdefault("t", np.arange(n, dtype=float))
    return Table(
        topic,
        {
            k: np.asarray(v, dtype=object if isinstance(v[0], str) else None)
            for k, v in cols.items()
        },
    )


def test_ids_that_disagree_with_the_plan_are_reported_and_strangers_not_planned():
    plan = {
        "weeds": [
            {"id": "a", "x": 0.0, "y": 0.0, "radius": 0.2},
            {"id": "b", "x": 5.0, "y": 0.0, "radius": 0.2},
        ],
        "unreachable": [],
    }
    nan = float("nan")
    trig = _table(
        TOPIC_TRIGGER,
        weed_index=[0, 1],
        weed_id=["a", "zzz"],
        can_seq=[0, 1],
        attempt=[1, 1],
        lateral_mm=[0.0, 0.0],
        along_mm=[0.0, 0.0],
        x=[0.0, nan],
        y=[0.0, nan],
        yaw=[0.0, nan],
    )
    status = _table(
        TOPIC_TOOL_STATUS,
        weed_index=[0, 1, 99],
        weed_id=["a", "b", "ghost"],
        can_seq=[0, 1, 2],
        state=["ready"] * 3,
        result=["extracted", "extracted", "extracted"],
        fault=["none"] * 3,
    )
    xy = np.column_stack([np.linspace(-1, 6, 50), np.zeros(50)])
    out = weed_outcomes(plan_document(plan), trig, status, np.arange(50.0), xy, RobotParams())
    assert out.extracted.tolist() == [True, True]
    assert out.in_reach.tolist() == [True, True]  # b: no logged pose, its offsets decide
    assert out.extracted_not_planned == ("#99 (ghost)",)
    assert len(out.warnings) == 1 and "'zzz'" in out.warnings[0]
    assert out.removal_rate == 1.0


def test_no_triggers_at_all():
    plan = {"weeds": [{"id": "a", "x": 0.0, "y": 0.0, "radius": 0.2}], "unreachable": []}
    from replay.logformat import JSON_TOPICS, _empty

    trig = _empty(JSON_TOPICS[TOPIC_TRIGGER])
    status = _empty(JSON_TOPICS[TOPIC_TOOL_STATUS])
    xy = np.column_stack([np.linspace(-1, 1, 20), np.full(20, 2.0)])
    out = weed_outcomes(plan_document(plan), trig, status, np.arange(20.0), xy, RobotParams())
    assert out.reason == ("never_reached",) and out.removal_rate == 0.0


def test_the_last_final_answer_decides_and_a_later_extraction_wins():
    plan = {
        "weeds": [{"id": i, "x": 2.0 * k, "y": 0.0, "radius": 0.2} for k, i in enumerate("abc")],
        "unreachable": [],
    }
    trig = _table(
        TOPIC_TRIGGER,
        weed_index=[0, 1, 2, 0],
        weed_id=["a", "b", "c", "a"],
        can_seq=[0, 1, 2, 3],
        attempt=[1, 1, 1, 1],
        lateral_mm=[0.0] * 4,
        along_mm=[0.0] * 4,
        x=[0.0, 2.0, 4.0, 0.0],
        y=[0.0] * 4,
        yaw=[0.0] * 4,
        t=[1.0, 2.0, 3.0, 9.0],
    )
    # rows out of time order on purpose: b's fault (t=5) comes after its rejection (t=4)
    status = _table(
        TOPIC_TOOL_STATUS,
        weed_index=[1, 0, 1, 0, 2],
        weed_id=list("babac"),
        can_seq=[1, 0, 1, 3, 2],
        state=["fault", "ready", "busy", "ready", "ready"],
        result=["fault", "missed", "rejected", "extracted", "missed"],
        fault=["actuator_stall", "none", "none", "none", "none"],
        t=[5.0, 1.5, 4.0, 9.5, 3.5],
    )
    xy = np.column_stack([np.linspace(-1, 5, 60), np.zeros(60)])
    out = weed_outcomes(plan_document(plan), trig, status, np.arange(60.0), xy, RobotParams())
    assert out.reason == ("", "tool_fault", "tool_missed")
    assert out.t_trigger.tolist() == [1.0, 2.0, 3.0]  # the first trigger of each weed
    assert out.t_extracted[0] == 9.5


def test_a_retry_after_a_rejection_is_the_trigger_that_counts():
    """The tool rejected weed a's first trigger (sent too early, out of reach) and acted on the
    retry (in reach, re-sent once): a miss then is the tool's, not out of reach. Weed b was
    re-sent from an out-of-reach pose, but the tool acted on its first transmission."""
    plan = {
        "weeds": [
            {"id": "a", "x": 2.0, "y": 0.0, "radius": 0.2},
            {"id": "b", "x": 6.0, "y": 0.0, "radius": 0.2},
        ],
        "unreachable": [],
    }
    trig = _table(
        TOPIC_TRIGGER,
        weed_index=[0, 0, 0, 1, 1],
        weed_id=["a", "a", "a", "b", "b"],
        can_seq=[0, 1, 1, 2, 2],
        attempt=[1, 1, 2, 1, 2],
        lateral_mm=[0.0] * 5,
        along_mm=[0.0] * 5,
        x=[1.0, 2.0, 3.0, 6.0, 7.0],
        y=[0.0] * 5,
        yaw=[0.0] * 5,
        t=[1.0, 2.0, 2.2, 6.0, 6.2],
    )
    status = _table(
        TOPIC_TOOL_STATUS,
        weed_index=[0, 0, 1],
        weed_id=["a", "a", "b"],
        can_seq=[0, 1, 2],
        state=["busy", "ready", "ready"],
        result=["rejected", "missed", "missed"],
        fault=["none"] * 3,
        t=[1.02, 2.6, 6.6],
    )
    xy = np.column_stack([np.linspace(0, 8, 80), np.zeros(80)])
    out = weed_outcomes(plan_document(plan), trig, status, np.arange(80.0), xy, RobotParams())
    assert out.in_reach.tolist() == [True, True]
    assert out.reason == ("tool_missed", "tool_missed")
    assert out.t_trigger.tolist() == [1.0, 6.0]


def test_a_trigger_sent_ahead_is_judged_where_the_tool_acted():
    """Triggers travel ahead of the weed with the distance still to go (docs/can-protocol.md):
    weed a was sent 1.5 m early and the track then ran over it, so its miss is the tool's;
    weed b's track passed 0.5 m to the side, out of reach however far it went. The poses the
    triggers were sent from have both weeds 1.5 m ahead, outside the footprint."""
    plan = {
        "weeds": [
            {"id": "a", "x": 2.0, "y": 0.0, "radius": 0.2},
            {"id": "b", "x": 2.0, "y": 10.5, "radius": 0.2},
        ],
        "unreachable": [],
    }
    trig = _table(
        TOPIC_TRIGGER,
        weed_index=[0, 1],
        weed_id=["a", "b"],
        can_seq=[0, 1],
        attempt=[1, 1],
        lateral_mm=[0.0, 500.0],
        along_mm=[1500.0, 1500.0],
        x=[0.5, 0.5],
        y=[0.0, 10.0],
        yaw=[0.0, 0.0],
        t=[5.0, 25.0],
    )
    status = _table(
        TOPIC_TOOL_STATUS,
        weed_index=[0, 1],
        weed_id=["a", "b"],
        can_seq=[0, 1],
        state=["ready"] * 2,
        result=["missed", "missed"],
        fault=["none"] * 2,
        t=[8.0, 28.0],
    )
    # one track: along y = 0 (t 0..10, x -0.5..4.5), then along y = 10 (t 20..30)
    t = np.concatenate([np.linspace(0, 10, 101), np.linspace(20, 30, 101)])
    x = np.concatenate([np.linspace(-0.5, 4.5, 101), np.linspace(-0.5, 4.5, 101)])
    y = np.concatenate([np.zeros(101), np.full(101, 10.0)])
    out = weed_outcomes(
        plan_document(plan), trig, status, t, np.column_stack([x, y]), RobotParams()
    )
    assert out.in_reach.tolist() == [True, False]
    assert out.reason == ("tool_missed", "out_of_reach")


def test_a_trigger_acting_at_a_cusp_keeps_the_heading_it_arrived_with():
    """A reverse spur: in to x = 3 facing east, back out with the yaw unchanged (a little to
    the side). The tool acts at the cusp; the track turns back on itself there, so its
    heading is the one it arrived with, not the direction between the two legs."""
    from replay.weeds import _acting_pose

    x_in = np.arange(0.0, 3.0001, 0.05)
    x_out = x_in[-2::-1][:20]
    xy = np.vstack([np.column_stack([x_in, 0 * x_in]), np.column_stack([x_out, 0 * x_out + 0.02])])
    t = np.arange(len(xy)) * 0.1
    k = int(np.searchsorted(x_in, 2.5))
    pose = np.array([[xy[k, 0], 0.0, 0.0]])  # trigger at 2.5 m facing east, 0.5 m to go
    acted = _acting_pose(pose, t[[k]], np.array([0.5]), t, xy)
    np.testing.assert_allclose(acted[0, :2], [3.0, 0.0], atol=1e-9)
    assert abs(acted[0, 2]) < 1e-9
    # backing out, the body still faces east: a trigger whose pose says so keeps it
    j = len(x_in) + 5
    acted = _acting_pose(np.array([[xy[j, 0], 0.02, 0.0]]), t[[j]], np.array([0.1]), t, xy)
    assert abs(acted[0, 2]) < 1e-6


def test_a_refresh_is_the_transmission_the_tool_acted_on():
    """Weed a: the first estimate of the distance to go was 0.3 m too long, the refresh
    (same Seq, other along_mm) put it right, so a miss is the tool's. Weed b: a plain re-send
    (the same frame again, from further on) changes nothing: judged from the first send."""
    plan = {
        "weeds": [
            {"id": "a", "x": 2.0, "y": 0.0, "radius": 0.2},
            {"id": "b", "x": 6.0, "y": 0.0, "radius": 0.2},
        ],
        "unreachable": [],
    }
    trig = _table(
        TOPIC_TRIGGER,
        weed_index=[0, 0, 1, 1],
        weed_id=["a", "a", "b", "b"],
        can_seq=[0, 0, 1, 1],
        attempt=[1, 2, 1, 2],
        lateral_mm=[0.0] * 4,
        along_mm=[1800.0, 300.0, 1000.0, 1000.0],
        x=[0.5, 1.7, 5.0, 5.5],
        y=[0.0] * 4,
        yaw=[0.0] * 4,
        t=[5.0, 17.0, 50.0, 55.0],
    )
    status = _table(
        TOPIC_TOOL_STATUS,
        weed_index=[0, 1],
        weed_id=["a", "b"],
        can_seq=[0, 1],
        state=["ready"] * 2,
        result=["missed", "missed"],
        fault=["none"] * 2,
        t=[25.0, 65.0],
    )
    t = np.linspace(0, 80, 801)
    xy = np.column_stack([t / 10.0, np.zeros_like(t)])  # 0.1 m/s along +x
    out = weed_outcomes(plan_document(plan), trig, status, t, xy, RobotParams())
    assert out.in_reach.tolist() == [True, True]
    assert out.reason == ("tool_missed", "tool_missed")
