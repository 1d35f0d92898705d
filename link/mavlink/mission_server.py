"""The vehicle's half of the MAVLink mission protocol (mavlink.io services/mission).

:class:`MissionServer` owns no socket and no clock: its host calls :meth:`MissionServer.handle`
for every received message and :meth:`MissionServer.tick` periodically, passing the time, and
sends the messages they return. That lets a simulated rover embed it in its own loop and lets
tests drive it deterministically. :class:`ServerRunner` is the small threaded host used by tests
and benchmarks (and ``python -m link.mavlink.mission_server``).

Flavours follow the real autopilots where a ground station can tell the difference.

``"ardupilot"`` (libraries/GCS_MAVLink/MissionItemProtocol.cpp, MissionItemProtocol_Waypoints.cpp,
MissionItemProtocol_Fence.cpp, GCS_Common.cpp): legacy MISSION_REQUEST; home at seq 0 (download
returns the current home there); an item other than the one requested gets
ACK(INVALID_SEQUENCE) and the upload goes on; an item while no upload runs gets ACK(ERROR);
NO_SPACE is followed by the STATUSTEXT "Only N items are supported"; MISSION_COUNT truncates the
stored mission and every item is written as it arrives (an interrupted upload leaves a partial
mission); a repeated MISSION_COUNT restarts the upload; the request is repeated every 1 s;
REQUEST_LIST / REQUEST_INT while receiving get DENIED; mission type ALL is UNSUPPORTED; DO items
come back with frame 0, fence items with autocontinue, param2..4 and z zero.

``"px4"`` (src/modules/mavlink/mavlink_mission.cpp): MISSION_REQUEST_INT, no home item; an item
out of sequence is ignored; a repeat of the last item after the upload ended is ACCEPTED again,
any other item then is ERROR; a repeated MISSION_COUNT before item 0 re-requests it, after it is
ERROR (the upload goes on); the new list replaces the old one only when complete; the request is
repeated every 250 ms.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from link.mavlink import mavutil
from link.mavlink.backlog import trim_backlog
from link.mavlink.connection import local_port
from link.mavlink.items import (
    GLOBAL_FRAMES,
    LOCATION_COMMANDS,
    STORED_TYPES,
    Autopilot,
    Cmd,
    Frame,
    MissionItem,
    MissionResult,
    MissionType,
    deg_e7,
)
from link.mavlink.signing import setup_signing

mavlink = mavutil.mavlink

SUPPORTED_COMMANDS = frozenset(
    {
        16,
        17,
        18,
        19,
        20,
        21,
        93,
        112,
        177,
        178,
        179,
        181,
        183,
        184,
        194,  # DO_SET_REVERSE (ArduPilot Rover; reverse spurs)
        201,
        206,
        5000,
        5001,
        5002,
        5003,
        5004,
    }
)
SUPPORTED_FRAMES = frozenset({0, 2, 3, 5, 6, 10, 11})
_FENCE_COMMANDS = frozenset({5000, 5001, 5002, 5003, 5004})
# Re-request periods: ArduPilot 1 s (MissionItemProtocol::update, wp_recv_timeout_ms),
# PX4 250 ms (mavlink_mission.h, MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT).
_REQUEST_TIMEOUT_S = {"ardupilot": 1.0, "px4": 0.25}

Sender = tuple[int, int]


def default_item_check(item: MissionItem) -> int:
    """A plausibility check like an autopilot's: known command and frame, coordinates in range."""
    if item.command not in SUPPORTED_COMMANDS:
        return MissionResult.UNSUPPORTED
    if item.frame not in SUPPORTED_FRAMES:
        return MissionResult.UNSUPPORTED_FRAME
    if item.frame in GLOBAL_FRAMES and item.command != Cmd.DO_CHANGE_SPEED:
        if abs(item.x) > 900_000_000:
            return MissionResult.INVALID_PARAM5_X
        if abs(item.y) > 1_800_000_000:
            return MissionResult.INVALID_PARAM6_Y
    return MissionResult.ACCEPTED


