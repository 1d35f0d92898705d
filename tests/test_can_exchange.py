"""Trigger -> ack -> result between ToolClient and ToolSim on an in-process virtual bus.

A manual clock drives both sides, so timeouts, re-sends and extraction time are exact and
nothing depends on wall time; the virtual bus delivers synchronously.
"""

from __future__ import annotations

import math
import uuid

import pytest

from link.can.bus import open_bus
from link.can.protocol import FaultCode, ProtocolError, ToolState
from link.can.tool_client import Outcome, ToolClient, TriggerOutcome
from link.can.tool_sim import ToolFaults, ToolSim

WIDTH, LENGTH = 0.6, 0.3  # the thesis tool: 0.6 m wide; along-track length 0.3 m
STEP = 0.005


class Rig:
    """A tool and a companion on one virtual bus, sharing a manual clock."""

    def __init__(
        self,
        weeds,
        *,
        pose=lambda t: (0.0, 0.0, 0.0),
        faults=None,
        extraction_time_s=0.1,
        antenna_to_tool_m=0.0,
        **client_kwargs,
    ):
        self.t = 0.0
        name = f"virtual:{uuid.uuid4().hex}"
        self.buses = [open_bus(name), open_bus(name)]
        self.ids = [f"w{i}" for i in range(len(weeds))]
        self.tool = ToolSim(
            self.buses[0],
            truth_pose=pose,
            weed_truth=dict(enumerate(weeds)),
            tool_width_m=WIDTH,
            tool_length_m=LENGTH,
            antenna_to_tool_m=antenna_to_tool_m,
            extraction_time_s=extraction_time_s,
            clock=self.clock,
            faults=faults or ToolFaults(),
        )
        self.outcomes: list[TriggerOutcome] = []
        self.client = ToolClient(
            self.buses[1],
            self.ids,
            clock=self.clock,
            on_outcome=self.outcomes.append,
            **client_kwargs,
        )
        self.run(0.05)  # heartbeats exchanged: the tool is armed

    def clock(self) -> float:
        return self.t

    def run(self, seconds: float, *, client: bool = True) -> None:
        for _ in range(math.ceil(seconds / STEP)):
            self.t += STEP
            self.tool.poll()
            if client:
                self.client.poll()

    def settle(self, max_s: float = 10.0) -> None:
        for _ in range(math.ceil(max_s / STEP)):
            if not self.client.pending:
                return
            self.run(STEP)
        raise AssertionError("triggers still pending")

    def close(self) -> None:
        self.tool.close()
        self.client.close()
        for bus in self.buses:
            bus.shutdown()


@pytest.fixture
def rig():
    made: list[Rig] = []

    def make(*args, **kwargs) -> Rig:
        made.append(Rig(*args, **kwargs))
        return made[-1]

    yield make
    for r in made:
        r.close()


def test_weed_under_the_tool_is_extracted_after_the_extraction_time(rig):
    r = rig([(0.05, -0.1)], extraction_time_s=0.25)
    seq = r.client.trigger("w0", lateral_offset_m=-0.1, along_track_m=0.05)
    r.settle()
    [out] = r.outcomes
    assert (out.weed_id, out.weed_index, out.seq, out.outcome) == ("w0", 0, seq, Outcome.EXTRACTED)
    assert out.sends == 1 and out.t_acked is not None
    assert out.t_acked - out.t_sent <= 2 * STEP
    assert out.t_done - out.t_acked >= 0.25
    assert out.tool_state == ToolState.READY
    [act] = r.tool.actuations
    assert act.trigger.lateral_offset_m == pytest.approx(-0.1)
    assert act.weed_offset_start == pytest.approx((0.05, -0.1))
    r.run(0.2)  # the next tool heartbeat
    assert r.client.tool_alive() and r.client.tool_state == ToolState.READY


@pytest.mark.parametrize(
    "pose, outcome",
    [
        ((0.0, 0.1, 0.0), Outcome.EXTRACTED),  # 0.1 m right of the weed: inside the half-width
        ((0.0, -0.1, 0.0), Outcome.EXTRACTED),
        ((0.1, 0.0, math.pi / 2), Outcome.EXTRACTED),  # heading north, 0.1 m east: lateral again
        ((0.0, 0.5, 0.0), Outcome.MISSED),  # 0.5 m off: beyond the 0.3 m half-width
        ((0.5, 0.0, math.pi / 2), Outcome.MISSED),
        ((0.2, 0.0, 0.0), Outcome.MISSED),  # 0.2 m behind: beyond the 0.15 m half-length
    ],
)
def test_extraction_is_decided_by_the_true_pose_and_the_footprint(rig, pose, outcome):
    r = rig([(0.0, 0.0)], pose=lambda t: pose)
    # the companion believes the weed is dead centre
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    assert [o.outcome for o in r.outcomes] == [outcome]


