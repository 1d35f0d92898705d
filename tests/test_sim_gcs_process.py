"""`mission sim` as a process against hostile or careless ground stations: signing, a NaN
command parameter, a flood of UDP garbage; and the threaded mission server's start()."""

from __future__ import annotations

import math
import random
import socket
import sys
import time
from pathlib import Path

import pytest

from geodesy import TopocentricFrame
from link.mavlink import mavutil
from link.mavlink.connection import MavLink
from link.mavlink.errors import LinkError
from link.mavlink.items import Cmd, MissionItem
from link.mavlink.mission_client import MissionClient
from link.mavlink.mission_server import ServerConfig, ServerRunner
from link.mavlink.signing import SigningKey
from mission.simproc import running_sim

mavlink = mavutil.mavlink
ROOT = Path(__file__).resolve().parents[1]
KEY = "weed mission test key"


def sim_argv(*extra: str, speedup: float = 5.0) -> list[str]:
    return [
        sys.executable, "-m", "mission", "sim", "--origin", "45,7", "--start-lat", "45",
        "--start-lon", "7", "--mavlink", "udpin:127.0.0.1:0", "--speedup", f"{speedup:g}",
        "--duration", "900", *extra,
    ]  # fmt: skip


def arm(target=None, p1: float = 1.0):
    sysid, comp = (target.system, target.component) if target else (1, 1)
    return mavlink.MAVLink_command_long_message(sysid, comp, 400, 0, p1, 0, 0, 0, 0, 0, 0)