@dataclass
class ServerConfig:
    flavour: str = "px4"  # "ardupilot" | "px4"
    system_id: int = 1
    component_id: int = 1
    capacity: int = 700  # mission items (ArduPilot: including home at seq 0)
    fence_capacity: int = 256
    request_timeout_s: float | None = None  # re-request period; None: the flavour's own
    transfer_timeout_s: float = 5.0  # abandon an upload without progress for this long
    current_interval_s: float = 1.0  # MISSION_CURRENT stream period
    home: tuple[float, float, float] = (0.0, 0.0, 0.0)  # lat, lon (deg), alt (m)
    item_check: Callable[[MissionItem], int] = default_item_check
    legacy_requests: bool | None = None  # None: ArduPilot legacy, PX4 MISSION_REQUEST_INT

    def __post_init__(self) -> None:
        if self.flavour not in ("ardupilot", "px4"):
            raise ValueError(f"flavour must be 'ardupilot' or 'px4', got {self.flavour!r}")
        if self.legacy_requests is None:
            self.legacy_requests = self.flavour == "ardupilot"
        if self.request_timeout_s is None:
            self.request_timeout_s = _REQUEST_TIMEOUT_S[self.flavour]

    @property
    def autopilot(self) -> int:
        return Autopilot.ARDUPILOTMEGA if self.flavour == "ardupilot" else Autopilot.PX4


@dataclass
class _Upload:
    sender: Sender
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    last_request_t: float = 0.0
    last_progress_t: float = 0.0


@dataclass
class ServerStats:
    received: dict[str, int] = field(default_factory=dict)
    sent: dict[str, int] = field(default_factory=dict)
    rerequests: int = 0
    uploads_completed: int = 0


