"""The companion's CAN heartbeat follows a clock that steps back.

The loop's clock is the vehicle's (mission/run/clock.py): extrapolated between readings, it
can run far ahead while the loop is busy (a field-scale plan's segments computed in the
loop's thread while the simulator runs at 50x) and step back when the next reading resyncs
it. The 3000-weed segment run (docs/benchmarks.md) lost 147 s of triggering that way: the
heartbeat scheduled at the extrapolated time, the tool saw none, went DISARMED, and the
trigger policy held every trigger until the clock caught up again.
"""

from __future__ import annotations

import uuid

from link.can.bus import open_bus
from link.can.protocol import CompanionHeartbeat, Protocol
from link.can.tool_client import ToolClient


def _heartbeats_at(times: list[float]) -> list[float]:
    """Clock times at which the client sent a CompanionHeartbeat, polled at ``times``."""
    name = f"virtual:{uuid.uuid4().hex}"
    ours, theirs = open_bus(name), open_bus(name)
    proto = Protocol()
    hb_id = proto.frame_id(CompanionHeartbeat)
    now = [times[0]]
    client = ToolClient(ours, ["w0"], clock=lambda: now[0])
    sent: list[float] = []
    try:
        for t in times:
            now[0] = t
            client.poll()
            while (frame := theirs.recv(0.0)) is not None:
                if frame.arbitration_id == hb_id:
                    sent.append(t)
    finally:
        ours.shutdown()
        theirs.shutdown()
    return sent


def test_heartbeat_keeps_its_period_after_the_clock_steps_back():
    period = Protocol().cycle_time_s(CompanionHeartbeat)
    step = period / 4
    before = [10.0 + k * step for k in range(8)]
    ahead = [260.0]  # one poll while the clock ran ahead
    back = [20.0 + k * step for k in range(40)]  # resynced: 240 s back
    sent = _heartbeats_at(before + ahead + back)
    assert 260.0 in sent
    after = [t for t in sent if 20.0 <= t < 100.0]
    assert after and after[0] <= 20.0 + period  # at once, not when the clock is at 260 again
    gaps = [b - a for a, b in zip(after, after[1:], strict=False)]
    assert after[-1] >= back[-1] - period - step and max(gaps) <= period + step + 1e-9


def test_heartbeat_period_is_unchanged_on_a_steady_clock():
    period = Protocol().cycle_time_s(CompanionHeartbeat)
    step = period / 5
    times = [k * step for k in range(51)]
    sent = _heartbeats_at(times)
    gaps = [b - a for a, b in zip(sent, sent[1:], strict=False)]
    assert len(sent) == 11 and all(period - step - 1e-9 <= g <= period + step + 1e-9 for g in gaps)