def ack_for(link, cmd: int, timeout_s: float):
    """The COMMAND_ACK for ``cmd`` on a MavLink or a raw pymavlink connection, or None."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if isinstance(link, MavLink):
            m = link.recv(0.1)
        else:
            m = link.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
        if m is not None and m.get_type() == "COMMAND_ACK" and m.command == cmd:
            return m
    return None


def drain(link: MavLink, timeout_s: float = 5.0) -> None:
    """Read what is queued (a socket left unread overflows and drops the answers we await);
    none of it may be an answer to an ARM."""
    end = time.monotonic() + timeout_s
    for _ in range(100_000):
        m = link.recv(0.0)
        if m is None or time.monotonic() > end:
            return
        assert not (m.get_type() == "COMMAND_ACK" and m.command == 400), "an ARM was answered"


def armed_after_the_attack(link: MavLink, target, timeout_s: float = 20.0) -> bool:
    """Whether the rover is armed, as it answers *after* everything sent before this call.

    ``link`` asks for a HEARTBEAT (REQUEST_MESSAGE); the sim reads its one UDP socket in order,
    so the answer comes after it has handled every earlier datagram from any peer, and the sim
    sends everything to every peer: a COMMAND_ACK for an ARM before our ACK means the attack
    was answered. No wall-clock window decides it (the request is repeated if lost).
    """
    req = mavlink.MAVLink_command_long_message(
        target.system, target.component, 512, 0, 0, 0, 0, 0, 0, 0, 0
    )
    end, acked = time.monotonic() + timeout_s, False
    while time.monotonic() < end:
        drain(link)
        link.send(req)
        again = time.monotonic() + 2.0
        while time.monotonic() < min(again, end):
            m = link.recv(0.2)
            if m is None:
                continue
            if m.get_type() == "COMMAND_ACK":
                assert m.command != 400, "an ARM from the attack was answered"
                acked = acked or m.command == 512
            elif acked and m.get_type() == "HEARTBEAT" and m.autopilot == 3:
                return bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    raise AssertionError("no answer to REQUEST_MESSAGE(HEARTBEAT)")


@pytest.mark.slow
def test_signing_key_rejects_unsigned_and_wrongly_signed_commands() -> None:
    with running_sim(sim_argv("--signing-key", KEY), cwd=ROOT) as sim:
        addr = sim.addresses["mavlink"]
        right = MavLink(addr, signing_key=SigningKey.parse(KEY))
        wrong = MavLink(addr, signing_key=SigningKey.parse("not the key"))
        unsigned = mavutil.mavlink_connection(addr, source_system=254, source_component=190)
        try:
            target = right.wait_heartbeat(10.0)
            assert not armed_after_the_attack(right, target)
            with pytest.raises(LinkError, match="no valid signature"):
                wrong.wait_heartbeat(2.0)  # the sim signs: our key does not match
            wrong.send(arm(target))  # same ids as `right` (255/190): its ACK would reach right
            for _ in range(3):
                unsigned.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, 0, 0, 0, 0)
                unsigned.mav.send(arm(target))
            assert not armed_after_the_attack(right, target)
            right.send(arm(target))
            ack = ack_for(right, 400, 5.0)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
            assert armed_after_the_attack(right, target)
        finally:
            for link in (right, wrong, unsigned):
                link.close()
    st = sim.stopped
    assert st["bad_signatures"] >= 2, st  # wrong key: at least its HEARTBEAT and its ARM
    assert st["bad_frames"] - st["bad_signatures"] >= 6  # the unsigned HEARTBEATs and ARMs


def test_a_nan_command_parameter_is_refused_and_the_sim_goes_on() -> None:
    with running_sim(sim_argv(), cwd=ROOT) as sim:
        link = MavLink(sim.addresses["mavlink"])
        try:
            target = link.wait_heartbeat(10.0)
            link.send(arm(target, math.nan))
            ack = ack_for(link, 400, 5.0)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_DENIED
            link.send(arm(target))
            ack = ack_for(link, 400, 5.0)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
            assert sim.proc.poll() is None
        finally:
            link.close()
    assert sim.proc.returncode == 0 and sim.stopped["reason"] == "stopped"


def _status_kb(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise AssertionError(f"no {field} for {pid}")


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
def test_udp_garbage_costs_bounded_memory_and_the_sim_still_takes_an_upload() -> None:
    rng = random.Random(14)
    frame = TopocentricFrame(45.0, 7.0)

    def wp(seq, x, y):
        lat, lon, _ = frame.to_geodetic(x, y)
        return MissionItem.at(float(lat), float(lon), Cmd.NAV_WAYPOINT, seq=seq)

    items = [wp(0, 0, 0)] + [wp(i, 3.0 * i, 0.0) for i in range(1, 6)]
    with running_sim(sim_argv(), cwd=ROOT) as sim:
        link = MavLink(sim.addresses["mavlink"])
        blaster = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            target = link.wait_heartbeat(10.0)
            pid = sim.proc.pid
            base_kb = _status_kb(pid, "VmRSS")
            port = int(sim.addresses["mavlink"].rsplit(":", 1)[1])
            end, sent = time.monotonic() + 4.0, 0
            while time.monotonic() < end and sent < 200_000:
                n = rng.randint(1, 1400)
                junk = bytearray(rng.randbytes(n))
                for i in range(0, n, 97):  # frame starts with random lengths: bad-CRC frames
                    junk[i] = 0xFD
                blaster.sendto(bytes(junk), ("127.0.0.1", port))
                sent += 1
            assert sent > 1000
            MissionClient(link, target, progress=False).upload(items)  # still served
            peak_kb = _status_kb(pid, "VmHWM")
            # bounded (unbounded, 4 s of this grew it by ~50 MB; issue 14: 1 GB after 8 s).
            # The bound is wide on purpose: it catches growth with the flood, not allocator
            # noise; docs/sim.md says what was measured. How long the upload takes is not
            # asserted (a loaded machine is slower); that it completes is.
            assert peak_kb - base_kb < 20_000, (base_kb, peak_kb)
        finally:
            blaster.close()
            link.close()
    assert sim.stopped["bad_frames"] > 1000


def test_server_runner_started_then_used_as_a_context_manager() -> None:
    runner = ServerRunner(ServerConfig(flavour="ardupilot"), lifetime_s=20.0).start()
    with runner as again:  # used to raise "threads can only be started once"
        assert again is runner and runner.start() is runner
        link = MavLink(runner.address)
        try:
            assert link.wait_heartbeat(5.0).is_ardupilot
        finally:
            link.close()
    assert not runner._thread.is_alive()


@pytest.mark.slow
def test_rover_holds_when_the_companion_stops_talking() -> None:
    """The companion (system 255) uploads, arms and starts, then dies (no more heartbeats);
    an observer with another system id sees the rover in AUTO while the companion lives and
    in HOLD after it died. Only the order is checked here, with wide bounds: the exact time
    (FS_GCS_TIMEOUT + FS_TIMEOUT after the last heartbeat) is test_sim_gcs.py's, in process,
    where no machine's speed enters. The default FS_GCS_TIMEOUT (5 s x speed-up: 5 wall
    seconds) is kept, so a test process that stalls a few seconds does not trip it."""
    frame = TopocentricFrame(45.0, 7.0)
    lat, lon, _ = frame.to_geodetic(300.0, 0.0)
    items = [MissionItem.at(45.0, 7.0, seq=0), MissionItem.at(float(lat), float(lon), seq=1)]
    with running_sim(sim_argv(speedup=2.0), cwd=ROOT) as sim:
        addr = sim.addresses["mavlink"]
        companion = MavLink(addr)
        observer = mavutil.mavlink_connection(addr, source_system=250, source_component=190)
        # room for seconds of telemetry: a test process stalled on a loaded machine must not
        # lose the STATUSTEXT to a full socket buffer
        observer.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        try:
            target = companion.wait_heartbeat(10.0)
            MissionClient(companion, target, progress=False).upload(items)
            companion.send(arm(target))
            assert ack_for(companion, 400, 5.0).result == 0
            companion.send(mavlink.MAVLink_command_long_message(1, 1, 300, 0, 0, 0, 0, 0, 0, 0, 0))
            assert ack_for(companion, 300, 5.0).result == 0
            seen = {"t": 0.0, "modes": [], "texts": [], "hb": 0.0}

            def read_observer() -> None:  # everything queued: its readings stay current
                now = time.monotonic()
                if now >= seen["hb"]:  # a GCS's 1 Hz heartbeat: heard, so sent to (udp_timeout)
                    observer.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, 0, 0, 0, 0)
                    seen["hb"] = now + 1.0
                for _ in range(10_000):
                    m = observer.recv_match(blocking=False)
                    if m is None:
                        return
                    if m.get_type() == "SYSTEM_TIME":
                        seen["t"] = m.time_boot_ms / 1000.0
                    elif m.get_type() == "STATUSTEXT":
                        seen["texts"].append(m.text)
                    elif m.get_type() == "HEARTBEAT" and m.autopilot == 3:
                        seen["modes"].append((seen["t"], m.custom_mode))

            end = time.monotonic() + 4.0  # alive: 8 simulated seconds, no failsafe
            while time.monotonic() < end:
                companion.recv(0.02)  # keeps its 1 Hz heartbeat going
                read_observer()
            alive = list(seen["modes"])
            assert alive and {m for _, m in alive} == {10}, alive  # AUTO while it talks
            assert "GCS Failsafe" not in seen["texts"]
            companion.close()  # kill -9: the heartbeat stops
            died_at = seen["t"]
            end = time.monotonic() + 120.0  # bounds the test only: HOLD is due ~6 s after
            held: list[float] = []
            while not held and time.monotonic() < end:
                time.sleep(0.05)
                read_observer()
                held = [t for t, mode in seen["modes"] if mode == 4]
            assert held, ("the rover kept driving", died_at, seen["t"], seen["modes"][-5:])
            assert "GCS Failsafe" in seen["texts"]
            # then HOLD, and not at once: due ~9.5-11.5 simulated seconds after died_at (the
            # last heartbeat was up to 2 before it); only a test process stalled ~5 wall
            # seconds just before close() could bring it under 2
            assert held[0] > died_at + 2.0, (died_at, held[0])
        finally:
            companion.close()
            observer.close()
