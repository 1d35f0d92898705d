"""Our upload against MAVSDK's MissionRawServer (the autopilot side of the native ``mavsdk``
binding, a C++ implementation independent of ours), through the project's lossy link.

Issue 15: at 10 % loss each way an 837-item upload neither finished nor failed in 90 s. What
MAVSDK does (measured against v4.1; see docs/mavlink.md): it re-requests an item every 0.5 s
and gives up silently after 5 requests; it drops an item it did not expect; it refreshes its
re-request timer on any item; it ACKs once and ignores the last item sent again; it answers
MISSION_REQUEST_LIST once it has finished; it logs a GCS as timed out after 3 s without a
HEARTBEAT. Everything runs on 127.0.0.1; the MAVSDK vehicle is a child process, always stopped.
"""

from __future__ import annotations

import math
import random
import threading
import time

import numpy as np
import pytest
from mavsdk_vehicle import ITEM_FIELDS, MavsdkVehicle

from link.lossy import LinkProfile, LossyProxy
from link.mavlink import mavutil
from link.mavlink.connection import GCS_COMPONENT, MavLink
from link.mavlink.errors import TransferError
from link.mavlink.items import Cmd, Frame, MissionItem, item_differences
from link.mavlink.mission_client import MissionClient

mavlink = mavutil.mavlink
LOSS = LinkProfile(loss=0.1)
SEED = 15  # the proxy's RNG: the same losses for the same traffic
# Our HEARTBEAT is due every 1 s; on a loaded 2-core machine (load average 15-20 was seen) the
# process may be off the CPU for up to a second. The bound is what the peer would notice:
# MAVSDK times a system out after 3 s without a HEARTBEAT (mavlink/MAVSDK#2727), so no gap
# may come near that. A 0.5 Hz sender is caught by the average period below (HB_PERIOD_MAX_S).
HB_GAP_S = 2.5
# On average over a transfer: the sender keeps a fixed 1 s schedule (late wake-ups do not add
# up), so 1.2 s per HEARTBEAT allows for a late last one; a 0.5 Hz sender still fails.
HB_PERIOD_MAX_S = 1.2


def varied_mission(n: int, seed: int = 4) -> list[MissionItem]:
    """Waypoints (both hemispheres, so x/y use the int32 sign), speed changes, reverse flips,
    odd floats and a NaN yaw: every field MAVSDK reports gets distinct values."""
    rng = random.Random(seed)
    out: list[MissionItem] = []
    for i in range(n):
        if i % 7 == 3:
            out.append(
                MissionItem(
                    i,
                    Cmd.DO_CHANGE_SPEED,
                    frame=Frame.MISSION,
                    param1=1.0,
                    param2=rng.choice([0.4, 0.8, 1.3]),
                    param3=-1.0,
                )
            )
        elif i % 11 == 5:
            out.append(MissionItem(i, Cmd.DO_SET_REVERSE, frame=Frame.MISSION, param1=float(i % 2)))
        else:
            out.append(
                MissionItem(
                    i,
                    Cmd.NAV_WAYPOINT,
                    frame=Frame.GLOBAL_RELATIVE_ALT if i % 5 else Frame.GLOBAL,
                    param1=rng.uniform(0, 3),
                    param2=rng.uniform(0.1, 2),
                    param4=math.nan if i % 13 == 0 else rng.uniform(-180, 180),
                    x=rng.randint(-900_000_000, 900_000_000),
                    y=rng.randint(-1_800_000_000, 1_800_000_000),
                    z=rng.uniform(-5, 50),
                    autocontinue=0 if i % 17 == 0 else 1,
                )
            )
    return out


def differences(sent: list[MissionItem], got: list[dict]) -> list[str]:
    """Every field MAVSDK reports, compared exactly (floats as the float32 the wire carries)."""
    diffs = [] if len(sent) == len(got) else [f"{len(got)} items arrived, {len(sent)} sent"]
    for s, g in zip(sent, got, strict=False):
        for f in ITEM_FIELDS:
            want, have = getattr(s, f), g[f]
            if isinstance(want, float):
                w, h = np.float32(want), np.float32(have)
                same = (math.isnan(w) and math.isnan(h)) or w == h
            else:
                same = int(want) == int(have)
            if not same:
                diffs.append(f"item {s.seq} {f}: sent {want!r}, MAVSDK has {have!r}")
    return diffs


