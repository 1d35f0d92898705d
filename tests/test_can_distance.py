"""Distance-triggered actuation: the tool times each extraction from the trigger's along-track
distance and its own odometer (link/can/tool_sim.py), so triggers may come early.

A manual clock drives a rover moving along +x at constant speed; the tool's odometer is the
distance it drove. Ground truth alone decides extraction.
"""

from __future__ import annotations

import math
import uuid

import pytest

from link.can.bus import open_bus
from link.can.tool_client import Outcome, ToolClient
from link.can.tool_sim import ToolFaults, ToolSim

WIDTH, LENGTH, T = 0.6, 0.3, 0.2  # the robot.toml tool
STEP = 0.01


class Drive:
    """Rover at (x0 + v t, 0) heading east; tool and companion on one virtual bus."""

    def __init__(self, weeds, *, speed=0.8, x0=-1.0, faults=None):
        self.t, self.v, self.x, self.odo = 0.0, speed, x0, 0.0
        name = f"virtual:{uuid.uuid4().hex}"
        self.buses = [open_bus(name), open_bus(name)]
        self.tool = ToolSim(
            self.buses[0],
            truth_pose=lambda _t: (self.x, 0.0, 0.0),
            weed_truth=dict(enumerate(weeds)),
            tool_width_m=WIDTH,
            tool_length_m=LENGTH,
            extraction_time_s=T,
            clock=lambda: self.t,
            faults=faults or ToolFaults(),
            odometer=lambda: self.odo,
        )
        self.outcomes = []
        self.client = ToolClient(
            self.buses[1],
            [f"w{i}" for i in range(len(weeds))],
            clock=lambda: self.t,
            on_outcome=self.outcomes.append,
            ack_timeout_s=0.05,
        )
        self.run(0.1)

    def run(self, seconds: float) -> None:
        for _ in range(math.ceil(seconds / STEP - 1e-9)):
            self.t += STEP
            self.x += self.v * STEP
            self.odo += self.v * STEP
            self.tool.poll()
            self.client.poll()

    def trigger(self, i: int, along: float, lateral: float = 0.0) -> None:
        """``along`` from the tool now; sent as the companion does, as the distance when the
        frame arrives (the tool reads it at its next poll, one step of travel later)."""
        along -= self.v * STEP
        self.client.trigger(f"w{i}", lateral_offset_m=lateral, along_track_m=along)

    def close(self) -> None:
        self.tool.close()
        self.client.close()
        for bus in self.buses:
            bus.shutdown()


@pytest.fixture
def drive():
    made: list[Drive] = []

    def make(*args, **kwargs) -> Drive:
        made.append(Drive(*args, **kwargs))
        return made[-1]

    yield make
    for d in made:
        d.close()


def test_early_trigger_is_acked_at_once_and_actuated_centred_on_the_weed(drive):
    d = drive([(0.0, 0.05)])
    d.trigger(0, along=0.0 - d.x, lateral=0.05)  # 0.92 m ahead: far outside the footprint
    d.run(0.05)
    assert d.tool.actuations == [] and d.client.pending == 1  # acked, waiting for the weed
    assert d.client.stats.resends == 0
    d.run(2.0)
    (a,) = d.tool.actuations
    assert [o.outcome for o in d.outcomes] == [Outcome.EXTRACTED]
    # started when the weed was v*T/2 ahead of the centre: centred over the extraction
    assert a.weed_offset_start[0] == pytest.approx(0.5 * d.v * T, abs=d.v * STEP)
    assert a.weed_offset_end[0] == pytest.approx(-0.5 * d.v * T, abs=d.v * STEP)


def test_link_latency_does_not_move_the_actuation(drive):
    """The distance counts from the frame's arrival: a late handler changes nothing."""
    d = drive([(0.0, 0.0)], faults=ToolFaults(answer_delay_s=0.3))
    d.trigger(0, along=0.0 - d.x)
    d.run(2.0)
    (a,) = d.tool.actuations
    assert a.weed_offset_start[0] == pytest.approx(0.5 * d.v * T, abs=d.v * STEP)
    assert a.result.name == "EXTRACTED"  # (the client gave up waiting for the slow ack)


def test_the_truth_decides_a_wrong_estimate_misses(drive):
    d = drive([(0.25, 0.0)])  # the companion believes the weed is at x = 0, it is at 0.25
    d.trigger(0, along=0.0 - d.x)
    d.run(2.5)
    assert [o.outcome for o in d.outcomes] == [Outcome.MISSED]


def test_weeds_inside_one_footprint_share_one_actuation(drive):
    d = drive([(0.0, 0.1), (0.04, -0.2)])
    d.trigger(0, along=0.0 - d.x, lateral=0.1)
    d.trigger(1, along=0.04 - d.x, lateral=-0.2)
    d.run(2.0)
    assert d.tool.extractions == 1
    assert sorted(o.outcome for o in d.outcomes) == [Outcome.EXTRACTED] * 2


def test_close_weeds_are_both_fitted_into_their_windows(drive):
    """0.12 m apart at 0.8 m/s: too far for one actuation, closer than the centred starts
    allow (0.16 m of travel per extraction); the first starts early, the second late."""
    d = drive([(0.0, 0.0), (0.12, 0.0)])
    d.trigger(0, along=0.0 - d.x)
    d.trigger(1, along=0.12 - d.x)
    d.run(2.0)
    assert d.tool.extractions == 2
    assert [o.outcome for o in d.outcomes] == [Outcome.EXTRACTED] * 2


