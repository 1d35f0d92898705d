"""MissionClient against the ServerRunner over 127.0.0.1 (ephemeral ports), both flavours."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from link.mavlink.connection import MavLink, parse_connection
from link.mavlink.errors import LinkError, TransferError
from link.mavlink.items import (
    RESULT_MESSAGES,
    Cmd,
    MissionItem,
    MissionResult,
    MissionType,
    describe_result,
)
from link.mavlink.mission_client import MissionClient, RttEstimator
from link.mavlink.mission_server import ServerConfig, ServerRunner

FLAVOURS = ["ardupilot", "px4"]


def items(n, mtype=MissionType.MISSION):
    return [
        MissionItem(i, Cmd.NAV_WAYPOINT, x=450000000 + i, y=70000000 - i, mission_type=mtype)
        for i in range(n)
    ]


def connect(address, **kw):
    link = MavLink(address, **kw)
    target = link.wait_heartbeat(5.0)
    return link, MissionClient(link, target, progress=False, timeout_s=5.0)


@pytest.fixture(params=FLAVOURS)
def vehicle(request):
    with ServerRunner(ServerConfig(flavour=request.param, capacity=500)) as runner:
        yield runner


def test_upload_download_verify_and_clear(vehicle):
    link, client = connect(vehicle.address)
    with link:
        ardupilot = vehicle.server.config.flavour == "ardupilot"
        assert client.target.is_ardupilot == ardupilot
        mission = items(120)
        stats = client.upload(mission)
        assert (stats.legacy_requests > 0) == ardupilot
        assert client.verify(mission) == []
        got = client.download()
        assert len(got) == 120
        if ardupilot:
            assert got[0].x == 0  # the vehicle's home, compared by kind only
            assert got[1:] == [i.wire() for i in mission[1:]]
        else:
            assert got == [i.wire() for i in mission]
        client.clear()
        assert len(client.download()) == (1 if ardupilot else 0)


def test_fence_upload_is_separate_from_mission(vehicle):
    link, client = connect(vehicle.address)
    with link:
        client.upload(items(5))
        fence = items(4, MissionType.FENCE)
        client.upload(fence, MissionType.FENCE)
        assert client.verify(fence, MissionType.FENCE) == []
        assert len(client.download()) == 5


def test_verify_reports_a_changed_item(vehicle):
    link, client = connect(vehicle.address)
    with link:
        mission = items(10)
        client.upload(mission)
        changed = list(mission)
        changed[4] = MissionItem(4, Cmd.NAV_WAYPOINT, x=1, y=2)
        diffs = client.verify(changed)
        assert len(diffs) == 1 and diffs[0].startswith("item 4")


def test_slice_upload_and_set_current(vehicle):
    link, client = connect(vehicle.address)
    with link:
        mission = items(30)
        home = mission[0] if client.target.is_ardupilot else None
        client.upload_slice(mission, 10, 20, home=home)
        got = client.download()
        offset = 1 if home is not None else 0
        assert len(got) == 10 + offset
        assert got[offset].x == mission[10].x and got[-1].x == mission[19].x
        client.set_current(3)
        assert vehicle.server.current == 3


def test_no_space_names_the_capacity():
    with ServerRunner(ServerConfig(flavour="ardupilot", capacity=50)) as runner:
        link, client = connect(runner.address)
        with link, pytest.raises(TransferError) as err:
            client.upload(items(51))
    assert err.value.result == MissionResult.NO_SPACE
    assert err.value.capacity == 50 and "at most 50 items" in str(err.value)


@pytest.mark.parametrize("code", [c for c in MissionResult if c != MissionResult.ACCEPTED])
def test_every_result_code_becomes_a_clear_error(code):
    cfg = ServerConfig(flavour="px4", item_check=lambda it: code if it.seq == 3 else 0)
    with ServerRunner(cfg) as runner:
        link, client = connect(runner.address)
        with link, pytest.raises(TransferError) as err:
            client.upload(items(6))
    assert err.value.result == code
    assert f"MAV_MISSION_{code.name}" in str(err.value)
    assert RESULT_MESSAGES[code] in str(err.value)


def test_result_messages_are_distinct():
    assert len(set(RESULT_MESSAGES.values())) == len(MissionResult)
    assert "unknown" in describe_result(99)


def test_concurrent_uploader_is_denied():
    with ServerRunner(ServerConfig()) as runner:
        other, _ = connect(runner.address, source_system=250)
        with other:
            from link.mavlink import mavutil

            other.send(mavutil.mavlink.MAVLink_mission_count_message(1, 1, 10, 0))
            deadline = time.monotonic() + 2
            while not runner.server.upload_in_progress and time.monotonic() < deadline:
                other.recv(0.01)
            link, client = connect(runner.address)
            with link, pytest.raises(TransferError) as err:
                client.upload(items(3))
    assert err.value.result == MissionResult.DENIED


def test_silent_vehicle_fails_after_the_configured_retries():
    with ServerRunner(ServerConfig()) as runner:
        seen = []
        runner.server.handle = lambda msg, now: seen.append(msg.get_type()) or []  # never answers
        link = MavLink(runner.address)
        with link:
            target = link.wait_heartbeat(5.0)
            client = MissionClient(
                link,
                target,
                retries=3,
                timeout_s=30.0,
                progress=False,
                rtt=RttEstimator(initial_s=0.05, min_s=0.02, max_s=0.2),
            )
            with pytest.raises(TransferError, match="after 3 retries"):
                client.upload(items(3))
            deadline = time.monotonic() + 2.0
            while seen.count("MISSION_COUNT") < 4 and time.monotonic() < deadline:
                time.sleep(0.01)
    assert seen.count("MISSION_COUNT") == 4  # the first and 3 retries, no more
    assert "MISSION_ITEM_INT" not in seen


def _drop_first(runner, pred):
    """Make the server lose the first message it sends that ``pred`` picks."""
    handle, dropped = runner.server.handle, []

    def lossy(msg, now):
        out = handle(msg, now)
        for m in out:
            if not dropped and pred(m):
                dropped.append(m)
        return [m for m in out if not dropped or m is not dropped[0]]

    runner.server.handle = lossy
    return dropped


def _watch_incoming(runner) -> list[str]:
    """The types of the messages the server receives, in order."""
    handle, seen = runner.server.handle, []

    def watched(msg, now):
        seen.append(msg.get_type())
        return handle(msg, now)

    runner.server.handle = watched
    return seen


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_lost_final_ack_is_confirmed_not_failed(flavour):
    with ServerRunner(ServerConfig(flavour=flavour)) as runner:
        dropped = _drop_first(runner, lambda m: m.get_type() == "MISSION_ACK" and m.type == 0)
        seen = _watch_incoming(runner)
        link, client = connect(runner.address)
        with link:
            client.rtt = RttEstimator(initial_s=0.05, min_s=0.02, max_s=0.2)
            mission = items(8)
            client.upload(mission)
            during_upload = list(seen)
            assert dropped and runner.server.stats.uploads_completed == 1
            assert client.verify(mission) == []
    if flavour == "px4":
        # PX4 is never probed (MISSION_REQUEST_LIST could end its upload early): the repeated
        # last item gets its ACK again.
        assert "MISSION_REQUEST_LIST" not in during_upload
        assert during_upload.count("MISSION_ITEM_INT") > len(mission)


@pytest.mark.parametrize("flavour", FLAVOURS)
def test_download_ignores_stale_errors_and_other_mission_types(flavour):
    """Two stale ERRORs (ArduPilot answers each late item of a finished upload) and a refusal
    for another mission type, all before the first item: the download still succeeds."""
    with ServerRunner(ServerConfig(flavour=flavour)) as runner:
        handle, injected = runner.server.handle, []

        def stale(msg, now):
            out = handle(msg, now)
            if msg.get_type() == "MISSION_REQUEST_INT" and int(msg.seq) == 0 and not injected:
                sender = (msg.get_srcSystem(), msg.get_srcComponent())
                injected.append(
                    [
                        runner.server._ack(sender, MissionResult.DENIED, MissionType.FENCE),
                        runner.server._ack(sender, MissionResult.ERROR, MissionType.MISSION),
                        runner.server._ack(sender, MissionResult.ERROR, MissionType.MISSION),
                    ]
                )
                return injected[0] + out
            return out

        link, client = connect(runner.address)
        with link:
            client.rtt = RttEstimator(initial_s=0.05, min_s=0.02, max_s=0.2)
            mission = items(4)
            client.upload(mission)
            runner.server.handle = stale
            got = client.download()
        assert injected and len(got) == len(mission)


def test_lost_request_is_repaired_by_the_client():
    """The request for item 2 is lost: on its timeout the client sends item 1 again and item 2
    (whose request may be what was lost), before ArduPilot's own 1 s re-request."""
    with ServerRunner(ServerConfig(flavour="ardupilot")) as runner:
        dropped = _drop_first(runner, lambda m: m.get_type() == "MISSION_REQUEST" and m.seq == 2)
        acks = []
        handle = runner.server.handle

        def watched(msg, now):
            out = handle(msg, now)
            acks.extend(int(m.type) for m in out if m.get_type() == "MISSION_ACK")
            return out

        runner.server.handle = watched
        link, client = connect(runner.address)
        with link:
            client.rtt = RttEstimator(initial_s=0.05, min_s=0.02, max_s=0.2)
            mission = items(5)
            t0 = time.monotonic()
            stats = client.upload(mission)
            took = time.monotonic() - t0
            assert dropped and client.verify(mission) == []
        # Repaired before ArduPilot's 1 s re-request (waiting for it is the old behaviour, which
        # rerequests == 0 catches); the time bound only leaves a loaded machine room.
        assert runner.server.stats.rerequests == 0 and took < 2.0
        assert stats.retransmissions >= 1
        # Item 1 again: INVALID_SEQUENCE (recoverable, the upload goes on); never ERROR.
        assert acks[:2] == [MissionResult.INVALID_SEQUENCE, MissionResult.ACCEPTED]


