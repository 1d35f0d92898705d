"""Opening a MAVLink link the way pymavlink names them, and finding the autopilot on it.

Connection strings: ``udp:HOST:PORT`` / ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT``,
``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, a serial device (``/dev/ttyUSB0`` with ``--baud``)
or MAVProxy's ``DEVICE,BAUD``.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

from link.mavlink import mavutil
from link.mavlink.errors import LinkError
from link.mavlink.items import Autopilot
from link.mavlink.modes import is_auto
from link.mavlink.signing import SigningKey, allow_unsigned, setup_signing

mavlink = mavutil.mavlink

_NET = re.compile(r"^(udp|udpin|udpout|tcp|tcpin):([^:]+):(\d{1,5})$")
GCS_COMPONENT = 190  # MAV_COMP_ID_MISSIONPLANNER
AUTOPILOT_COMPONENT = 1  # MAV_COMP_ID_AUTOPILOT1
_OTHER_COMPONENT_GRACE_S = 2.0  # how long to wait for component 1 after another autopilot spoke
_ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED


def local_port(conn) -> int | None:
    """The local TCP/UDP port of a pymavlink connection (a listening TCP server's too)."""
    sock = getattr(conn, "listen", None) if isinstance(conn, mavutil.mavtcpin) else None
    if sock is None:
        sock = getattr(conn, "port", None)
    try:
        return int(sock.getsockname()[1]) if sock is not None else None
    except (OSError, AttributeError, TypeError, IndexError):
        return None


@dataclass(frozen=True)
class Target:
    """The autopilot we talk to, as its HEARTBEAT described it."""

    system: int
    component: int
    autopilot: int
    vehicle_type: int
    base_mode: int = 0  # from the HEARTBEAT that selected this target
    custom_mode: int = 0

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & _ARMED)

    @property
    def in_auto(self) -> bool:
        """Executing its mission (ArduPilot Rover AUTO, PX4 AUTO main mode), as last heard."""
        return is_auto(self.autopilot, self.custom_mode)

    @property
    def is_ardupilot(self) -> bool:
        return self.autopilot == Autopilot.ARDUPILOTMEGA

    @property
    def is_px4(self) -> bool:
        return self.autopilot == Autopilot.PX4

    @property
    def name(self) -> str:
        names = {Autopilot.ARDUPILOTMEGA: "ArduPilot", Autopilot.PX4: "PX4"}
        return names.get(self.autopilot, f"autopilot type {self.autopilot}")


def parse_connection(text: str, baud: int | None = None) -> tuple[str, int]:
    """``(device, baud)`` for pymavlink; raises ValueError on a malformed string."""
    text = text.strip()
    if "," in text and not text.startswith(("udp", "tcp")):
        device, _, b = text.rpartition(",")
        if not b.isdigit():
            raise ValueError(f"baud rate {b!r} in {text!r} is not a number")
        return device, int(b)
    m = _NET.match(text)
    if m:
        port = int(m.group(3))
        if not 0 < port < 65536:
            raise ValueError(f"port {port} in {text!r} is out of range")
        return text, baud or 57600
    if text.startswith(("udp", "tcp")):
        raise ValueError(
            f"{text!r}: expected udp:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or tcpin:HOST:PORT"
        )
    if not text:
        raise ValueError("empty connection string")
    return text, baud or 57600


