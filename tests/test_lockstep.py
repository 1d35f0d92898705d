"""Lockstep between `mission sim` and `mission run` (issue 15): simulated time waits for the
companion, so a busy CPU slows a run but never changes it.

The pieces without sockets (the simulator's gate, the tool reading only counted frames, the
held clock, the client waiting for late answers), then the property itself: one seeded closed
loop run twice, once alone and once beside two CPU-bound processes, extracts the same weeds
with the same trigger times (read back from the MCAP logs).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from link.can.protocol import Protocol, Trigger
from link.can.tool_client import Outcome, ToolClient
from link.can.tool_sim import ToolFaults, ToolSim
from link.mavlink import mavutil
from link.sim import lockstep
from link.sim.lockstep import LockstepGate
from mission.cli import main as mission
from mission.geo import EnuFrame, Origin
from mission.run.clock import VehicleClock
from mission.run.lag import Deadline, LagMonitor
from mission.simproc import cpu_hogs, running_sim, sim_argv
from replay.logformat import read_run_log

mavlink = mavutil.mavlink
ROOT = Path(__file__).resolve().parents[1]
EPOCH = 1_000_000.0


def _hb():
    return mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)


class _Wall:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


# ------------------------------------------------------------------ the simulator's gate


def test_gate_holds_input_until_its_report_and_applies_it_after_the_delay():
    wall = _Wall()
    gate = LockstepGate(0.06, release_wall_s=5.0, wall=wall)
    gate.start()
    assert gate.accept(_hb(), 0.0) and gate.may_step(100.0)  # nobody reports: free-running
    assert gate.accept(lockstep.report(1000, 3), 1.0, lambda: 0) == []
    assert gate.engaged and gate.tool_frames_due() == 3
    assert gate.may_step(1.06) and not gate.may_step(1.08)  # never beyond report + delay
    cmd = _hb()
    assert gate.accept(cmd, 1.02) == []  # held ...
    gate.accept(lockstep.report(1020, 5), 1.02, lambda: 0)  # ... until the report after it
    assert gate.due(1.06) == []  # its time is 1.02 + 0.06
    assert gate.due(1.08) == [cmd] and gate.tool_frames_due() == 5
    assert gate.may_step(1.08) and not gate.may_step(1.10)


def test_gate_releases_when_the_companion_leaves_or_goes_silent():
    wall = _Wall()
    gate = LockstepGate(0.06, release_wall_s=5.0, wall=wall)
    gate.start()
    gate.accept(lockstep.report(1000, 0), 1.0)
    held = _hb()
    gate.accept(held, 1.0)
    wall.t = 4.0
    assert not gate.lost()
    wall.t = 6.0
    assert gate.lost()  # a wall-clock safety net, never an outcome
    assert gate.release() == [held] and not gate.engaged and gate.may_step(1e6)
    gate.accept(lockstep.report(2000, 0), 2.0)  # it came back
    assert gate.engaged
    assert gate.accept(lockstep.report(2000, lockstep.DETACH), 2.0) == []
    assert not gate.engaged and gate.stats.detaches == 1


def test_waiting_for_the_companion_stops_the_clock_at_time_zero():
    wall = _Wall()
    gate = LockstepGate(0.06, release_wall_s=5.0, first_report_wall_s=30.0, wall=wall)
    gate.start(wait_for_companion=True)
    assert gate.may_step(0.06) and not gate.may_step(0.08)
    assert gate.accept(_hb(), 0.06)  # the clock stands: handled at once
    wall.t = 6.0
    assert not gate.lost()  # a companion may take a while to start on a busy machine
    wall.t = 31.0
    assert gate.lost()  # no companion at all: the simulator runs free


# ------------------------------------------------------------------ CAN in lockstep


def _bus(name: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=name, receive_own_messages=False)


def test_the_tool_handles_only_the_frames_counted_so_far():
    t = [0.0]
    a, b = _bus("ls-rx"), _bus("ls-rx")
    tool = ToolSim(
        a,
        truth_pose=lambda _t: (0.0, 0.0, 0.0),
        weed_truth={0: (0.0, 0.0), 1: (0.0, 0.0)},
        tool_width_m=0.6,
        tool_length_m=0.3,
        clock=lambda: t[0],
        require_armed=False,
    )
    proto = Protocol()
    for i in range(2):
        b.send(proto.encode(Trigger(i, i, 0.0, 0.0)))
    assert tool.fetch() == 2
    tool.poll(rx_limit=1)
    assert tool.frames_received == 1 and tool.counts["triggers"] == 1
    tool.poll(rx_limit=0)
    assert tool.counts["triggers"] == 1  # the second frame waits for its step
    tool.poll(rx_limit=1)
    assert tool.counts["triggers"] == 2
    assert tool.frames_sent >= 2 and tool.frames_delivered == tool.frames_sent
    tool.close()
    a.shutdown()
    b.shutdown()


def test_the_end_of_a_run_waits_for_the_answer_to_a_trigger_given_up_on():
    """The race of issue 15: the client gave a trigger up (no ack in time) but the tool acted
    on it; the run must not end (and close its log) before that answer arrives."""
    t = [0.0]
    a, b = _bus("ls-late"), _bus("ls-late")
    tool = ToolSim(
        a,
        truth_pose=lambda _t: (0.0, 0.0, 0.0),
        weed_truth={0: (0.0, 0.0)},
        tool_width_m=0.6,
        tool_length_m=0.3,
        clock=lambda: t[0],
        faults=ToolFaults(answer_delay_s=0.3),  # the tool answers late
    )
    client = ToolClient(
        b, ["w0"], clock=lambda: t[0], ack_timeout_s=0.05, max_resends=0, result_timeout_s=2.0
    )
    client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
    outcomes = []
    for _ in range(10):  # 0.1 s: given up on
        t[0] += 0.01
        tool.poll()
        outcomes += client.poll()
    assert [o.outcome for o in outcomes] == [Outcome.NO_ACK]
    assert client.pending == 0 and not client.settled()  # the tool may still answer
    for _ in range(60):  # the tool acts at 0.3 s and is done at 0.5 s
        t[0] += 0.01
        tool.poll()
        client.poll()
    assert [s.result.name for s in client.late_statuses][-1] == "EXTRACTED"
    assert client.settled()
    tool.close()
    client.close()
    a.shutdown()
    b.shutdown()


# ------------------------------------------------------------------ the companion's pieces


def test_the_held_clock_never_runs_ahead_of_the_newest_stamp():
    wall = _Wall()
    clock = VehicleClock(20.0, fixed=True, wall=wall)
    clock.observe(1.0, wall=0.0)
    wall.t = 0.1
    assert clock.now() == pytest.approx(3.0)  # extrapolated at 20 x
    clock.hold()
    wall.t = 0.2
    assert clock.now() == pytest.approx(3.0)  # never backwards, never ahead
    clock.observe(3.5, wall=0.2)
    wall.t = 5.0
    assert clock.now() == pytest.approx(3.5)


def test_the_companion_reports_whole_steps_and_notices_a_simulator_that_runs_free():
    from mission.run.lockstep import LockstepPeer

    sent: list = []
    peer = LockstepPeer(wall=_Wall())
    peer.observed(40)
    peer.report(sent.append, 0)
    assert sent == []  # no advert: a real autopilot, nothing is ever sent
    peer.on_advert(0.06)
    peer.report(sent.append, 0)
    assert [(m.time_boot_ms, m.value) for m in sent] == [(40, 0)]
    peer.on_sync(60, 5, None)
    assert peer.step_done and peer.handled_ms == 60 and not peer.mid_step
    assert not peer.handled() and peer.mid_step  # a message of the next step
    peer.on_sync(40, 5, None)  # a stale repeat changes nothing
    assert peer.handled_ms == 60 and peer.mid_step
    peer.on_sync(80, 5, None)
    assert not any(peer.handled() for _ in range(300))
    assert peer.handled() and not peer.synced  # 301 messages, no sync: it runs free
    peer.detach(sent.append)
    assert sent[-1].value == lockstep.DETACH and not peer.active


def test_late_triggers_and_deadlines():
    lag = LagMonitor()
    assert lag.trigger_late_s(0.30, 0.6, 0.2) == 0.0  # 0.3 m to go: in time
    assert lag.trigger_late_s(0.03, 0.6, 0.2) == pytest.approx(0.05)  # 6 cm needed, 3 to go
    assert lag.stats.late_triggers == 1
    assert lag.handled(1.0, 1.25) == pytest.approx(0.25) and lag.stats.over_100ms == 1
    v, wall = [0.0], _Wall()
    d = Deadline(lambda: v[0], 1.0, 30.0, wall=wall)
    wall.t = 29.0
    assert not d.expired()  # a slow vehicle clock is not a timeout ...
    v[0] = 1.0
    assert d.expired()
    d = Deadline(lambda: 0.0, 1.0, 30.0, wall=wall)
    wall.t = 60.0
    assert d.expired()  # ... but a dead one is, after the safety net


# ------------------------------------------------------------------ the property


def _plan(tmp: Path, n: int = 4) -> Path:
    frame = EnuFrame(Origin(45.8, 15.96, 0.0))
    x = 2.0 + 2.5 * np.arange(n)
    y = 0.15 * np.sin(np.arange(n))
    lat, lon, _ = frame.to_geodetic(x, y)
    survey = tmp / "survey.csv"
    survey.write_text(
        "id,lat,lon,sigma\n" + "".join(f"W{i},{lat[i]:.9f},{lon[i]:.9f},0.02\n" for i in range(n))
    )
    plan = tmp / "plan.json"
    assert mission(["plan", str(survey), "--planner", "graph", "-o", str(plan), "-q"]) == 0
    return plan


def _closed_loop(plan: Path, log: Path) -> dict:
    argv = sim_argv(
        plan, 20, "--exit-when-done", "--wait-for-companion", "--seed", "4",
        "--epoch", f"{EPOCH:.0f}", "--duration", "600",
    )  # fmt: skip
    with running_sim(argv, cwd=ROOT) as sim:
        run = subprocess.run(
            [sys.executable, "-m", "mission", "run", sim.addresses["mavlink"], "--plan",
             str(plan), "--can", sim.addresses["can"], "--log", str(log), "--json"],
            cwd=ROOT, capture_output=True, text=True, timeout=150,
        )  # fmt: skip
        assert run.returncode == 0, run.stderr
        sim.proc.wait(timeout=60)
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    rl = read_run_log(log)
    first = rl.triggers["attempt"] == 1
    triggers = sorted(
        zip(
            rl.triggers["weed_index"][first].tolist(),
            (rl.triggers.t[first] - EPOCH).tolist(),
            strict=True,
        )
    )
    return {
        "summary": summary,
        "extracted": sorted(sim.stopped["tool"]["extracted_weeds"]),
        "triggers": triggers,
        "lockstep": sim.stopped["lockstep"],
    }


@pytest.mark.slow
def test_a_seeded_run_is_the_same_on_an_idle_and_on_a_loaded_machine(tmp_path):
    plan = _plan(tmp_path)
    idle = _closed_loop(plan, tmp_path / "idle.mcap")
    with cpu_hogs(2):
        loaded = _closed_loop(plan, tmp_path / "loaded.mcap")
    for r in (idle, loaded):
        assert r["summary"]["lockstep"] and r["lockstep"]["releases"] == 0
        assert r["summary"]["late_triggers"] == 0
    assert idle["extracted"] == loaded["extracted"]
    assert len(idle["extracted"]) >= 3  # 4 planned; RTK noise may cost one
    assert [w for w, _ in idle["triggers"]] == [w for w, _ in loaded["triggers"]]
    ta = np.array([t for _, t in idle["triggers"]])
    tb = np.array([t for _, t in loaded["triggers"]])
    assert np.abs(ta - tb).max() <= 0.02 + 1e-6, (idle["triggers"], loaded["triggers"])