def test_re_requests_without_progress_hit_the_no_progress_timeout():
    """The vehicle keeps asking for item 5, which never reaches it: asking again is not
    progress, so the upload fails after timeout_s, not when the vehicle gives up."""
    with ServerRunner(ServerConfig(flavour="px4", transfer_timeout_s=60.0)) as runner:
        handle = runner.server.handle

        def lose_items_from_5(msg, now):
            if msg.get_type() == "MISSION_ITEM_INT" and msg.seq >= 5:
                return []
            return handle(msg, now)

        runner.server.handle = lose_items_from_5
        link, client = connect(runner.address)
        with link:
            client.timeout_s = 1.5
            t0 = time.monotonic()
            with pytest.raises(TransferError, match="after item 5") as err:
                client.upload(items(20))
            took = time.monotonic() - t0
        assert runner.server.stats.rerequests >= 3  # it did keep asking
        # After the 1.5 s no-progress timeout, not when the vehicle gives up (60 s).
        assert 1.5 <= took < 1.5 + 5.0, took
        assert err.value.result is None


def test_component_1_is_preferred_over_another_autopilot_component():
    from link.mavlink import mavutil

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with MavLink(f"udpin:127.0.0.1:{port}") as link:
        assert link.local_port == port
        senders = [
            mavutil.mavlink_connection(
                f"udpout:127.0.0.1:{port}", source_system=1, source_component=c
            )
            for c in (191, 1)
        ]
        try:
            for conn in senders:  # the companion computer speaks first
                conn.mav.heartbeat_send(
                    mavutil.mavlink.MAV_TYPE_GROUND_ROVER,
                    mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    0,
                    0,
                    0,
                )
            assert link.wait_heartbeat(5.0).component == 1
        finally:
            for conn in senders:
                conn.close()


