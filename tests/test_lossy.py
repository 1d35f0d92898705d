"""The UDP link emulator, and mission transfers across it with loss, duplicates, reordering."""

from __future__ import annotations

import socket
import time

import pytest

from link.lossy import LinkProfile, LossyProxy
from link.mavlink.connection import MavLink
from link.mavlink.items import Cmd, MissionItem, MissionResult
from link.mavlink.mission_client import MissionClient
from link.mavlink.mission_server import ServerConfig, ServerRunner


def test_serial_bottleneck_queues_frames_and_adds_latency():
    p = LinkProfile(baud=57600, latency_s=0.005)
    with LossyProxy(("127.0.0.1", 9), up=p) as proxy:
        proxy.stop()  # schedule by hand, no traffic
        proxy._queue.clear()
        proxy._schedule("up", b"x" * 576, now=10.0)
        proxy._schedule("up", b"y" * 576, now=10.0)
        times = sorted(t for t, *_ in proxy._queue)
    air = 576 * 10 / 57600
    assert times == pytest.approx([10.0 + air + 0.005, 10.0 + 2 * air + 0.005])


def test_same_seed_same_fate():
    prof = LinkProfile(loss=0.3, duplicate=0.2, reorder=0.2)
    fates = []
    for _ in range(2):
        proxy = LossyProxy(("127.0.0.1", 9), up=prof, seed=42)
        for i in range(500):
            proxy._schedule("up", bytes([i % 256]) * 20, now=float(i))
        fates.append((proxy.stats.up, sorted(proxy._queue)))
        proxy.stop()
    assert fates[0] == fates[1]
    st = fates[0][0]
    assert 100 < st.lost < 200 and st.duplicated > 50 and st.reordered > 50


def test_invalid_profiles_are_refused():
    with pytest.raises(ValueError):
        LinkProfile(loss=1.5)
    with pytest.raises(ValueError):
        LinkProfile(baud=0)


def test_forwards_both_ways_and_stops_by_itself():
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as ground,
    ):
        vehicle.bind(("127.0.0.1", 0))
        vehicle.settimeout(2.0)
        ground.settimeout(2.0)
        proxy = LossyProxy(vehicle.getsockname(), lifetime_s=1.0).start()
        ground.sendto(b"ping", ("127.0.0.1", proxy.port))
        data, addr = vehicle.recvfrom(100)
        vehicle.sendto(b"pong", addr)
        assert data == b"ping" and ground.recvfrom(100)[0] == b"pong"
        deadline = time.monotonic() + 3.0
        while proxy._thread.is_alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not proxy._thread.is_alive()
        proxy.stop()


def _watch_requests(link):
    """Wrap ``link``: the items sent that the vehicle had not asked for (the client's repeats
    after a timeout, mavlink.io: the item asked for last and the next, whose request may be
    the lost message)."""
    requested: set[int] = set()
    unrequested: list[int] = []
    recv, send = link.recv, link.send

    def watched_recv(timeout_s):
        msg = recv(timeout_s)
        if msg is not None and msg.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            requested.add(int(msg.seq))
        return msg

    def watched_send(msg):
        if msg.get_type() == "MISSION_ITEM_INT" and int(msg.seq) not in requested:
            unrequested.append(int(msg.seq))
        send(msg)

    link.recv, link.send = watched_recv, watched_send
    return unrequested


def _watch_acks(runner):
    """The MISSION_ACK results the vehicle sends, in order."""
    handle, results = runner.server.handle, []

    def watched(msg, now):
        out = handle(msg, now)
        results.extend(int(m.type) for m in out if m.get_type() == "MISSION_ACK")
        return out

    runner.server.handle = watched
    return results


def _watch_last_item(link, last: int, acks: list[int]) -> list[int]:
    """Wrap ``link.send``: how many ACKs the vehicle had sent when item ``last`` first went out
    (after it, a lost final ACK makes the client repeat that item, which ArduPilot answers
    with ERROR: documented, not a failure)."""
    mark: list[int] = []
    send = link.send

    def watched_send(msg):
        if not mark and msg.get_type() == "MISSION_ITEM_INT" and int(msg.seq) == last:
            mark.append(len(acks))
        send(msg)

    link.send = watched_send
    return mark


