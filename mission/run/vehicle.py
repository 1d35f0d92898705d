"""The vehicle as the loop last heard it: a typed value, updated from its messages.

Kept apart from what the loop does with it, so every part (the policies, the handover, the
lifecycle) reads one state and none of them parses MAVLink fields itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from link.mavlink import mavutil
from link.mavlink.items import Autopilot
from link.mavlink.modes import Role, in_role, mode_name

mavlink = mavutil.mavlink


@dataclass
class VehicleState:
    autopilot: int = Autopilot.ARDUPILOTMEGA
    armed: bool = False
    mode: int = -1  # HEARTBEAT.custom_mode
    heartbeat_t: float | None = None  # vehicle time of the last HEARTBEAT
    mission_seq: int = -1  # MISSION_CURRENT.seq
    fix_type: int = 0  # GPS_RAW_INT
    satellites: int = 0
    sim_speed: float | None = None  # the simulator's SIM_SPEED, if it says
    epoch_offset_s: float | None = None  # Unix time - vehicle time (SYSTEM_TIME)
    statustexts: list[str] = field(default_factory=list)

    def on_heartbeat(self, msg: Any, now: float) -> None:
        self.heartbeat_t = now
        self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.mode = int(msg.custom_mode)

    def on_system_time(self, msg: Any) -> None:
        """The epoch offset, once (the log's clock must not jump once it is open)."""
        if msg.time_unix_usec and self.epoch_offset_s is None:
            self.epoch_offset_s = msg.time_unix_usec / 1e6 - msg.time_boot_ms / 1000.0

    def on_statustext(self, msg: Any) -> str:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        text = text.rstrip("\x00")
        self.statustexts.append(text)
        return text

    def on_gps_raw(self, msg: Any) -> None:
        self.fix_type = int(msg.fix_type)
        self.satellites = int(msg.satellites_visible)

    @property
    def mode_name(self) -> str:
        return mode_name(self.autopilot, self.mode)

    def in_mode(self, role: Role) -> bool:
        return in_role(self.autopilot, self.mode, role)
