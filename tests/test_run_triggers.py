"""Trigger geometry: each weed fired once, inside the footprint for its whole extraction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mission.run.triggers import ToolReach, TriggerScheduler, offsets

REACH = ToolReach(width_m=0.6, length_m=0.3, extraction_time_s=0.2, margin_m=0.02)


def test_offsets_are_along_and_left():
    along, lateral = offsets((1.0, 1.0, math.pi / 2), np.array([[1.0, 2.0], [0.0, 1.0]]))
    assert along == pytest.approx([1.0, 0.0])
    assert lateral == pytest.approx([0.0, 1.0])


def _straight(speed: float, y0: float = 0.0):
    return lambda t: (speed * t, y0, 0.0)


def _sweep(
    sched: TriggerScheduler,
    pose_at,
    t_end: float,
    *,
    dt: float = 0.005,
    latency: float = 0.0,
    lead: float = 0.0,
):
    """Step the scheduler, honouring the tool's one-at-a-time rule; return (t, Fire) list."""
    fired, busy_until, t = [], -1.0, 0.0
    while t < t_end:
        if t >= busy_until:
            f = sched.choose(pose_at, t + latency, lead_m=lead, step_s=dt)
            if f is not None:
                sched.mark_fired(f.index)
                fired.append((t + latency, f))
                busy_until = t + latency + REACH.extraction_time_s
        t += dt
    return fired


def _inside_throughout(pose_at, t0: float, weed: np.ndarray) -> bool:
    for t in np.linspace(t0, t0 + REACH.extraction_time_s, 21):
        a, lat = offsets(pose_at(t), weed[None, :])
        if abs(a[0]) > REACH.length_m / 2 or abs(lat[0]) > REACH.width_m / 2:
            return False
    return True


@pytest.mark.parametrize("speed", [0.4, 0.8])
def test_a_single_weed_is_fired_once_and_centred(speed):
    weeds = np.array([[2.0, 0.1], [2.0, 0.5]])  # the second passes beside the tool
    sched = TriggerScheduler(weeds, REACH)
    pose_at = _straight(speed)
    fired = _sweep(sched, pose_at, 10.0)
    assert [f.index for _, f in fired] == [0]
    t0, f = fired[0]
    assert _inside_throughout(pose_at, t0, weeds[0])
    # centred: the weed is under the tool centre mid-extraction, within a step's travel
    mid_along = offsets(pose_at(t0 + 0.1), weeds[:1])[0][0]
    assert abs(mid_along) <= speed * 0.005 + 1e-9
    assert f.lateral_m == pytest.approx(0.1)


def test_lead_fires_earlier_but_still_inside():
    weeds = np.array([[2.0, 0.0]])
    pose_at = _straight(0.8)
    ((t_lead, f),) = _sweep(TriggerScheduler(weeds, REACH), pose_at, 5.0, lead=0.04)
    ((t_centre, _),) = _sweep(TriggerScheduler(weeds, REACH), pose_at, 5.0)
    assert t_lead == pytest.approx(t_centre - 0.05, abs=0.006)
    assert _inside_throughout(pose_at, t_lead, weeds[0]) and f.reason == "centred"


def test_close_weeds_are_fired_early_so_both_fit():
    # 8 cm apart at 0.8 m/s: both fit only if the first is fired before its centre
    weeds = np.array([[2.0, 0.0], [2.08, 0.05]])
    pose_at = _straight(0.8)
    fired = _sweep(TriggerScheduler(weeds, REACH), pose_at, 10.0)
    assert sorted(f.index for _, f in fired) == [0, 1]
    assert all(_inside_throughout(pose_at, t0, weeds[f.index]) for t0, f in fired)
    assert fired[0][1].reason == "queued"


def test_latency_is_compensated():
    weeds = np.array([[2.0, 0.0]])
    pose_at = _straight(0.8)
    fired = _sweep(TriggerScheduler(weeds, REACH), pose_at, 5.0, latency=0.05)
    t_act, _ = fired[0]
    assert _inside_throughout(pose_at, t_act, weeds[0])