@pytest.mark.parametrize(
    "antenna_to_tool, outcome", [(0.5, Outcome.EXTRACTED), (0.0, Outcome.MISSED)]
)
def test_tool_sits_ahead_of_the_antenna(rig, antenna_to_tool, outcome):
    r = rig([(0.5, 0.0)], antenna_to_tool_m=antenna_to_tool)
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    assert [o.outcome for o in r.outcomes] == [outcome]


@pytest.mark.parametrize(
    "extraction_time, outcome", [(0.1, Outcome.EXTRACTED), (0.5, Outcome.MISSED)]
)
def test_weed_must_stay_under_the_moving_tool_while_it_works(rig, extraction_time, outcome):
    speed, start = 0.8, {}

    def pose(t: float) -> tuple[float, float, float]:  # still until the trigger, then 0.8 m/s
        return (speed * (t - start.get("t", t)), 0.0, 0.0)

    r = rig([(0.0, 0.0)], pose=pose, extraction_time_s=extraction_time)
    start["t"] = r.t
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)  # weed at the tool centre
    r.settle()
    assert [o.outcome for o in r.outcomes] == [outcome]
    assert r.tool.actuations[0].samples >= extraction_time / STEP


def test_no_answer_means_bounded_resends_then_no_ack(rig):
    r = rig([(0.0, 0.0)], faults=ToolFaults(drop_fraction=1.0), ack_timeout_s=0.2, max_resends=2)
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    [out] = r.outcomes
    assert out.outcome == Outcome.NO_ACK and out.sends == 3 and out.t_acked is None
    assert 3 * 0.2 <= out.t_done - out.t_sent <= 3 * 0.2 + 2 * STEP
    assert r.tool.counts["triggers"] == 3 and r.client.stats.resends == 2
    assert r.tool.actuations == []


def test_late_answer_within_the_budget_is_used_and_the_weed_is_actuated_once(rig):
    r = rig([(0.0, 0.0)], faults=ToolFaults(answer_delay_s=0.3), ack_timeout_s=0.2, max_resends=2)
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    [out] = r.outcomes
    assert out.outcome == Outcome.EXTRACTED and out.sends == 2
    assert out.t_acked - out.t_sent == pytest.approx(0.3, abs=2 * STEP)
    assert len(r.tool.actuations) == 1 and r.tool.counts["duplicates"] == 1


def test_answer_after_the_budget_is_no_ack_and_the_late_status_is_kept(rig):
    r = rig([(0.0, 0.0)], faults=ToolFaults(answer_delay_s=1.0), ack_timeout_s=0.2, max_resends=1)
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    r.run(1.0)  # the tool still acts, late
    assert [o.outcome for o in r.outcomes] == [Outcome.NO_ACK]
    assert r.client.stats.unmatched_statuses == 2  # ACCEPTED and EXTRACTED, both too late
    assert [s.weed_index for s in r.client.late_statuses] == [0, 0]


def test_accepted_without_a_result_times_out(rig):
    r = rig([(0.0, 0.0)], extraction_time_s=5.0, result_timeout_s=1.0)
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    [out] = r.outcomes
    assert out.outcome == Outcome.NO_ACK and out.t_acked is not None
    assert "no result" in out.detail
    assert out.t_done - out.t_acked == pytest.approx(1.0, abs=2 * STEP)


