"""The vehicle's half of the MAVLink mission protocol (mavlink.io services/mission).

:class:`MissionServer` owns no socket and no clock: its host calls :meth:`MissionServer.handle`
for every received message and :meth:`MissionServer.tick` periodically, passing the time, and
sends the messages they return. That lets a simulated rover embed it in its own loop and lets
tests drive it deterministically. :class:`ServerRunner` is the small threaded host used by tests
and benchmarks (and ``python -m link.mavlink.mission_server``).

Flavours: ``"ardupilot"`` requests items with the legacy MISSION_REQUEST, keeps the home
position at seq 0 of the mission (download returns the current home there) and reports its
capacity in a STATUSTEXT; ``"px4"`` uses MISSION_REQUEST_INT and has no home item.
"""

from __future__ import annotations

import argparse
import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from link.mavlink import mavutil
from link.mavlink.items import Autopilot, Cmd, Frame, MissionItem, MissionResult, MissionType

mavlink = mavutil.mavlink

SUPPORTED_COMMANDS = frozenset(
    {16, 17, 18, 19, 20, 21, 93, 112, 177, 178, 179, 181, 183, 184, 201, 206, 5000, 5001, 5002,
     5003, 5004}
)
SUPPORTED_FRAMES = frozenset({0, 2, 3, 5, 6, 10, 11})
_GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})

Sender = tuple[int, int]


