"""The loop's settings (``mission run``'s options): one frozen value every part reads."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LoopConfig:
    """See docs/run.md; the comments say why each default is what it is."""

    extraction_time_s: float = 0.2  # the tool's actuation time (busy per weed)
    margin_m: float = 0.03  # kept clear of the footprint's along-track edges
    stale_after_s: float = 0.5  # no GNSS fix for this long: triggering pauses
    ack_timeout_s: float = 0.05  # first guess; adapted to the measured CAN round trip
    max_resends: int = 2
    result_timeout_s: float = 10.0  # after the ack (the tool may wait for its weed to arrive)
    # The tool times each extraction from the trigger's along-track distance (its own
    # odometer): triggers go out this long (vehicle seconds at the current speed) before the
    # weed reaches the footprint. None: a tool that acts on receipt, triggered at the moment.
    trigger_ahead_s: float | None = 0.25
    # Speed while a weed comes under the tool (None: the plan's speed throughout). The
    # rover travels v x extraction_time while the tool works, so the slower it passes a
    # weed, the more estimate error the footprint absorbs: 0.6 m/s leaves 90 mm either side
    # for the 0.3 m x 0.2 s tool, against 70 mm at 0.8 (GNSS alone: 20 mm 1-sigma). Sent as
    # MAV_CMD_DO_CHANGE_SPEED when a weed is ``approach_m`` ahead, the plan's speed after.
    weed_speed_mps: float | None = 0.6
    approach_m: float = 0.8  # m ahead of the tool centre: room to slow down first
    # A weed that would pass within this of the footprint's side is left for its planned pass
    # when that is still to come (an incidental pass on a neighbouring leg must not use up
    # the weed's one trigger on a likely miss). About 3 sigma of the lateral estimate error.
    edge_m: float = 0.05
    extra_latency_s: float = 0.0  # added to the measured link latency (e.g. a GNSS delay)
    # A weed beyond a cusp (the end of a reverse spur's forward leg) is triggered for this
    # far before the cusp: the rover may turn back a little short of it (ArduPilot's and the
    # simulator's finish-line tolerance, 2 cm) and the estimate is good to ~2 cm, so the tool's
    # odometer reaches the mark before the rover backs out (it counts distance, not direction).
    cusp_slack_m: float = 0.05
    # A trigger sent ahead carries a distance predicted along a track extrapolated from the
    # current turn rate; where the track changes curvature (a row start after a U-turn) that
    # prediction is centimetres off. When the weed is this close ahead of the tool centre the
    # loop sends the trigger once more with its fresh estimate (same Seq: a refresh), which a
    # distance-timed tool uses if it has not started on the weed. None: no refresh.
    refresh_m: float | None = 0.3
    capacity: int | None = None  # mission items the vehicle holds (None: ask it)
    verify: bool = True
    sync_timeout_s: float = 10.0  # wall seconds to wait for telemetry before starting
    link_lost_s: float = 10.0  # vehicle seconds without HEARTBEAT before giving up
    max_time_s: float | None = None  # vehicle seconds for the whole mission (None: from plan)
    # drive only the first N segments: HOLD and end the run at the hand-over to segment N + 1
    # (a partial run, e.g. the first hours of a field of days: benchmarks/scale_segments.py)
    max_segments: int | None = None
    hold_on_tool_fault: bool = True
    rate: float | None = None  # vehicle clock rate if known (else SIM_SPEED, else measured)
    lockstep: bool = True  # report progress to a simulator that offers lockstep
    # Clean-up passes at the end of the run for the weeds the tool did not report extracted
    # (mission/run/revisit.py); `mission run --revisit N` (default 1) sets it.
    revisits: int = 0