class MissionServer:
    """Mission and fence storage behind the mission protocol; driven by ``handle``/``tick``."""

    def __init__(self, config: ServerConfig | None = None) -> None:
        self.config = config or ServerConfig()
        self.stats = ServerStats()
        self._store: dict[int, list[MissionItem]] = {int(t): [] for t in STORED_TYPES}
        self._upload: _Upload | None = None
        self._last_done: tuple[Sender, int, int, float] | None = None  # sender, type, count, t
        self._current = 0
        self._next_current_t = 0.0
        self._clients: set[Sender] = set()
        if self.config.flavour == "ardupilot":
            self._store[MissionType.MISSION] = [self._home_item()]
            self._current = 1

    # ------------------------------------------------------------------ state seen by a host

    def items(self, mission_type: int = MissionType.MISSION) -> list[MissionItem]:
        """The stored items (ArduPilot: seq 0 is the current home)."""
        items = list(self._store[mission_type])
        if self.config.flavour == "ardupilot" and mission_type == MissionType.MISSION and items:
            items[0] = self._home_item()
        return items

    @property
    def current(self) -> int:
        return self._current

    def set_home(self, lat: float, lon: float, alt: float = 0.0) -> None:
        self.config.home = (lat, lon, alt)

    def set_current(self, seq: int, now: float) -> list:
        """The host advanced the mission (or a GCS asked to); announces it at once."""
        self._current = seq
        self._next_current_t = now + self.config.current_interval_s
        return self._mission_current_msgs()

    @property
    def upload_in_progress(self) -> bool:
        return self._upload is not None

    # ------------------------------------------------------------------ protocol

    def handle(self, msg, now: float) -> list:
        """React to one received message; returns the messages to send (targets filled in)."""
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return []
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.config.system_id):
            return []
        tcomp = getattr(msg, "target_component", None)
        if tcomp is not None and tcomp not in (0, self.config.component_id):
            return []
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        self.stats.received[mtype] = self.stats.received.get(mtype, 0) + 1
        if mtype == "HEARTBEAT":
            self._clients.add(sender)
            return []
        handler = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear,
            "MISSION_SET_CURRENT": self._on_set_current,
        }.get(mtype)
        out = handler(msg, sender, now) if handler else []
        for m in out:
            t = m.get_type()
            self.stats.sent[t] = self.stats.sent.get(t, 0) + 1
        return out

    def tick(self, now: float) -> list:
        """Timers: re-request a missing item, abandon a stalled upload, stream MISSION_CURRENT."""
        out: list = []
        up = self._upload
        if up is not None:
            if now - up.last_progress_t > self.config.transfer_timeout_s:
                self._upload = None
                out.append(self._ack(up.sender, MissionResult.OPERATION_CANCELLED, up.mission_type))
                what = "Fence" if up.mission_type == MissionType.FENCE else "Mission"
                out.append(self._statustext(f"{what} upload timeout"))
            elif now - up.last_request_t > self.config.request_timeout_s:
                self.stats.rerequests += 1
                out.append(self._request(up, now))
        if now >= self._next_current_t:
            self._next_current_t = now + self.config.current_interval_s
            out.extend(self._mission_current_msgs())
        for m in out:
            t = m.get_type()
            self.stats.sent[t] = self.stats.sent.get(t, 0) + 1
        return out

    # ------------------------------------------------------------------ handlers

    def _capacity(self, mission_type: int) -> int:
        if mission_type == MissionType.FENCE:
            return self.config.fence_capacity
        return self.config.capacity

    def _busy_with_other(self, sender: Sender, now: float) -> bool:
        up = self._upload
        return (
            up is not None
            and up.sender != sender
            and now - up.last_progress_t <= self.config.transfer_timeout_s
        )

    @property
    def _ardupilot(self) -> bool:
        return self.config.flavour == "ardupilot"

    def _writes_in_place(self, mission_type: int) -> bool:
        # ArduPilot writes mission items to storage as they arrive (truncated at MISSION_COUNT:
        # MissionItemProtocol_Waypoints::truncate / replace_item / append_item); its fence is
        # buffered until complete (MissionItemProtocol_Fence). PX4 fills the inactive dataman
        # slot and switches at the end, so the old list stays until an upload completes.
        return self._ardupilot and mission_type == MissionType.MISSION

    def _on_count(self, msg, sender: Sender, now: float) -> list:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if mtype not in self._store:
            return [self._ack(sender, MissionResult.UNSUPPORTED, mtype)]
        if self._busy_with_other(sender, now):
            return [self._ack(sender, MissionResult.DENIED, mtype)]
        count = int(msg.count)
        up = self._upload
        if up is not None and up.sender == sender and up.mission_type == mtype:
            if not self._ardupilot:
                # PX4: a repeat before item 0 means our request was lost; after it, ERROR
                # (the upload goes on).
                if not up.items and up.count == count:
                    return [self._request(up, now)]
                return [self._ack(sender, MissionResult.ERROR, mtype)]
            # ArduPilot: the same uploader may restart; resources are freed and it begins again.
            self._upload = None
        capacity = self._capacity(mtype)
        if count > capacity:
            self._upload = None
            out = [self._ack(sender, MissionResult.NO_SPACE, mtype)]
            if self._ardupilot:  # the ACK first, then the text (MissionItemProtocol.cpp)
                out.append(self._statustext(f"Only {capacity} items are supported"))
            return out
        if self._writes_in_place(mtype):
            self._store[mtype] = self._store[mtype][:count] or [self._home_item()]
            self._clamp_current()
        if count == 0:
            self._upload = None
            self._commit(mtype, [])
            return [self._ack(sender, MissionResult.ACCEPTED, mtype)]
        self._upload = _Upload(sender, mtype, count, last_progress_t=now)
        return [self._request(self._upload, now)]

    def _on_item(self, msg, sender: Sender, now: float) -> list:
        bad_xy = 0  # a legacy float x/y that is no number: which one (checked after the seq)
        if msg.get_type() == "MISSION_ITEM" and not (math.isfinite(msg.x) and math.isfinite(msg.y)):
            bad_xy = MissionResult.INVALID_PARAM6_Y
            if not math.isfinite(msg.x):
                bad_xy = MissionResult.INVALID_PARAM5_X
            msg = copy.copy(msg)  # not converted to degrees x 1e7: kept as 0
            msg.x = msg.x if math.isfinite(msg.x) else 0.0
            msg.y = msg.y if math.isfinite(msg.y) else 0.0
        item = MissionItem.from_message(msg)
        up = self._upload
        if up is None or up.sender != sender or up.mission_type != item.mission_type:
            if self._busy_with_other(sender, now):
                return [self._ack(sender, MissionResult.DENIED, item.mission_type)]
            done = self._last_done
            if (
                not self._ardupilot
                and up is None
                and done is not None
                and done[0] == sender
                and done[1] == item.mission_type
                and item.seq == done[2] - 1
            ):
                # PX4: "a duplicate, where we already got all items but the GCS did not
                # receive the last ack": ACCEPTED again.
                return [self._ack(sender, MissionResult.ACCEPTED, item.mission_type)]
            # No upload running: ERROR (ArduPilot GCS_Common.cpp handle_mission_item; PX4 too).
            return [self._ack(sender, MissionResult.ERROR, item.mission_type)]
        expected = len(up.items)
        if item.seq != expected:
            if self._ardupilot:
                # MissionItemProtocol::handle_mission_item: not the requested item. The upload
                # goes on; the request is repeated by update() after 1 s.
                return [self._ack(sender, MissionResult.INVALID_SEQUENCE, up.mission_type)]
            return []  # PX4 ignores it ("Item sequence not expected, ignore item")
        if bad_xy and item.command in LOCATION_COMMANDS:
            # A latitude/longitude that is no number cannot be stored: refused like an
            # out-of-range coordinate, the upload ends. Other commands' x/y are parameters
            # ArduPilot passes on; a NaN one is stored as 0 (it has no integer form).
            self._upload = None
            return [self._ack(sender, bad_xy, up.mission_type)]
        up.last_progress_t = now
        code = int(self.config.item_check(item))
        if code != MissionResult.ACCEPTED:
            self._upload = None
            return [self._ack(sender, code, up.mission_type)]
        stored = self._as_stored(item)
        up.items.append(stored)
        if self._writes_in_place(up.mission_type):
            store = self._store[up.mission_type]
            if item.seq < len(store):
                store[item.seq] = stored
            else:
                store.append(stored)
        if len(up.items) == up.count:
            self._upload = None
            self._commit(up.mission_type, up.items)
            self._last_done = (sender, up.mission_type, up.count, now)
            self.stats.uploads_completed += 1
            out = [self._ack(sender, MissionResult.ACCEPTED, up.mission_type)]
            if up.mission_type == MissionType.MISSION:
                out.extend(self.set_current(self._first_seq(), now))
            return out
        return [self._request(up, now)]

    def _as_stored(self, item: MissionItem) -> MissionItem:
        """The item as the vehicle will send it back (what it keeps of it)."""
        item = item.wire()
        if not self._ardupilot:
            return item
        if item.mission_type == MissionType.FENCE or item.command in _FENCE_COMMANDS:
            # MissionItemProtocol_Fence::get_item_as_mission_item: command, param1, x, y only.
            return MissionItem(
                item.seq,
                item.command,
                frame=0,
                param1=item.param1,
                x=item.x,
                y=item.y,
                autocontinue=0,
                mission_type=item.mission_type,
            )
        if item.frame not in GLOBAL_FRAMES:
            # AP_Mission::mission_cmd_to_mavlink_int: frame 0 unless the command has a location.
            return MissionItem(
                item.seq,
                item.command,
                frame=0,
                param1=item.param1,
                param2=item.param2,
                param3=item.param3,
                param4=item.param4,
                autocontinue=1,
                mission_type=item.mission_type,
            )
        return item

    def _receiving(self, now: float) -> bool:
        up = self._upload
        return up is not None and now - up.last_progress_t <= self.config.transfer_timeout_s

    def _on_request_list(self, msg, sender: Sender, now: float) -> list:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if mtype not in self._store:
            return [self._ack(sender, MissionResult.UNSUPPORTED, mtype)]
        if self._busy_with_other(sender, now) or (self._ardupilot and self._receiving(now)):
            # ArduPilot denies any download while it receives (MissionItemProtocol.cpp).
            return [self._ack(sender, MissionResult.DENIED, mtype)]
        count = len(self._store[mtype])
        return [mavlink.MAVLink_mission_count_message(sender[0], sender[1], count, mtype)]

    def _on_request(self, msg, sender: Sender, now: float) -> list:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if self._ardupilot and self._receiving(now):
            return [self._ack(sender, MissionResult.DENIED, mtype)]
        items = self.items(mtype) if mtype in self._store else []
        seq = int(msg.seq)
        if seq >= len(items):
            return [self._ack(sender, MissionResult.INVALID_SEQUENCE, mtype)]
        item = items[seq]
        if msg.get_type() == "MISSION_REQUEST":
            return [item.to_legacy_message(sender[0], sender[1])]
        return [item.to_message(sender[0], sender[1])]

    def _on_ack(self, msg, sender: Sender, now: float) -> list:
        up = self._upload
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if up is not None and up.sender == sender and up.mission_type == mtype:
            # The uploader gave up or cancelled. PX4 keeps the old list; ArduPilot has already
            # written the items it received over the old mission (a partial mission stays).
            self._upload = None
        return []

    def _on_clear(self, msg, sender: Sender, now: float) -> list:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if self._busy_with_other(sender, now):
            return [self._ack(sender, MissionResult.DENIED, mtype)]
        if mtype == MissionType.ALL and not self._ardupilot:
            types = list(self._store)  # PX4 clears mission, fence and rally together
        elif mtype in self._store:
            types = [mtype]
        else:
            # ArduPilot has no protocol for MAV_MISSION_TYPE_ALL: UNSUPPORTED (GCS_Common.cpp,
            # handle_mission_clear_all / get_prot_for_mission_type).
            return [self._ack(sender, MissionResult.UNSUPPORTED, mtype)]
        for t in types:
            self._commit(t, [])
        out = [self._ack(sender, MissionResult.ACCEPTED, mtype)]
        out.extend(self.set_current(self._first_seq(), now))
        return out

    def _on_set_current(self, msg, sender: Sender, now: float) -> list:
        seq = int(msg.seq)
        if seq >= len(self._store[MissionType.MISSION]):
            return [
                self._statustext(f"Mission seq {seq} out of range"),
                *self._mission_current_msgs(),
            ]
        return self.set_current(seq, now)

    # ------------------------------------------------------------------ helpers

    def _first_seq(self) -> int:
        return 1 if self._ardupilot else 0

    def _commit(self, mission_type: int, items: list[MissionItem]) -> None:
        items = list(items)
        if self._ardupilot and mission_type == MissionType.MISSION:
            if not items:
                items = [self._home_item()]
        self._store[mission_type] = items
        self._clamp_current()

    def _clamp_current(self) -> None:
        self._current = min(self._current, max(len(self._store[MissionType.MISSION]) - 1, 0))

    def _home_item(self) -> MissionItem:
        lat, lon, alt = self.config.home
        return MissionItem(
            seq=0, command=Cmd.NAV_WAYPOINT, frame=Frame.GLOBAL, x=deg_e7(lat), y=deg_e7(lon), z=alt
        )

    def _request(self, up: _Upload, now: float):
        seq = len(up.items)
        up.last_request_t = now
        if self.config.legacy_requests:
            return mavlink.MAVLink_mission_request_message(
                up.sender[0], up.sender[1], seq, up.mission_type
            )
        return mavlink.MAVLink_mission_request_int_message(
            up.sender[0], up.sender[1], seq, up.mission_type
        )

    def _ack(self, sender: Sender, code: int, mission_type: int):
        return mavlink.MAVLink_mission_ack_message(sender[0], sender[1], int(code), mission_type)

    def _statustext(self, text: str):
        return mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, text.encode()[:50])

    def _mission_current_msgs(self) -> list:
        total = len(self._store[MissionType.MISSION])
        return [mavlink.MAVLink_mission_current_message(self._current, total)]