def test_fault_state_latches_and_answers_every_later_trigger(rig):
    r = rig([(0.0, 0.0), (0.0, 0.0)], faults=ToolFaults(fault_after=1))
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    r.run(0.2)
    assert r.client.tool_state == ToolState.FAULT
    assert r.client.tool_fault == FaultCode.ACTUATOR_STALL
    r.client.trigger("w1", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    assert [o.outcome for o in r.outcomes] == [Outcome.FAULT, Outcome.FAULT]
    assert all(o.fault == FaultCode.ACTUATOR_STALL for o in r.outcomes)
    assert len(r.tool.actuations) == 1  # the faulted tool does not actuate again


def test_a_busy_tool_rejects_and_the_weed_may_be_triggered_again(rig):
    r = rig([(0.0, 0.0), (0.0, 0.0)], extraction_time_s=0.3)
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.client.trigger("w1", lateral_offset_m=0.0, along_track_m=0.0)
    assert not r.client.may_trigger("w1")  # in flight
    r.settle()
    by_id = {o.weed_id: o for o in r.outcomes}
    assert by_id["w0"].outcome == Outcome.EXTRACTED
    assert by_id["w1"].outcome == Outcome.REJECTED and "BUSY" in by_id["w1"].detail
    assert len(r.tool.actuations) == 1  # the rejected trigger never actuated
    # the tool never acted on w1, so the one-trigger rule gives it back; w0 stays used
    assert r.client.may_trigger("w1") and not r.client.may_trigger("w0")
    with pytest.raises(ValueError, match="one trigger per weed"):
        r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.client.trigger("w1", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    assert [o.outcome for o in r.outcomes if o.weed_id == "w1"] == [
        Outcome.REJECTED,
        Outcome.EXTRACTED,
    ]
    assert not r.client.may_trigger("w1")


def test_tool_disarms_without_an_armed_companion_heartbeat(rig):
    r = rig([(0.0, 0.0), (0.0, 0.0)], armed=False)
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    assert r.outcomes[-1].outcome == Outcome.REJECTED and "DISARMED" in r.outcomes[-1].detail
    r.client.armed = True
    r.run(0.3)
    assert r.client.tool_state == ToolState.READY
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)  # armed now: retried
    r.settle()
    assert r.outcomes[-1].outcome == Outcome.EXTRACTED and r.outcomes[-1].weed_id == "w0"
    r.run(1.0, client=False)  # companion silent: heartbeat lost
    assert r.tool.state == ToolState.DISARMED
    r.client.trigger("w1", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    assert r.outcomes[-1].outcome == Outcome.REJECTED and "DISARMED" in r.outcomes[-1].detail


def test_dropped_triggers_are_seeded_and_repeatable(rig):
    def run_once() -> list[tuple[str, Outcome, int]]:
        r = rig([(0.0, 0.0)] * 12, faults=ToolFaults(drop_fraction=0.6, seed=1), max_resends=1)
        for weed_id in r.ids:
            r.client.trigger(weed_id, lateral_offset_m=0.0, along_track_m=0.0)
            r.settle()
        assert r.tool.counts["dropped"] > 0
        return [(o.weed_id, o.outcome, o.sends) for o in r.outcomes]

    first = run_once()
    assert first == run_once()
    assert {o for _, o, _ in first} == {Outcome.EXTRACTED, Outcome.NO_ACK}
    assert any(s == 2 and o == Outcome.EXTRACTED for _, o, s in first)  # a re-send rescued one


def test_one_trigger_per_weed_and_bad_triggers_send_nothing(rig):
    r = rig([(0.0, 0.0)])
    with pytest.raises(ProtocolError, match="lateral_offset_m"):
        r.client.trigger("w0", lateral_offset_m=1.5, along_track_m=0.0)
    with pytest.raises(ValueError, match="not in the plan"):
        r.client.trigger("nope", lateral_offset_m=0.0, along_track_m=0.0)
    r.run(0.05)
    assert r.tool.counts["triggers"] == 0 and r.client.pending == 0
    # a refused trigger does not use up the weed
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    with pytest.raises(ValueError, match="one trigger per weed"):
        r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    assert len(r.outcomes) == 1


def test_tool_heartbeat_loss_is_visible(rig):
    r = rig([(0.0, 0.0)], faults=ToolFaults(heartbeat=False))
    assert not r.client.tool_alive() and r.client.tool_state is None


def test_every_outcome_arrives_within_the_bound_and_on_the_queue(rig):
    r = rig(
        [(0.0, 0.0)] * 4,
        faults=ToolFaults(drop_fraction=0.5, seed=3),
        ack_timeout_s=0.1,
        max_resends=2,
        result_timeout_s=0.5,
    )
    for weed_id in r.ids:
        r.client.trigger(weed_id, lateral_offset_m=0.0, along_track_m=0.0)
        r.settle()
    bound = 3 * 0.1 + 0.5 + 2 * STEP
    assert len(r.outcomes) == 4
    assert all(o.t_done - o.t_sent <= bound for o in r.outcomes)
    queued = [r.client.outcomes.get_nowait() for _ in range(4)]
    assert queued == r.outcomes and r.client.outcomes.empty()


def test_a_new_session_may_reuse_index_and_seq_after_the_dedupe_window(rig):
    r = rig([(0.0, 0.0)])
    r.client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    r.run(0.5)
    r.client.close()
    fresh = ToolClient(r.buses[1], r.ids, clock=r.clock)  # same weed 0, same seq 0
    r.client = fresh  # the rig closes it
    r.t += r.tool.dedupe_window_s
    r.run(0.1)
    fresh.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    r.settle()
    assert fresh.outcomes.get_nowait().outcome == Outcome.EXTRACTED
    assert len(r.tool.actuations) == 2 and r.tool.counts["duplicates"] == 0
