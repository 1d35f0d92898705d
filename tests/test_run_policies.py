"""The loop's speed and trigger policies on their own: decisions as values, no link, no tool."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from _plans import plan_document

from link.can.protocol import FaultCode, Protocol, ToolState, Trigger
from link.can.tool_client import Outcome, TriggerOutcome
from link.mavlink import mavutil
from mission.run.estimator import ToolEstimator
from mission.run.route import Route
from mission.run.settings import LoopConfig
from mission.run.speed import SpeedCommand, SpeedPolicy, weed_ahead
from mission.run.trigger_policy import TriggerPolicy
from mission.run.triggers import ToolReach, TriggerScheduler
from mission.run.weeds import WeedBook

mavlink = mavutil.mavlink


# -- speed ---------------------------------------------------------------------------------


def _ack(command: int = mavlink.MAV_CMD_DO_CHANGE_SPEED):
    return mavlink.MAVLink_command_ack_message(command, 0, 0, 0, 255, 190)


def test_speed_slows_for_a_weed_resends_until_acked_and_comes_back():
    p = SpeedPolicy(0.6)
    yes, no = (lambda: True), (lambda: False)
    assert p.decide(1.0, plan_speed=0.8, speed=0.8, slow_here=yes) == SpeedCommand(0.6, True)
    assert p.decide(1.1, plan_speed=0.8, speed=0.8, slow_here=yes) is None  # not yet 0.3 s
    assert p.decide(1.3, plan_speed=0.8, speed=0.8, slow_here=yes) == SpeedCommand(0.6, True)
    p.observe(_ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM))  # another command's ack
    assert not p.acked
    p.observe(_ack())
    assert p.acked
    assert p.decide(1.7, plan_speed=0.8, speed=0.6, slow_here=yes) is None  # acked, obeyed
    # acked, but still faster than asked 0.3 s on: asked again
    assert p.decide(1.8, plan_speed=0.8, speed=0.7, slow_here=yes) == SpeedCommand(0.6, True)
    p.observe(_ack())
    assert p.decide(1.9, plan_speed=0.8, speed=0.6, slow_here=no) == SpeedCommand(0.8, False)


def test_speed_leaves_slow_legs_and_no_cap_alone():
    assert SpeedPolicy(None).decide(1.0, plan_speed=0.8, speed=0.8, slow_here=lambda: True) is None
    p = SpeedPolicy(0.6)
    called = []
    assert p.decide(1.0, plan_speed=0.5, speed=0.5, slow_here=lambda: called.append(1)) is None
    assert not called  # a leg slower than the cap never asks for the weeds
    assert SpeedPolicy(0.6).decide(1.0, plan_speed=0.0, speed=0.0, slow_here=lambda: False) is None


# -- a plan: east along y = 0 at 0.8 m/s, weeds ahead ---------------------------------------


def _plan(weeds):
    wps = [{"x": float(x), "y": 0.0, "speed_mps": 0.8} for x in range(21)]
    unreachable = [{"id": "W1", "reason": "test"}] if len(weeds) > 1 else []
    return plan_document(
        {
            "weeds": [{"id": f"W{i}", "x": x, "y": y} for i, (x, y) in enumerate(weeds)],
            "unreachable": unreachable,
            "waypoints": wps,
        }
    )


def _policy(weeds, cfg: LoopConfig | None = None, at_x: float = 5.0):
    plan = _plan(weeds)
    book, route = WeedBook(plan), Route(plan.waypoints)
    cfg = cfg or LoopConfig()
    sched = TriggerScheduler(book.xy, ToolReach(0.6, 0.3, cfg.extraction_time_s, cfg.margin_m))
    est = ToolEstimator(0.0)
    for k in range(10):  # driving east at 0.8 m/s, reaching at_x at t = 1
        t = 0.1 * (k + 1)
        est.update_fix(t, at_x - 0.8 * (1.0 - t), 0.0, 0.02, 0.8)
        est.update_heading(t, 0.0)
    proto = Protocol()
    policy = TriggerPolicy(
        cfg,
        sched,
        book,
        route,
        est,
        tool_width_m=0.6,
        tool_length_m=0.3,
        lateral_range=proto.signal_range(Trigger, "lateral_offset_m"),
        along_range=proto.signal_range(Trigger, "along_track_m"),
    )
    return policy, est


class Tool:
    def __init__(self, alive: bool = True, state: ToolState | None = None) -> None:
        self.max_resends, self.ack_timeout_s, self.tool_state = 2, 0.02, state
        self.pending, self.alive = False, alive

    def tool_alive(self) -> bool:
        return self.alive


def test_weed_ahead_sees_only_weeds_in_the_approach_not_answered():
    policy, est = _policy([(5.5, 0.05), (15.0, 0.0)])
    pose = est.predict_pose(1.0)
    done = policy.weeds.done

    def ahead() -> bool:
        return weed_ahead(
            pose,
            policy.scheduler,
            policy.weeds.xy,
            done,
            approach_m=0.8,
            tool_width_m=0.6,
            tool_length_m=0.3,
        )

    assert ahead()
    done[0] = True
    assert not ahead()


def test_triggers_ahead_once_each_within_the_dbc_ranges():
    policy, _ = _policy([(5.15, 0.1)])
    d = policy.decide(Tool(), 1.0, target_wp=6)
    assert d.ahead and d.speed_mps == pytest.approx(0.8, abs=0.02)
    (send,) = d.sends
    assert send.index == 0 and not send.refresh
    assert send.lateral_m == pytest.approx(0.1, abs=0.01)
    assert send.along_m == pytest.approx(0.15, abs=0.02)
    assert policy.scheduler.fired[0]
    assert policy.decide(Tool(), 1.01, target_wp=6).sends == ()  # fired once
    policy.rearm(0)  # the tool rejected it: triggered again
    assert [s.index for s in policy.decide(Tool(), 1.02, target_wp=6).sends] == [0]
    assert policy.lateral_range == (-1.0, 1.0) and policy.along_range == (-5.0, 5.0)


def test_a_watched_trigger_is_refreshed_once_near_the_tool():
    policy, _ = _policy([(5.5, 0.0)], replace(LoopConfig(), trigger_ahead_s=1.0))
    (send,) = policy.decide(Tool(), 1.0, target_wp=6).sends
    assert send.watch and send.along_m > 0.3  # far enough ahead to be refreshed
    policy.watch(0)
    (refresh,) = policy.ahead(Tool(), 1.3, 0.8, target_wp=6)  # 0.26 m ahead now
    assert refresh.refresh and refresh.along_m <= 0.3
    assert policy.ahead(Tool(), 1.31, 0.8, target_wp=6) == []


def test_stale_fix_pauses_once_and_resumes_with_the_pause_length():
    policy, est = _policy([(5.15, 0.1)])
    d = policy.decide(Tool(), 2.0, target_wp=6)  # last fix at t = 1: 1 s old
    assert d.paused == "no GNSS fix for 1.0 s" and d.sends == ()
    assert policy.decide(Tool(), 2.1, target_wp=6).paused is None  # said once
    est.update_fix(2.2, 5.96, 0.0, 0.02, 0.8)
    d = policy.decide(Tool(), 2.2, target_wp=6)
    assert d.resumed_after_s == pytest.approx(0.2) and policy.paused_since is None


def test_a_silent_tool_or_a_failed_bus_pauses():
    policy, _ = _policy([(5.15, 0.1)])
    d = policy.decide(Tool(alive=False), 1.0, target_wp=6)
    assert d.paused == "no heartbeat from the tool"
    policy, _ = _policy([(5.15, 0.1)])
    d = policy.decide(Tool(alive=False), 1.0, target_wp=6, bus_error=OSError("gone"))
    assert d.paused == "the tool's bus failed (gone)"
    assert policy.end_pause(1.5) == pytest.approx(0.5) and policy.end_pause(2.0) == 0.0


def test_nothing_while_reversing_or_disarmed_and_decisions_are_spaced():
    policy, _ = _policy([(5.15, 0.1)])
    policy.route.reverse_from[5] = True  # the leg to waypoint 6 is driven backwards
    assert policy.decide(Tool(), 1.0, target_wp=6).sends == ()
    policy.route.reverse_from[5] = False
    assert policy.decide(Tool(state=ToolState.DISARMED), 1.0, target_wp=6).sends == ()
    assert policy.decide(Tool(), 1.002, target_wp=6).sends == ()  # 2 ms after: no decision
    assert len(policy.decide(Tool(), 1.005, target_wp=6).sends) == 1


def test_the_round_trip_sets_the_ack_timeout_and_the_latency():
    policy, _ = _policy([(15.0, 0.0)])
    assert policy.decide(Tool(), 1.0, target_wp=6).ack_timeout_s is None
    policy.round_trip(0.02)
    policy.round_trip(-1.0)  # a clock step: ignored
    assert policy.can_rtt == 0.02
    assert policy.decide(Tool(), 1.01, target_wp=6).ack_timeout_s == pytest.approx(0.035)
    assert policy.latency(None) == pytest.approx(0.01)
    assert policy.latency(0.05) == pytest.approx(0.05)  # lockstep: the simulator's delay


def test_an_immediate_tool_gets_one_centred_trigger():
    policy, _ = _policy([(5.1, 0.0)], replace(LoopConfig(), trigger_ahead_s=None))
    sends = ()
    for k in range(40):  # the weed passes under the tool centre
        sends = policy.decide(Tool(), 1.0 + 0.005 * k, target_wp=6).sends
        if sends:
            break
    (send,) = sends
    assert send.index == 0 and not policy.decide(Tool(), 2.0, target_wp=6).ahead
    assert math.isfinite(send.along_m) and abs(send.lateral_m) < 0.01


def test_the_book_lets_a_rejected_weed_be_triggered_again_a_few_times():
    book = WeedBook(_plan([(5.0, 0.0), (6.0, 0.0)]))
    assert book.reachable == 1 and book.wid(7) == "#7"

    def outcome(kind: Outcome, index: int = 0) -> TriggerOutcome:
        return TriggerOutcome(
            f"W{index}", index, 0, kind, 1, 0.0, None, 0.1, None, FaultCode.NONE, ""
        )

    assert [book.record(outcome(Outcome.REJECTED)) for _ in range(4)] == [True] * 3 + [False]
    assert book.done[0]
    book.record(outcome(Outcome.EXTRACTED, 1))
    assert book.extracted == {"W1"} and book.extracted_reachable() == 0  # W1 is unreachable