def test_on_an_arc_the_weed_under_the_curve_is_fired():
    R, v = 2.0, 0.4

    def pose_at(t):
        th = v * t / R
        return (R * math.sin(th), R * (1 - math.cos(th)), th)

    th = 0.8
    weeds = np.array([[R * math.sin(th), R * (1 - math.cos(th))]])
    fired = _sweep(TriggerScheduler(weeds, REACH), pose_at, 10.0)
    assert len(fired) == 1 and _inside_throughout(pose_at, fired[0][0], weeds[0])


def test_no_weeds_and_stopped_vehicle():
    assert TriggerScheduler(np.zeros((0, 2)), REACH).choose(_straight(0.8), 0.0) is None
    sched = TriggerScheduler(np.array([[0.05, 0.0]]), REACH)
    f = sched.choose(lambda t: (0.0, 0.0, 0.0), 0.0)
    assert f is not None and f.reason == "stopped"


# -- triggers ahead, for a tool that times the extraction from the along-track distance ------


def test_ahead_fires_weeds_within_the_look_ahead_with_their_distance_to_go():
    weeds = np.array([[0.40, 0.10], [0.60, -0.20], [1.50, 0.0], [0.40, 0.45], [-0.30, 0.0]])
    sched = TriggerScheduler(weeds, REACH)
    fires = sched.ahead(_straight(0.8), 0.0, 0.8, ahead_m=0.5)
    # in: 0.40 and 0.60 ahead (front edge 0.15 + 0.5); out: too far, beside, behind
    assert [f.index for f in fires] == [0, 1]
    assert fires[0].along_m == pytest.approx(0.40, abs=1e-6)
    assert fires[0].lateral_m == pytest.approx(0.10, abs=1e-6)
    assert fires[1].lateral_m == pytest.approx(-0.20, abs=1e-6)


def test_ahead_on_a_curve_gives_the_arc_to_go_and_the_lateral_offset_then():
    """On a left turn of radius 2 m a weed on the circle, 60 cm of arc ahead, is at 0 lateral
    when the tool gets there although it is to the left now."""
    r, v = 2.0, 0.4

    def on_circle(t: float):
        th = v * t / r
        return (r * math.sin(th), r * (1 - math.cos(th)), th)

    th = 0.6 / r
    weed = np.array([[r * math.sin(th), r * (1 - math.cos(th))]])
    sched = TriggerScheduler(weed, REACH)
    (f,) = sched.ahead(on_circle, 0.0, v, ahead_m=0.6)
    assert f.along_m == pytest.approx(0.6, abs=2e-3)
    assert f.lateral_m == pytest.approx(0.0, abs=2e-3)
    _, lat_now = offsets(on_circle(0.0), weed)
    assert lat_now[0] > 0.08  # where a straight-line guess would have put it


def test_ahead_does_not_fire_a_weed_twice():
    sched = TriggerScheduler(np.array([[0.3, 0.0]]), REACH)
    (f,) = sched.ahead(_straight(0.8), 0.0, 0.8, ahead_m=0.5)
    sched.mark_fired(f.index)
    assert sched.ahead(_straight(0.8), 0.01, 0.8, ahead_m=0.5) == []


def test_ahead_skips_a_weed_already_too_far_past_the_centre_to_extract():
    # footprint 0.3 m long, margin 0.02, 0.2 s extraction at 0.6 m/s: an extraction started
    # now must end with the weed at >= -0.13 m, so a weed now at -0.10 m (just entered the
    # reach from the side) cannot be extracted and keeps its one trigger for a later pass
    sched = TriggerScheduler(np.array([[-0.10, 0.25], [0.05, 0.25]]), REACH)
    fires = sched.ahead(_straight(0.6), 0.0, 0.6, ahead_m=0.5)
    assert [f.index for f in fires] == [1]
    late = -REACH.length_m / 2 + REACH.margin_m + 0.6 * REACH.extraction_time_s
    assert fires[0].along_m >= late
    stopped = sched.ahead(_straight(0.0), 0.0, 0.0, ahead_m=0.5)  # at rest: no travel
    assert [f.index for f in stopped] == [0, 1]