class Sniffer:
    """A proxy tap: parses what crosses the link and can drop chosen messages."""

    def __init__(self, drop=None) -> None:
        self._parsers = {d: mavlink.MAVLink(None) for d in ("up", "down")}
        for p in self._parsers.values():
            p.robust_parsing = True
        self.heartbeats: list[float] = []  # our HEARTBEATs as they reach the proxy (before loss)
        self.seen: list[tuple[float, str, object]] = []  # (t, direction, message)
        self._drop = drop
        self.lock = threading.Lock()

    def __call__(self, direction: str, data: bytes) -> bool:
        now = time.monotonic()
        try:
            msgs = self._parsers[direction].parse_buffer(data) or []
        except mavlink.MAVError:
            msgs = []
        keep = True
        with self.lock:
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    continue
                self.seen.append((now, direction, m))
                if (
                    direction == "up"
                    and m.get_type() == "HEARTBEAT"
                    and m.get_srcComponent() == GCS_COMPONENT
                ):
                    self.heartbeats.append(now)
                if self._drop is not None and self._drop(direction, m):
                    keep = False
        return keep

    def times(self, direction: str, mtype: str, seq: int) -> list[float]:
        """When each copy of item/request ``seq`` reached the proxy (dropped ones too)."""
        with self.lock:
            return [
                t
                for t, d, m in self.seen
                if d == direction and m.get_type() == mtype and int(m.seq) == seq
            ]

    def count(self, direction: str, mtype: str, seq: int | None = None) -> int:
        with self.lock:
            return sum(
                1
                for _, d, m in self.seen
                if d == direction and m.get_type() == mtype and (seq is None or int(m.seq) == seq)
            )

    def max_heartbeat_gap(self, start: float, end: float) -> float:
        """The longest time in [start, end] without one of our HEARTBEATs."""
        with self.lock:
            times = [start, *(t for t in self.heartbeats if start < t < end), end]
        return max(b - a for a, b in zip(times, times[1:], strict=False))


def connect(proxy: LossyProxy, timeout_s: float = 10.0) -> tuple[MavLink, MissionClient]:
    link = MavLink(proxy.address)
    try:
        target = link.wait_heartbeat(10.0)
    except BaseException:
        link.close()
        raise
    return link, MissionClient(link, target, progress=False, timeout_s=timeout_s)


@pytest.mark.slow
def test_2000_items_at_10_percent_loss_arrive_identical():
    mission = varied_mission(2000)
    sniff = Sniffer()
    with (
        MavsdkVehicle() as vehicle,
        LossyProxy(vehicle.address, up=LOSS, down=LOSS, seed=SEED, tap=sniff) as proxy,
    ):
        link, client = connect(proxy)
        with link:
            t0 = time.monotonic()
            stats = client.upload(mission)
            t1 = time.monotonic()
        got = vehicle.wait_mission(10.0)
    assert differences(mission, got.data["items"]) == []
    # Lost items and requests were repaired by the client (MAVSDK alone, 0.5 s per loss,
    # would need minutes), and MAVSDK's own 5-request limit never ran out.
    assert proxy.stats.up.lost > 150 and proxy.stats.down.lost > 150
    # About 400 losses at MAVSDK's 0.5 s each would take over 200 s; the bound leaves a loaded
    # machine room (the same upload takes 10-20 s unloaded).
    assert stats.retransmissions > 0 and t1 - t0 < 120.0, (t1 - t0, stats)
    assert [ev.data["result"] for ev in vehicle.missions if ev.data["result"] == "TIMEOUT"] == []
    # HEARTBEATs at 1 Hz throughout (counted before the loss: at 10 % loss two in a row are
    # lost about once in 100 s, and MAVSDK, which waits 3 s, may then log a timeout).
    gap = sniff.max_heartbeat_gap(t0, t1)
    assert gap < HB_GAP_S, gap
    assert len([t for t in sniff.heartbeats if t0 <= t <= t1]) >= int((t1 - t0) / HB_PERIOD_MAX_S)


def test_verify_downloads_it_back_from_mavsdk_at_10_percent_loss():
    """--verify against MAVSDK's sending side (MISSION_REQUEST_LIST, a request per item, our
    final ACK), under the same loss: what the lost-ACK confirmation relies on too."""
    mission = varied_mission(300)
    with (
        MavsdkVehicle() as vehicle,
        LossyProxy(vehicle.address, up=LOSS, down=LOSS, seed=SEED) as proxy,
    ):
        link, client = connect(proxy)
        with link:
            client.upload(mission)
            assert client.verify(mission) == []
            back = client.download()
        got = vehicle.wait_mission(5.0)
    assert differences(mission, got.data["items"]) == []
    assert len(back) == len(mission)
    assert [d for s, b in zip(mission, back, strict=True) if (d := item_differences(s, b))] == []
    assert proxy.stats.up.lost > 0 and proxy.stats.down.lost > 0