@pytest.mark.parametrize(("flavour", "seed"), [("ardupilot", 7), ("px4", 7), ("ardupilot", 1)])
def test_upload_survives_loss_duplicates_and_reordering(flavour, seed):
    prof = LinkProfile(loss=0.1, duplicate=0.1, reorder=0.2, reorder_delay_s=0.01, latency_s=0.001)
    mission = [
        MissionItem(i, Cmd.NAV_WAYPOINT, x=450000000 + i, y=70000000 + 3 * i) for i in range(100)
    ]
    with (
        ServerRunner(ServerConfig(flavour=flavour, request_timeout_s=0.1)) as vehicle,
        LossyProxy(("127.0.0.1", vehicle.port), up=prof, down=prof, seed=seed) as proxy,
    ):
        acks = _watch_acks(vehicle)
        with MavLink(proxy.address) as link:
            target = link.wait_heartbeat(5.0)
            unrequested = _watch_requests(link)
            last_sent = _watch_last_item(link, len(mission) - 1, acks)
            client = MissionClient(link, target, progress=False, timeout_s=10.0)
            stats = client.upload(mission)
            uploaded = len(acks)
            assert client.verify(mission) == []
        # Losses were repaired by the client's repeats; no ERROR before the last item went out
        # (after it, ERROR is ArduPilot's answer to our repeat when its ACCEPTED was lost), the
        # vehicle accepted, and the repeats stay few.
        assert stats.retransmissions > 0 and 0 < len(unrequested) < len(mission)
        assert MissionResult.ERROR not in acks[: last_sent[0]]
        assert MissionResult.ACCEPTED in acks[last_sent[0] : uploaded]
        assert proxy.stats.up.lost > 0 and proxy.stats.down.duplicated > 0
        assert proxy.stats.up.reordered > 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ardupilot_timing_with_jitter_and_no_loss(seed):
    """The reviewer's case: ArduPilot's own 1 s re-request, 0-30 ms jitter, no loss."""
    prof = LinkProfile(latency_s=0.005, jitter_s=0.03)
    mission = [MissionItem(i, Cmd.NAV_WAYPOINT, x=450000000 + i, y=70000000 + i) for i in range(60)]
    with (
        ServerRunner(ServerConfig(flavour="ardupilot")) as vehicle,
        LossyProxy(("127.0.0.1", vehicle.port), up=prof, down=prof, seed=seed) as proxy,
    ):
        acks = _watch_acks(vehicle)
        with MavLink(proxy.address) as link:
            target = link.wait_heartbeat(5.0)
            unrequested = _watch_requests(link)
            MissionClient(link, target, progress=False, timeout_s=10.0).upload(mission)
    assert [i.x for i in vehicle.server.items()[1:]] == [i.x for i in mission[1:]]
    assert proxy.stats.up.lost == 0
    # A repeat after a spurious timeout (a late request) is answered at most with
    # INVALID_SEQUENCE, never ERROR; the vehicle never had to ask twice.
    assert set(acks) <= {MissionResult.ACCEPTED, MissionResult.INVALID_SEQUENCE}
    assert acks[-1] == MissionResult.ACCEPTED and vehicle.server.stats.rerequests == 0
    assert len(unrequested) <= len(mission) // 4


def test_rtt_step_mid_upload_rto_follows():
    """The round trip grows from 5 to 60 ms mid-upload: the backed-off RTO must hold until a
    clean sample (RFC 6298 5.7), so SRTT follows and repeats stay few; clearing the backoff on
    answers to repeats kept the RTO below the round trip and repeated every item."""
    fast = LinkProfile(latency_s=0.0025)
    slow = LinkProfile(latency_s=0.03)
    n, step = 150, 40
    mission = [MissionItem(i, Cmd.NAV_WAYPOINT, x=450000000 + i, y=70000000 + i) for i in range(n)]
    with (
        ServerRunner(ServerConfig(flavour="ardupilot")) as vehicle,
        LossyProxy(("127.0.0.1", vehicle.port), up=fast, down=fast) as proxy,
    ):
        with MavLink(proxy.address) as link:
            target = link.wait_heartbeat(5.0)
            recv = link.recv

            def stepping_recv(timeout_s):
                msg = recv(timeout_s)
                if msg is not None and msg.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
                    if int(msg.seq) == step:
                        proxy.profiles.update(up=slow, down=slow)
                return msg

            link.recv = stepping_recv
            client = MissionClient(link, target, progress=False, timeout_s=10.0)
            stats = client.upload(mission)
    assert [i.x for i in vehicle.server.items()[1:]] == [i.x for i in mission[1:]]
    assert stats.srtt_s is not None and stats.srtt_s > 0.045
    assert stats.retransmissions <= 20, stats