def test_unreachable_udp_gives_no_heartbeat_error():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with (
        MavLink(f"udpout:127.0.0.1:{port}") as link,
        pytest.raises(LinkError, match="no HEARTBEAT"),
    ):
        link.wait_heartbeat(0.3)


def test_refused_tcp_is_a_link_error():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(LinkError, match="cannot open"):
        MavLink(f"tcp:127.0.0.1:{port}")


def test_tcp_connection_works():
    with ServerRunner(ServerConfig(), device="tcpin:127.0.0.1:0") as runner:
        link, client = connect(f"tcp:127.0.0.1:{runner.port}")
        with link:
            client.upload(items(5))
            assert client.verify(items(5)) == []


def test_ctrl_c_cancels_the_upload_on_the_vehicle():
    with ServerRunner(ServerConfig()) as runner:
        link, client = connect(runner.address)
        with link:
            client.upload(items(3))
            real_send, sent = link.send, []

            def send(msg):
                if msg.get_type() == "MISSION_ITEM_INT" and msg.seq == 5 and not sent:
                    sent.append(msg)
                    raise KeyboardInterrupt
                real_send(msg)

            link.send = send
            with pytest.raises(KeyboardInterrupt):
                client.upload(items(20))
            deadline = time.monotonic() + 2
            while runner.server.upload_in_progress and time.monotonic() < deadline:
                time.sleep(0.01)
            assert not runner.server.upload_in_progress
            assert runner.server.stats.received.get("MISSION_ACK", 0) >= 1
            assert len(runner.server.items()) == 3  # PX4 keeps the previous mission