class MavLink:
    """A pymavlink connection as the ground station: sends its HEARTBEAT, signs, filters.

    With a signing key every outgoing message is signed and unsigned incoming messages are
    dropped (except RADIO_STATUS, which radios inject unsigned).
    """

    def __init__(
        self,
        connection: str,
        *,
        baud: int | None = None,
        source_system: int = 255,
        source_component: int = GCS_COMPONENT,
        signing_key: SigningKey | None = None,
        mavlink1: bool = False,
        heartbeat_interval_s: float = 1.0,
    ) -> None:
        try:
            device, rate = parse_connection(connection, baud)
        except ValueError as exc:
            raise LinkError(str(exc)) from None
        if mavlink1 and signing_key is not None:
            raise LinkError("signing needs MAVLink 2; drop --mavlink1")
        self.connection = connection
        try:
            self._conn = mavutil.mavlink_connection(
                device,
                baud=rate,
                source_system=source_system,
                source_component=source_component,
                retries=0,
                autoreconnect=False,
            )
        except Exception as exc:  # pymavlink raises bare OSError/SerialException/ValueError
            raise LinkError(f"cannot open {connection}: {exc}") from None
        self._mavlink1 = mavlink1
        self._signed = signing_key is not None
        if signing_key is not None:
            setup_signing(self._conn, signing_key.secret, allow_unsigned_callback=allow_unsigned)
        self._hb_interval = heartbeat_interval_s
        self._next_hb = 0.0

    # ------------------------------------------------------------------ basics

    @property
    def source(self) -> tuple[int, int]:
        """Our (system, component) ids."""
        return self._conn.mav.srcSystem, self._conn.mav.srcComponent

    @property
    def local_port(self) -> int | None:
        """The local UDP/TCP port (for tests that inject traffic)."""
        return local_port(self._conn)

    @property
    def signed(self) -> bool:
        return self._signed

    @property
    def rejected(self) -> int:
        """Messages dropped for a missing or wrong signature."""
        s = self._conn.mav.signing
        return int(getattr(s, "reject_count", 0)) if self._signed else 0

    def send(self, msg) -> None:
        try:
            self._conn.mav.send(msg, force_mavlink1=self._mavlink1)
        except OSError as exc:
            raise LinkError(f"cannot send on {self.connection}: {exc}") from None

    def _heartbeat_if_due(self, now: float) -> None:
        if now >= self._next_hb and self._can_send():
            # On a fixed schedule, so that late wake-ups do not add up over a transfer; after
            # a stall of more than an interval, resume from now rather than send a burst.
            due = self._next_hb + self._hb_interval
            self._next_hb = due if due > now else now + self._hb_interval
            self.send(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_GCS,
                    mavlink.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mavlink.MAV_STATE_ACTIVE,
                    3,
                )
            )

    def _can_send(self) -> bool:
        c = self._conn
        if isinstance(c, mavutil.mavudp) and c.udp_server:
            return bool(c.clients)
        return True

    def recv(self, timeout_s: float):
        """The next valid message within ``timeout_s``, or None. Keeps our HEARTBEAT going."""
        deadline = time.monotonic() + max(timeout_s, 0.0)
        while True:
            now = time.monotonic()
            self._heartbeat_if_due(now)
            remaining = deadline - now
            wait = min(remaining, max(self._next_hb - now, 0.001))
            try:
                msg = self._conn.recv_match(blocking=wait > 0, timeout=max(wait, 0.0))
            except (OSError, ConnectionError) as exc:
                raise LinkError(f"link {self.connection} failed: {exc}") from None
            if msg is not None and msg.get_type() != "BAD_DATA":
                return msg
            if time.monotonic() >= deadline:
                return None

    def wait_heartbeat(
        self,
        timeout_s: float = 10.0,
        target_system: int | None = None,
        target_component: int | None = None,
    ) -> Target:
        """The autopilot to talk to: the first HEARTBEAT from one (or from the given ids).

        Without ``target_component``, component 1 (MAV_COMP_ID_AUTOPILOT1) is preferred: a
        companion computer or gimbal may also claim an autopilot type. Another component is
        taken only if component 1 stays silent for a couple of seconds after it.
        """
        deadline = time.monotonic() + timeout_s
        fallback: Target | None = None
        while (remaining := deadline - time.monotonic()) > 0:
            msg = self.recv(remaining)
            if msg is None or msg.get_type() != "HEARTBEAT":
                continue
            if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.type == mavlink.MAV_TYPE_GCS:
                continue
            if target_system is not None and msg.get_srcSystem() != target_system:
                continue
            comp = msg.get_srcComponent()
            if target_component is not None and comp != target_component:
                continue
            found = Target(
                msg.get_srcSystem(),
                comp,
                msg.autopilot,
                msg.type,
                int(msg.base_mode),
                int(msg.custom_mode),
            )
            if target_component is not None or comp == AUTOPILOT_COMPONENT:
                return found
            if fallback is None:
                fallback = found
                deadline = min(deadline, time.monotonic() + _OTHER_COMPONENT_GRACE_S)
        if fallback is not None:
            return fallback
        who = "an autopilot"
        if target_system is not None:
            who = f"system {target_system}" + (
                f" component {target_component}" if target_component is not None else ""
            )
        hint = ""
        if self._signed and self.rejected:
            hint = f"; {self.rejected} messages had no valid signature (wrong --signing-key?)"
        raise LinkError(
            f"no HEARTBEAT from {who} on {self.connection} within {timeout_s:g} s{hint}"
        )

    def close(self) -> None:
        try:
            self._conn.close()
        except OSError:
            pass

    def __enter__(self) -> MavLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"MavLink({self.connection!r}, signed={self._signed})"