@pytest.mark.parametrize("how", ["vehicle killed", "uplink cut"])
def test_no_progress_timeout_fires_when_mavsdk_stops_answering(how):
    """After 300 items the vehicle dies (SIGKILL) or stops hearing us (every datagram up is
    dropped: MAVSDK re-requests 5 times over 2.5 s, then gives up without a word). The upload
    fails timeout_s after its last progress, heartbeats going on meanwhile."""
    timeout_s = 3.0
    stopped: list[float] = []
    holder: dict[str, MavsdkVehicle] = {}

    def drop(direction, m):
        if stopped:
            return direction == "up"
        if direction == "up" and m.get_type() == "MISSION_ITEM_INT" and m.seq == 300:
            stopped.append(time.monotonic())
            if how == "vehicle killed":
                threading.Thread(target=holder["v"].kill, daemon=True).start()
            return True
        return False

    sniff = Sniffer(drop)
    with (
        MavsdkVehicle() as vehicle,
        LossyProxy(vehicle.address, up=LOSS, down=LOSS, seed=SEED, tap=sniff) as proxy,
    ):
        holder["v"] = vehicle
        link, client = connect(proxy, timeout_s=timeout_s)
        with link, pytest.raises(TransferError, match="no answer") as err:
            try:
                client.upload(varied_mission(1000))
            finally:
                failed = time.monotonic()
    assert stopped, "the transfer never reached item 300"
    waited = failed - stopped[0]
    # The last progress was the request for item 300 (or just before it, at 10 % loss).
    assert timeout_s - 0.5 <= waited <= timeout_s + 1.5, (waited, str(err.value))
    assert "item 30" in str(err.value)  # "waiting for the request after item 30x"
    gap = sniff.max_heartbeat_gap(stopped[0], failed)
    assert gap < HB_GAP_S, gap


@pytest.mark.parametrize("lost", ["request", "item", "final ack"])
def test_one_lost_message_is_repaired_by_the_client(lost):
    """One MISSION_REQUEST_INT, MISSION_ITEM_INT or the final MISSION_ACK is lost, nothing else.
    A lost request or item is repaired by the client's repeat of the window before MAVSDK's
    own 0.5 s re-request (MAVSDK asks once); a lost ACK by MISSION_REQUEST_LIST and a download
    (MAVSDK ignores the last item sent again)."""
    n, k = 100, 40
    dropped: list[object] = []

    def drop(direction, m):
        t = m.get_type()
        hit = (
            (lost == "request" and direction == "down" and t == "MISSION_REQUEST_INT")
            and m.seq == k
            or (lost == "item" and direction == "up" and t == "MISSION_ITEM_INT" and m.seq == k)
            or (lost == "final ack" and direction == "down" and t == "MISSION_ACK")
        )
        if hit and not dropped:
            dropped.append(m)
            return True
        return False

    mission = varied_mission(n)
    sniff = Sniffer(drop)
    with (
        MavsdkVehicle() as vehicle,
        LossyProxy(vehicle.address, seed=SEED, tap=sniff) as proxy,
    ):
        link, client = connect(proxy)
        with link:
            stats = client.upload(mission)
        got = vehicle.wait_mission(5.0)
    assert dropped and differences(mission, got.data["items"]) == []
    assert stats.retransmissions >= 1
    if lost == "request":
        assert sniff.count("down", "MISSION_REQUEST_INT", k) == 1  # MAVSDK never asked again
        assert sniff.count("up", "MISSION_ITEM_INT", k) >= 1
    elif lost == "item":
        assert sniff.count("down", "MISSION_REQUEST_INT", k) == 1
        assert sniff.count("up", "MISSION_ITEM_INT", k) >= 2
        # The repeat follows the dropped copy by about an RTO, not MAVSDK's 0.5 s re-request
        # (which it never sent): timed at the proxy, not over the whole upload.
        sent = sniff.times("up", "MISSION_ITEM_INT", k)
        assert sent[1] - sent[0] < 0.5, sent
    else:
        assert sniff.count("up", "MISSION_REQUEST_LIST") >= 1
        assert sniff.count("down", "MISSION_COUNT") >= 1  # MAVSDK answered: it had finished
    assert len([ev for ev in vehicle.missions if ev.data["result"] == "SUCCESS"]) == 1


@pytest.mark.slow
def test_mavsdk_sees_our_heartbeats_throughout_a_long_transfer():
    """No loss, 10 ms each way: the transfer lasts several of MAVSDK's 3 s heartbeat periods,
    and MAVSDK never reports our heartbeats as timed out."""
    prof = LinkProfile(latency_s=0.01)
    mission = varied_mission(200)
    sniff = Sniffer()
    with (
        MavsdkVehicle() as vehicle,
        LossyProxy(vehicle.address, up=prof, down=prof, seed=SEED, tap=sniff) as proxy,
    ):
        link, client = connect(proxy)
        with link:
            t0 = time.monotonic()
            client.upload(mission)
            t1 = time.monotonic()
        got = vehicle.wait_mission(5.0)
        timeouts = vehicle.heartbeat_timeouts()
    assert differences(mission, got.data["items"]) == []
    assert t1 - t0 > 3.0  # long enough for MAVSDK's heartbeat timeout to matter
    assert timeouts == [], [(round(ev.t - t0, 2), ev.data["msg"]) for ev in timeouts]
    gap = sniff.max_heartbeat_gap(t0, t1)
    assert gap < HB_GAP_S, gap
    assert len([t for t in sniff.heartbeats if t0 <= t <= t1]) >= int((t1 - t0) / HB_PERIOD_MAX_S)
