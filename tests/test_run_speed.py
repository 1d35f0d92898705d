"""The loop slows the rover while a weed comes under the tool, and leaves edge weeds for their
planned pass: CompanionLoop's decisions (its speed and trigger policies) on a synthetic plan,
with a link that only records."""

from __future__ import annotations

import numpy as np
import pytest
from _plans import plan_document

from link.mavlink import mavutil
from link.mavlink.connection import Target
from mission.run.loop import CompanionLoop
from mission.run.weeds import planned_pass

mavlink = mavutil.mavlink


class RecordingLink:
    def __init__(self) -> None:
        self.sent: list = []

    def send(self, msg) -> None:
        self.sent.append(msg)

    def recv(self, _timeout_s: float):
        return None


def _plan_dict(weeds_xy, speed=0.8):
    """A 20 m run east with these weeds: the parts the loop reads."""
    wps = [{"x": float(x), "y": 0.0, "speed_mps": speed, "curved": False} for x in range(0, 21)]
    return {
        "origin": {"lat": 45.8, "lon": 15.96, "alt": 0.0},
        "robot": {"robot": {"tool_width_m": 0.6, "tool_length_m": 0.3}},
        "weeds": [{"id": f"W{i}", "x": x, "y": y} for i, (x, y) in enumerate(weeds_xy)],
        "unreachable": [],
        "waypoints": wps,
        "metrics": {"field_time_s": 30.0},
    }


def _plan(weeds_xy, speed=0.8):
    """:func:`_plan_dict` as the typed document the loop reads."""
    return plan_document(_plan_dict(weeds_xy, speed))


def _loop(weeds_xy, at_x: float):
    link = RecordingLink()
    target = Target(1, 1, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_TYPE_GROUND_ROVER)
    loop = CompanionLoop(link, target, _plan(weeds_xy), "unused.mcap")
    for k in range(10):  # driving east at 0.8 m/s, reaching at_x at t = 1
        t = 0.1 * (k + 1)
        loop.estimator.update_fix(t, at_x - 0.8 * (1.0 - t), 0.0, 0.02, 0.8)
        loop.estimator.update_heading(t, 0.0)
    loop.target_wp = int(at_x) + 1
    return loop, link


def _speeds(link: RecordingLink) -> list[float]:
    return [
        round(m.param2, 3)
        for m in link.sent
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_CHANGE_SPEED
    ]


def test_a_weed_ahead_slows_the_rover_and_the_plan_speed_comes_back_after_it():
    loop, link = _loop([(5.5, 0.05)], at_x=5.0)
    loop.manage_speed(1.0)
    assert _speeds(link) == [0.6]
    loop.manage_speed(1.01)  # asked already, not yet acknowledged: no flood
    assert _speeds(link) == [0.6]
    loop.manage_speed(1.4)  # unacknowledged for 0.3 s: asked again
    assert _speeds(link) == [0.6, 0.6]
    loop.speed.observe(
        mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 0, 255, 190)
    )
    loop.weeds.done[0] = True  # the tool answered for it
    loop.manage_speed(1.5)
    assert _speeds(link) == [0.6, 0.6, 0.8]


def test_no_weed_near_no_command():
    loop, link = _loop([(15.0, 0.0), (5.2, 1.0)], at_x=5.0)  # far ahead; beside the tool
    loop.manage_speed(1.0)
    assert _speeds(link) == []


def test_planned_pass_is_the_leg_closest_to_each_weed():
    plan = _plan_dict([])
    plan["waypoints"] += [{"x": 20.0 - x, "y": 2.0, "speed_mps": 0.8} for x in range(0, 21)]
    got = planned_pass(plan_document(plan), np.array([[3.5, 0.1], [3.5, 1.9], [18.5, 0.2]]))
    assert got[0] == 4  # on the outbound leg 3 -> 4
    assert got[1] == 21 + 17  # on the way back, x = 3.5 lies between 4 and 3 (waypoint 38)
    assert got[2] == 19


@pytest.mark.parametrize("later, fired", [(True, False), (False, True)])
def test_an_edge_weed_waits_for_its_planned_pass(later, fired):
    """0.28 m to the side now (footprint half width 0.3): triggered only if no better pass
    is planned later."""
    loop, _ = _loop([(5.3, -0.28)], at_x=5.0)
    loop.weeds.planned_wp[0] = 40 if later else 5

    class Tool:
        max_resends, ack_timeout_s, tool_state, pending = 2, 0.02, None, False

        def tool_alive(self) -> bool:
            return True

    policy = loop.triggers
    sends = policy.ahead(Tool(), 1.0, 0.8, target_wp=loop.target_wp, latency_s=policy.latency(None))
    assert ([loop.weeds.ids[t.index] for t in sends] == ["W0"]) == fired
    assert bool(loop.scheduler.fired[0]) == fired
