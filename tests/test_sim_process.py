"""`mission sim` as a process: a pymavlink ground station arms, uploads, drives it in AUTO."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from _peer_clock import PeerClock

from geodesy import TopocentricFrame
from link.can.bus import open_bus
from link.can.tool_client import ToolClient
from link.mavlink import mavutil
from link.mavlink.connection import MavLink
from link.mavlink.errors import TransferError
from link.mavlink.items import Cmd, Frame, MissionItem, MissionResult
from link.mavlink.mission_client import MissionClient

mavlink = mavutil.mavlink
ROOT = Path(__file__).resolve().parents[1]
SQUARE = [(8.0, 0.0), (8.0, 8.0), (0.0, 8.0), (0.0, 0.0)]


READY_TIMEOUT_S = 120.0  # interpreter start + imports (+ loading a plan), on a loaded machine


def read_line(proc: subprocess.Popen, timeout_s: float) -> str:
    """One line of ``proc``'s stdout, or what arrived of it by ``timeout_s``; never blocks longer.

    Reads the pipe's file descriptor a byte at a time (select + os.read), so neither a child
    that stalls before printing nor one that prints half a line can hang the test, and nothing
    after the line is consumed (``communicate`` still gets the rest).
    """
    fd = proc.stdout.fileno()
    end = time.monotonic() + timeout_s
    data = b""
    while not data.endswith(b"\n"):
        left = end - time.monotonic()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            break
        byte = os.read(fd, 1)
        if not byte:  # EOF: the child exited
            break
        data += byte
    return data.decode(errors="replace")


def start_sim(*args: str) -> tuple[subprocess.Popen, dict[str, str]]:
    # stderr goes to a file: a pipe that nobody reads can fill up and stall the child
    err = tempfile.TemporaryFile()
    proc = subprocess.Popen(
        [sys.executable, "-m", "mission", "sim", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=err,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    line = read_line(proc, READY_TIMEOUT_S)
    if not line.startswith("READY"):
        stop(proc)
        with err:
            err.seek(0)
            raise AssertionError(
                f"no READY line within {READY_TIMEOUT_S:g} s: {line!r} "
                f"{err.read().decode(errors='replace')}"
            )
    proc.stderr_file = err  # type: ignore[attr-defined]  # closed by stop()
    fields = dict(w.split("=", 1) for w in line.split()[1:])
    return proc, fields


def stop(proc: subprocess.Popen) -> tuple[int, str]:
    """SIGTERM, then kill: the process never outlives the test."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate(timeout=5)
    err = getattr(proc, "stderr_file", None)
    if err is not None:
        err.close()
    return proc.returncode, out