def test_target_selection_ignores_other_systems():
    with ServerRunner(ServerConfig(system_id=1)) as a, ServerRunner(ServerConfig(system_id=7)) as b:
        # Two vehicles, one link each; choose by --target-system on the second.
        with MavLink(b.address) as link:
            assert link.wait_heartbeat(5.0, target_system=7).system == 7
        with MavLink(a.address) as link, pytest.raises(LinkError, match="system 7"):
            link.wait_heartbeat(0.5, target_system=7)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("udp:127.0.0.1:14550", ("udp:127.0.0.1:14550", 57600)),
        ("udpout:10.0.0.1:14550", ("udpout:10.0.0.1:14550", 57600)),
        ("tcp:localhost:5760", ("tcp:localhost:5760", 57600)),
        ("/dev/ttyUSB0,115200", ("/dev/ttyUSB0", 115200)),
        ("/dev/ttyACM0", ("/dev/ttyACM0", 57600)),
    ],
)
def test_connection_strings(text, expected):
    assert parse_connection(text) == expected


@pytest.mark.parametrize("text", ["udp:14550", "tcp:host:99999", "/dev/ttyUSB0,fast", ""])
def test_bad_connection_strings(text):
    with pytest.raises(ValueError):
        parse_connection(text)


def test_rtt_estimator_adapts_and_backs_off():
    r = RttEstimator(initial_s=1.0, min_s=0.01, max_s=2.0)
    for _ in range(20):
        r.sample(0.1)
    # A steady link (RTTVAR -> 0): at least twice the round trip, so a few ms of queueing
    # behind a HEARTBEAT on a serial link do not fire a repeat.
    assert r.rto == pytest.approx(0.2, rel=0.01)
    r.sample(0.3)  # a jump: the variance term takes over
    assert r.rto == pytest.approx(0.125 + 4 * 0.05, rel=0.01)  # SRTT + 4 RTTVAR
    for _ in range(20):
        r.sample(0.1)
    r.backoff()
    r.backoff()
    assert r.rto >= 0.79
    r.sample(0.1)  # only a clean sample undoes the backoff (RFC 6298 5.7)
    assert r.rto < 0.21
    for _ in range(10):
        r.backoff()
    assert r.rto == 2.0
    tiny = RttEstimator(min_s=0.02)
    tiny.sample(0.0002)  # loopback: the floor, and the backoff doubles the floor (RFC 6298 5.5)
    assert tiny.rto == pytest.approx(0.02)
    tiny.backoff()
    assert tiny.rto == pytest.approx(0.04)


def test_threads_are_stopped():
    before = threading.active_count()
    with ServerRunner(ServerConfig()):
        pass
    assert threading.active_count() <= before


def test_heartbeat_keeps_a_fixed_schedule():
    """A late wake-up does not push every later HEARTBEAT back (over a long transfer they
    would add up); after a stall longer than the interval it resumes without a burst."""
    with ServerRunner(ServerConfig()) as runner, MavLink(runner.address) as link:
        link._next_hb = 0.0  # as opened: due at once
        link._heartbeat_if_due(100.0)
        assert link._next_hb == pytest.approx(101.0)
        link._heartbeat_if_due(101.3)  # 0.3 s late
        assert link._next_hb == pytest.approx(102.0)
        link._heartbeat_if_due(105.0)  # stalled
        assert link._next_hb == pytest.approx(106.0)


def test_repeat_window_does_not_grow_with_consecutive_timeouts():
    """The vehicle asked for item 5 last; our earlier repeats already reached item 7. The
    window stays within two past the highest request instead of one further per timeout."""
    from link.mavlink.upload import repeat_window

    assert list(repeat_window(5, range(6), 20)) == [5, 6]  # the usual two
    assert list(repeat_window(5, range(9), 20)) == [5, 6, 7]
    assert list(repeat_window(18, range(20), 20)) == [18, 19]  # never past the last