# ---------------------------------------------------------------------- threaded host


class ServerRunner:
    """A MissionServer on a pymavlink connection in a thread, sending HEARTBEATs.

    Use as a context manager; ``address`` is the connection string a client should use.
    ``lifetime_s`` bounds the thread even if nobody calls :meth:`stop`.
    """

    def __init__(
        self,
        config: ServerConfig | None = None,
        device: str = "udpin:127.0.0.1:0",
        *,
        signing_key: bytes | None = None,
        heartbeat_interval_s: float = 0.2,
        lifetime_s: float = 120.0,
    ) -> None:
        self.server = MissionServer(config)
        cfg = self.server.config
        self._conn = mavutil.mavlink_connection(
            device, source_system=cfg.system_id, source_component=cfg.component_id
        )
        if signing_key is not None:
            setup_signing(self._conn, signing_key)
        self._hb_interval = heartbeat_interval_s
        self._deadline = time.monotonic() + lifetime_s
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="mission-server", daemon=True)
        self._started = False

    @property
    def port(self) -> int:
        port = local_port(self._conn)
        if port is None:
            raise RuntimeError(f"the server's connection has no local port: {self._conn!r}")
        return port

    @property
    def address(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def start(self) -> ServerRunner:
        """Start the thread; idempotent, so ``with ServerRunner(...).start() as r`` works."""
        with self._lock:
            if not self._thread.is_alive() and not self._started:
                self._started = True
                self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        with contextlib.suppress(OSError):
            self._conn.close()

    def __enter__(self) -> ServerRunner:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def call(self, fn: Callable[[MissionServer, float], list]) -> None:
        """Run ``fn(server, now)`` on the server thread's lock and send what it returns."""
        with self._lock:
            self._send(fn(self.server, time.monotonic()))

    def _send(self, msgs: list) -> None:
        for m in msgs:
            with contextlib.suppress(OSError):
                self._conn.mav.send(m)

    def _heartbeat(self):
        cfg = self.server.config
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GROUND_ROVER,
            cfg.autopilot,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            0,
            mavlink.MAV_STATE_STANDBY,
            3,
        )

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set() and time.monotonic() < self._deadline:
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.005)
            except (OSError, ConnectionError):
                msg = None
            trim_backlog(self._conn)
            now = time.monotonic()
            with self._lock:
                if msg is not None and msg.get_type() != "BAD_DATA":
                    self._send(self.server.handle(msg, now))
                self._send(self.server.tick(now))
                if now >= next_hb and self._conn_ready():
                    next_hb = now + self._hb_interval
                    self._send([self._heartbeat()])

    def _conn_ready(self) -> bool:
        # A UDP listener learns where to send only once a client has spoken.
        if isinstance(self._conn, mavutil.mavudp) and self._conn.udp_server:
            return bool(self._conn.clients)
        if isinstance(self._conn, mavutil.mavtcpin):
            return self._conn.port is not None
        return True


def main(argv: list[str] | None = None) -> int:
    """Run a simulated autopilot's mission endpoint for manual tests (bounded by --duration)."""
    ap = argparse.ArgumentParser(prog="python -m link.mavlink.mission_server")
    ap.add_argument("--device", default="udpin:127.0.0.1:14550")
    ap.add_argument("--flavour", choices=("ardupilot", "px4"), default="ardupilot")
    ap.add_argument("--capacity", type=int, default=700)
    ap.add_argument("--duration", type=float, default=600.0, help="seconds before exiting")
    args = ap.parse_args(argv)
    cfg = ServerConfig(flavour=args.flavour, capacity=args.capacity)
    with ServerRunner(cfg, args.device, lifetime_s=args.duration, heartbeat_interval_s=1.0) as r:
        print(f"mission server ({args.flavour}) on {args.device}; Ctrl-C to stop", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            r._thread.join(args.duration + 1)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