def test_a_weed_already_past_the_tool_is_rejected_without_actuating(drive):
    d = drive([(-0.9, 0.0)])
    d.run(1.0)  # the rover is at x = -0.12: the weed is 0.78 m behind the tool centre
    d.trigger(0, along=-0.9 - d.x)
    d.run(0.2)
    assert d.tool.actuations == []
    assert [o.outcome for o in d.outcomes] == [Outcome.REJECTED]
    assert d.tool.counts["late"] == 1


def test_stopped_rover_holds_the_trigger_until_it_moves(drive):
    d = drive([(0.0, 0.0)], speed=0.0, x0=-0.5)
    d.trigger(0, along=0.5)
    d.run(1.0)
    assert d.tool.actuations == [] and d.client.pending == 1
    d.v = 0.5  # moves off
    d.run(2.0)
    assert [o.outcome for o in d.outcomes] == [Outcome.EXTRACTED]


def test_a_short_companion_gap_disarms_without_losing_the_waiting_weed(drive):
    d = drive([(0.0, 0.0)])
    d.trigger(0, along=0.0 - d.x)  # the weed is 1 m ahead: 1.25 s away
    for _ in range(60):  # 0.6 s without companion heartbeats: the tool disarms...
        d.t += STEP
        d.x += d.v * STEP
        d.odo += d.v * STEP
        d.tool.poll()
    assert d.tool.state.name == "DISARMED" and d.tool.actuations == []
    d.run(1.5)  # ...and re-arms with the next one, in time for the weed
    assert [o.outcome for o in d.outcomes] == [Outcome.EXTRACTED]


def test_triggers_of_a_companion_gone_for_good_are_dropped_not_fired_later(drive):
    """Issue 17: a run stopped with a trigger queued; a later run (a resume) must not find
    that weed extracted by the stale order as it re-arms the tool. A short gap keeps it
    (above); silence beyond ABANDON_AFTER_S drops it, REJECTED."""
    from link.can.tool_sim import ABANDON_AFTER_S

    d = drive([(0.0, 0.0)], speed=0.0, x0=-0.5)  # the rover stands: the weed waits, queued
    d.trigger(0, along=0.5)
    d.run(0.5)
    assert d.tool.actuations == [] and d.client.pending == 1
    steps = int((ABANDON_AFTER_S + 0.5) / STEP)
    for _ in range(steps):  # the companion is gone: no heartbeats
        d.t += STEP
        d.tool.poll()
    assert d.tool.counts["abandoned"] == 1
    d.v = 0.5  # a new companion arms the tool and the rover drives over the weed
    d.run(2.0)
    assert d.tool.actuations == []


def test_a_rover_that_stops_with_the_weed_under_the_tool_still_extracts_it(drive):
    """The end of a route: the rover stands 10 cm short of the weed, inside the footprint,
    before the moving tool's centred start would have come."""
    d = drive([(0.0, 0.0)], speed=0.5, x0=-0.65)
    d.trigger(0, along=0.0 - d.x)
    d.run(1.0)  # to x = -0.10, then it stands
    d.v = 0.0
    d.run(1.0)
    assert [o.outcome for o in d.outcomes] == [Outcome.EXTRACTED]


def test_a_refresh_moves_the_mark_a_plain_resend_does_not(drive):
    """The first estimate puts the weed 0.25 m too far (a curving track extrapolated); the
    refresh sent when the weed is 0.3 m ahead carries the fresh distance and the weed is
    extracted. A plain re-send of the first frame would not move the mark."""
    d = drive([(0.0, 0.0)])
    d.trigger(0, along=0.25 - d.x)
    d.run((-0.3 - d.x) / d.v)  # until the weed is 0.3 m ahead
    assert d.tool.actuations == []
    assert d.client.refresh("w0", lateral_offset_m=0.0, along_track_m=0.0 - d.x - d.v * STEP)
    d.run(2.0)
    assert d.tool.counts["refreshed"] == 1
    assert [o.outcome for o in d.outcomes] == [Outcome.EXTRACTED]
    (a,) = d.tool.actuations
    assert a.weed_offset_start[0] == pytest.approx(0.5 * d.v * T, abs=2 * d.v * STEP)


def test_without_the_refresh_the_first_mark_decides(drive):
    d = drive([(0.0, 0.0)])
    d.trigger(0, along=0.25 - d.x)
    d.run(2.5)
    assert [o.outcome for o in d.outcomes] == [Outcome.MISSED]


def test_a_refresh_after_the_start_changes_nothing_and_an_unknown_weed_is_not_sent(drive):
    d = drive([(0.0, 0.0)])
    d.trigger(0, along=0.0 - d.x)
    d.run((0.0 - 0.05 - d.x) / d.v)  # weed 5 cm ahead: the extraction is under way
    assert d.tool.actuations or d.tool.state.name == "BUSY"
    d.client.refresh("w0", lateral_offset_m=0.0, along_track_m=0.5)
    d.run(2.0)
    assert d.tool.counts["refreshed"] == 0 and d.tool.extractions == 1
    assert [o.outcome for o in d.outcomes] == [Outcome.EXTRACTED]
    assert d.client.refresh("w0", lateral_offset_m=0.0, along_track_m=0.1) is False  # done
