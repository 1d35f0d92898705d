"""Mode numbers per autopilot, taken from pymavlink's tables: the one home for them.

ArduPilot Rover puts its mode number in HEARTBEAT.custom_mode (``mavutil.mode_mapping_rover``);
PX4 packs a main mode into bits 16..23 and a sub mode into bits 24..31 of it
(``mavutil.px4_map``). The loop, the simulator and the connection's ``Target`` all read modes
from here, so a number is written down nowhere else. A mode is asked for by its role
(:class:`Role`: hold still, run the mission), which each autopilot names differently.
"""

from __future__ import annotations

from enum import Enum, IntEnum

from link.mavlink import mavutil
from link.mavlink.items import Autopilot

mavlink = mavutil.mavlink

#: ArduPilot Rover: custom_mode -> name, as pymavlink knows them.
ROVER_MODE_NAMES: dict[int, str] = dict(mavutil.mode_mapping_rover)
_ROVER_NUMBERS = {name: number for number, name in ROVER_MODE_NAMES.items()}


class RoverMode(IntEnum):
    """The ArduPilot Rover modes this project drives (numbers from pymavlink)."""

    MANUAL = _ROVER_NUMBERS["MANUAL"]
    HOLD = _ROVER_NUMBERS["HOLD"]
    AUTO = _ROVER_NUMBERS["AUTO"]


PX4_MAIN_AUTO = mavutil.PX4_CUSTOM_MAIN_MODE_AUTO  # PX4 main mode AUTO (bits 16..23)


class Role(Enum):
    """What a mode is for; :func:`set_mode_params` turns it into each autopilot's mode."""

    HOLD = "hold"  # stand still where it is
    MISSION = "mission"  # run the uploaded mission


_ARDUPILOT_ROLE = {Role.HOLD: "HOLD", Role.MISSION: "AUTO"}
_PX4_ROLE = {Role.HOLD: "LOITER", Role.MISSION: "MISSION"}  # AUTO_LOITER, AUTO_MISSION


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT.custom_mode for a main and sub mode (px4_custom_mode.h)."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def px4_main_mode(custom_mode: int) -> int:
    return (int(custom_mode) >> 16) & 0xFF


def _px4_modes() -> dict[str, int]:
    return {
        name: px4_custom_mode(main, sub) for name, (_base, main, sub) in mavutil.px4_map.items()
    }


def custom_mode(autopilot: int, role: Role) -> int:
    """HEARTBEAT.custom_mode of the autopilot in the mode for ``role`` (any autopilot but PX4
    is taken for ArduPilot Rover: the only other table a rover here speaks)."""
    if autopilot == Autopilot.PX4:
        return _px4_modes()[_PX4_ROLE[role]]
    return _ROVER_NUMBERS[_ARDUPILOT_ROLE[role]]


def set_mode_params(autopilot: int, role: Role) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE's param1..3 (base mode flags, custom mode, custom sub mode)."""
    flags = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if autopilot == Autopilot.PX4:
        _base, main, sub = mavutil.px4_map[_PX4_ROLE[role]]
        return flags, float(main), float(sub)
    return flags, float(custom_mode(autopilot, role)), 0.0


def in_role(autopilot: int, mode: int, role: Role) -> bool:
    """The vehicle's custom_mode is the mode for ``role``."""
    return int(mode) == custom_mode(autopilot, role)


def is_auto(autopilot: int, mode: int) -> bool:
    """Executing its mission (ArduPilot Rover AUTO, any PX4 AUTO sub mode), as last heard."""
    if autopilot == Autopilot.ARDUPILOTMEGA:
        return int(mode) == RoverMode.AUTO
    if autopilot == Autopilot.PX4:
        return px4_main_mode(mode) == PX4_MAIN_AUTO
    return False


def mode_name(autopilot: int, mode: int) -> str:
    """The mode's name as the autopilot calls it, else its number as text."""
    if autopilot == Autopilot.PX4:
        names = {v: k for k, v in _px4_modes().items()}
        return names.get(int(mode), str(int(mode)))
    return ROVER_MODE_NAMES.get(int(mode), str(int(mode)))