def test_read_line_gives_up_on_a_child_that_stalls_mid_line() -> None:
    """The READY wait is bounded: a child that prints half a line and hangs costs the timeout."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; sys.stdout.write('REA'); sys.stdout.flush(); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        t0 = time.monotonic()
        assert read_line(proc, 1.0) == "REA"
        assert time.monotonic() - t0 < 30.0  # a blocking read would wait for the child's exit
    finally:
        stop(proc)


def waypoint(frame: TopocentricFrame, seq: int, x: float, y: float) -> MissionItem:
    lat, lon, _ = frame.to_geodetic(x, y)
    return MissionItem(
        seq=seq,
        command=Cmd.NAV_WAYPOINT,
        frame=Frame.GLOBAL_RELATIVE_ALT,
        x=int(round(float(lat) * 1e7)),
        y=int(round(float(lon) * 1e7)),
    )


def command(target, cmd: int, *params: float):
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    return mavlink.MAVLink_command_long_message(target.system, target.component, cmd, 0, *p)


def wait_ack(link: MavLink, cmd: int, deadline: float) -> int:
    while time.monotonic() < deadline:
        m = link.recv(0.2)
        if m is not None and m.get_type() == "COMMAND_ACK" and m.command == cmd:
            return int(m.result)
    raise AssertionError(f"no COMMAND_ACK for {cmd}")


def test_ground_station_drives_a_square_at_speedup_20() -> None:
    proc, fields = start_sim(
        "--origin",
        "45,7",
        "--start-lat",
        "45",
        "--start-lon",
        "7",
        "--start-heading",
        "90",
        "--mavlink",
        "udpin:127.0.0.1:0",
        "--speedup",
        "20",
        "--capacity",
        "5",
        "--duration",
        "600",
    )
    try:
        link = MavLink(fields["mavlink"])
        target = link.wait_heartbeat(10.0)
        assert target.is_ardupilot and target.vehicle_type == mavlink.MAV_TYPE_GROUND_ROVER
        frame = TopocentricFrame(45.0, 7.0)
        items = [waypoint(frame, 0, 0, 0)] + [
            waypoint(frame, i + 1, *p) for i, p in enumerate(SQUARE)
        ]
        client = MissionClient(link, target, progress=False)
        with pytest.raises(TransferError) as exc:  # --capacity 5 holds home + 4 waypoints
            client.upload([*items, waypoint(frame, 5, 1, 1)])
        assert exc.value.result == MissionResult.NO_SPACE and exc.value.capacity == 5
        client.upload(items)
        deadline = time.monotonic() + 30.0
        link.send(command(target, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        assert wait_ack(link, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, deadline) == 0
        link.send(
            command(
                target, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10
            )
        )
        assert wait_ack(link, mavlink.MAV_CMD_DO_SET_MODE, deadline) == 0
        currents, reached, clock = [], [], []
        while time.monotonic() < deadline and reached != [1, 2, 3, 4]:
            m = link.recv(0.2)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "MISSION_CURRENT" and (not currents or currents[-1] != m.seq):
                currents.append(int(m.seq))
            elif kind == "MISSION_ITEM_REACHED":
                reached.append(int(m.seq))
            elif kind == "SYSTEM_TIME":
                clock.append((m.time_boot_ms / 1000.0, time.monotonic()))
            elif kind == "HEARTBEAT" and reached:
                assert m.custom_mode == 10 and m.base_mode & 128  # AUTO, armed
        assert reached == [1, 2, 3, 4]
        assert currents[-4:] == [1, 2, 3, 4]
        (s0, w0), (s1, w1) = clock[0], clock[-1]
        assert s1 - s0 > 20.0  # the square takes ~40 simulated seconds
        assert (s1 - s0) / (w1 - w0) < 20.0 * 1.5  # never faster than asked
        link.close()
    finally:
        rc, out = stop(proc)
    assert rc == 0
    stopped = json.loads(out.split("STOPPED ", 1)[1])
    assert stopped["reached"] == 4
    # x 20 where the machine keeps up; on a busy one the clock slips instead of racing to
    # catch up (link/sim/clock.py), and says how much: what ran plus what slipped is the
    # asked pace (loosely: the wall stamps are this test's, taken as it reads)
    assert (s1 - s0) + stopped["slipped_s"] > 20.0 * (w1 - w0) / 2


@pytest.mark.slow
def test_plan_mission_runs_to_completion_with_the_tool_on_can(tmp_path: Path) -> None:
    from mission.geo import EnuFrame
    from mission.mission_items import plan_mission_items
    from mission.planfile import load_plan, plan_origin

    plan_file = tmp_path / "plan.json"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "mission",
            "plan",
            "tests/data/survey_latlon.csv",
            "-o",
            str(plan_file),
        ],
        cwd=ROOT,
        check=True,
        capture_output=True,
        timeout=60,
    )
    plan = load_plan(plan_file)
    items = plan_mission_items(plan, ardupilot=True)
    proc, fields = start_sim(
        "--plan",
        str(plan_file),
        "--mavlink",
        "udpin:127.0.0.1:0",
        "--can",
        "slcan-server:127.0.0.1:0",
        "--speedup",
        "40",
        "--exit-when-done",
        "--duration",
        "1000",
    )
    try:
        assert fields["can"].startswith("slcan:socket://127.0.0.1:")
        link = MavLink(fields["mavlink"])
        target = link.wait_heartbeat(10.0)
        MissionClient(link, target, progress=False).upload(items)
        link.send(command(target, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        link.send(command(target, mavlink.MAV_CMD_MISSION_START))
        # The companion's side of the clock convention: CAN timers on the sim's clock.
        peer = PeerClock()
        bus = open_bus(fields["can"])
        tool = ToolClient(bus, [w.id for w in plan.weeds], clock=peer.now)
        last, alive, done = None, 0, False
        deadline = time.monotonic() + 40.0
        try:
            while not done and proc.poll() is None and time.monotonic() < deadline:
                m = link.recv(0.02)
                if m is not None and hasattr(m, "time_boot_ms"):
                    peer.observe(m.time_boot_ms)
                if m is not None and m.get_type() == "GLOBAL_POSITION_INT":
                    last = m
                if m is not None and m.get_type() == "STATUSTEXT":
                    done = "Mission Complete" in str(m.text)
                if peer.synced:
                    tool.poll()
                    alive += tool.tool_alive()
        finally:  # leave the CAN link before the sim exits by itself
            tool.close()
            bus.shutdown()
        assert done, "the sim did not finish the mission in time"
        proc.wait(timeout=20)  # --exit-when-done: at least one wall second later
        assert proc.returncode == 0
        assert alive > 0  # tool heartbeats crossed SLCAN-over-TCP and were fresh in sim time
        rate = peer.estimated_rate()
        end = EnuFrame(plan_origin(plan))
        x, y, _ = end.to_enu(last.lat / 1e7, last.lon / 1e7)
        wx, wy = plan.waypoints[-1].x, plan.waypoints[-1].y
        assert abs(float(x) - wx) < 0.2 and abs(float(y) - wy) < 0.2
        link.close()
    finally:
        rc, out = stop(proc)
    summary = json.loads(out.split("STOPPED ", 1)[1])
    assert summary["reason"] == "mission complete"
    # the peer follows the sim's clock: 40 x, or slower where a loaded machine made it slip
    sim_t, slipped = summary["sim_time_s"], summary["slipped_s"]
    assert rate == pytest.approx(40.0 * sim_t / (sim_t + slipped), rel=0.7)
    nav = sum(1 for it in items[1:] if it.command == Cmd.NAV_WAYPOINT)
    assert summary["reached"] == nav