def default_item_check(item: MissionItem) -> int:
    """A plausibility check like an autopilot's: known command and frame, coordinates in range."""
    if item.command not in SUPPORTED_COMMANDS:
        return MissionResult.UNSUPPORTED
    if item.frame not in SUPPORTED_FRAMES:
        return MissionResult.UNSUPPORTED_FRAME
    if item.frame in _GLOBAL_FRAMES and item.command != Cmd.DO_CHANGE_SPEED:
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
    request_timeout_s: float = 0.25  # re-request an item not received within this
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
    request_repeated: bool = False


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
        self._store: dict[int, list[MissionItem]] = {t: [] for t in MissionType}
        self._upload: _Upload | None = None
        self._last_done: tuple[Sender, int, int, float] | None = None  # sender, type, count, t
        self._srtt = 0.0  # server-side request->item round trip, for duplicate suppression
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
                out.append(self._statustext("Mission upload timeout"))
            elif now - up.last_request_t > self.config.request_timeout_s:
                self.stats.rerequests += 1
                up.request_repeated = True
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

    def _on_count(self, msg, sender: Sender, now: float) -> list:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if mtype not in (MissionType.MISSION, MissionType.FENCE, MissionType.RALLY):
            return [self._ack(sender, MissionResult.UNSUPPORTED, mtype)]
        if self._busy_with_other(sender, now):
            return [self._ack(sender, MissionResult.DENIED, mtype)]
        count = int(msg.count)
        up = self._upload
        if up is not None and up.sender == sender and up.count == count and up.mission_type == mtype:
            # A repeated (or duplicated) MISSION_COUNT: our request was lost; ask again.
            return [self._request(up, now)]
        capacity = self._capacity(mtype)
        if count > capacity:
            self._upload = None
            out = []
            if self.config.flavour == "ardupilot":
                out.append(self._statustext(f"Only {capacity} items are supported"))
            out.append(self._ack(sender, MissionResult.NO_SPACE, mtype))
            return out
        if count == 0:
            self._upload = None
            self._commit(mtype, [])
            return [self._ack(sender, MissionResult.ACCEPTED, mtype)]
        self._upload = _Upload(sender, mtype, count, last_progress_t=now)
        return [self._request(self._upload, now)]

    def _on_item(self, msg, sender: Sender, now: float) -> list:
        item = MissionItem.from_message(msg)
        up = self._upload
        if up is None or up.sender != sender or up.mission_type != item.mission_type:
            done = self._last_done
            if (
                up is None
                and done is not None
                and done[0] == sender
                and done[1] == item.mission_type
                and item.seq == done[2] - 1
                and now - done[3] <= self.config.transfer_timeout_s
            ):
                # The final ACK was lost and the client repeated its last item.
                return [self._ack(sender, MissionResult.ACCEPTED, item.mission_type)]
            if self._busy_with_other(sender, now):
                return [self._ack(sender, MissionResult.DENIED, item.mission_type)]
            return []
        expected = len(up.items)
        if item.seq < expected:
            # Duplicate: our request for `expected` may be lost. Re-ask, unless we just did.
            if item.seq == expected - 1 and now - up.last_request_t >= 0.5 * self._srtt:
                return [self._request(up, now)]
            return []
        if item.seq > expected:
            self._upload = None
            return [self._ack(sender, MissionResult.INVALID_SEQUENCE, up.mission_type)]
        code = int(self.config.item_check(item))
        if code != MissionResult.ACCEPTED:
            self._upload = None
            return [self._ack(sender, code, up.mission_type)]
        if not up.request_repeated:
            sample = now - up.last_request_t
            self._srtt = sample if self._srtt == 0.0 else 0.875 * self._srtt + 0.125 * sample
        up.items.append(item)
        up.last_progress_t = now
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

    def _on_request_list(self, msg, sender: Sender, now: float) -> list:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if mtype not in self._store:
            return [self._ack(sender, MissionResult.UNSUPPORTED, mtype)]
        if self._busy_with_other(sender, now):
            return [self._ack(sender, MissionResult.DENIED, mtype)]
        count = len(self._store[mtype])
        return [mavlink.MAVLink_mission_count_message(sender[0], sender[1], count, mtype)]

    def _on_request(self, msg, sender: Sender, now: float) -> list:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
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
            self._upload = None  # the uploader gave up or cancelled; keep the old mission
        return []

    def _on_clear(self, msg, sender: Sender, now: float) -> list:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if self._busy_with_other(sender, now):
            return [self._ack(sender, MissionResult.DENIED, mtype)]
        types = list(self._store) if mtype == mavlink.MAV_MISSION_TYPE_ALL else [mtype]
        if any(t not in self._store for t in types):
            return [self._ack(sender, MissionResult.UNSUPPORTED, mtype)]
        for t in types:
            self._commit(t, [])
        out = [self._ack(sender, MissionResult.ACCEPTED, mtype)]
        out.extend(self.set_current(self._first_seq(), now))
        return out

    def _on_set_current(self, msg, sender: Sender, now: float) -> list:
        seq = int(msg.seq)
        if seq >= len(self._store[MissionType.MISSION]):
            return [self._statustext(f"Mission seq {seq} out of range"),
                    *self._mission_current_msgs()]
        return self.set_current(seq, now)

    # ------------------------------------------------------------------ helpers

    def _first_seq(self) -> int:
        return 1 if self.config.flavour == "ardupilot" else 0

    def _commit(self, mission_type: int, items: list[MissionItem]) -> None:
        items = list(items)
        if self.config.flavour == "ardupilot" and mission_type == MissionType.MISSION:
            if not items:
                items = [self._home_item()]
        self._store[mission_type] = items
        if mission_type == MissionType.MISSION:
            self._current = min(self._current, max(len(items) - 1, 0))

    def _home_item(self) -> MissionItem:
        lat, lon, alt = self.config.home
        return MissionItem(
            seq=0, command=Cmd.NAV_WAYPOINT, frame=Frame.GLOBAL,
            x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=alt,
        )

    def _request(self, up: _Upload, now: float):
        seq = len(up.items)
        up.last_request_t = now
        if self.config.legacy_requests:
            return mavlink.MAVLink_mission_request_message(up.sender[0], up.sender[1], seq, up.mission_type)
        return mavlink.MAVLink_mission_request_int_message(up.sender[0], up.sender[1], seq, up.mission_type)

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
            self._conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=None)
        self._hb_interval = heartbeat_interval_s
        self._deadline = time.monotonic() + lifetime_s
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="mission-server", daemon=True)
        self.bad_signatures = 0

    @property
    def port(self) -> int:
        sock = getattr(self._conn, "listen", None) if isinstance(self._conn, mavutil.mavtcpin) \
            else self._conn.port
        return sock.getsockname()[1]

    @property
    def address(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def start(self) -> ServerRunner:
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
            mavlink.MAV_TYPE_GROUND_ROVER, cfg.autopilot, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            0, mavlink.MAV_STATE_STANDBY, 3,
        )

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set() and time.monotonic() < self._deadline:
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.005)
            except (OSError, ConnectionError):
                msg = None
            now = time.monotonic()
            with self._lock:
                if msg is not None:
                    if msg.get_type() == "BAD_DATA":
                        if "signature" in str(getattr(msg, "reason", "")).lower():
                            self.bad_signatures += 1
                    else:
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
