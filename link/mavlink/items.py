"""Mission items as plain values, and the MAVLink enums the rest of the code names.

A :class:`MissionItem` is what travels in MISSION_ITEM_INT: latitude/longitude are integers
in degrees x 1e7 (the precision the wire carries), params are float32 on the wire.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import IntEnum

import numpy as np

from link.mavlink import mavutil

mavlink = mavutil.mavlink


class MissionType(IntEnum):
    MISSION = 0
    FENCE = 1
    RALLY = 2
    ALL = 255  # MISSION_CLEAR_ALL only; ArduPilot answers UNSUPPORTED to it, PX4 clears all three


# The lists a vehicle stores (MissionType.ALL is an operation, not a list).
STORED_TYPES = (MissionType.MISSION, MissionType.FENCE, MissionType.RALLY)


class Frame(IntEnum):
    GLOBAL = 0
    MISSION = 2  # no coordinates (DO_ commands)
    GLOBAL_RELATIVE_ALT = 3


# MAV_FRAMEs whose x/y are a latitude/longitude: GLOBAL, GLOBAL_RELATIVE_ALT, GLOBAL_INT,
# GLOBAL_RELATIVE_ALT_INT, GLOBAL_TERRAIN_ALT, GLOBAL_TERRAIN_ALT_INT.
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
INT32_MAX = 2**31 - 1  # MISSION_ITEM_INT x / y: "unset"


# Commands whose x/y are a location (ArduPilot AP_Mission::stored_in_location: NAV_WAYPOINT,
# LOITER_UNLIM/TURNS/TIME, LAND, TAKEOFF, CONTINUE_AND_CHANGE_ALT, LOITER_TO_ALT,
# SPLINE_WAYPOINT, GUIDED_ENABLE, VTOL_TAKEOFF/LAND, PAYLOAD_PLACE, DO_SET_HOME,
# DO_RETURN_PATH_START, DO_LAND_START, DO_GO_AROUND, DO_SET_ROI), and the fence and rally points.
LOCATION_COMMANDS = frozenset(
    {16, 17, 18, 19, 21, 22, 30, 31, 82, 92, 84, 85, 94, 179, 188, 189, 191, 201}
    | {5000, 5001, 5002, 5003, 5004, 5100}
)


def deg_e7(deg: float) -> int:
    """Degrees as the wire's integer degrees x 1e7 (nearest; about 1 cm of latitude)."""
    return int(round(float(deg) * 1e7))


class Cmd(IntEnum):
    NAV_WAYPOINT = 16
    DO_CHANGE_SPEED = 178
    DO_SET_REVERSE = 194  # ArduPilot Rover: param1 1 = drive backwards, 0 = forwards
    NAV_FENCE_RETURN_POINT = 5000
    NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
    NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002


class Autopilot(IntEnum):
    GENERIC = 0
    ARDUPILOTMEGA = 3
    INVALID = 8
    PX4 = 12


class MissionResult(IntEnum):
    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID = 5
    INVALID_PARAM1 = 6
    INVALID_PARAM2 = 7
    INVALID_PARAM3 = 8
    INVALID_PARAM4 = 9
    INVALID_PARAM5_X = 10
    INVALID_PARAM6_Y = 11
    INVALID_PARAM7 = 12
    INVALID_SEQUENCE = 13
    DENIED = 14
    OPERATION_CANCELLED = 15


# What each MAV_MISSION_RESULT means to someone holding the ground station.
RESULT_MESSAGES: dict[int, str] = {
    MissionResult.ACCEPTED: "mission accepted",
    MissionResult.ERROR: "the vehicle reported a generic mission error",
    MissionResult.UNSUPPORTED_FRAME: "the vehicle does not support the coordinate frame of an item",
    MissionResult.UNSUPPORTED: "the vehicle does not support a command in the mission",
    MissionResult.NO_SPACE: "the mission has more items than the vehicle can store",
    MissionResult.INVALID: "one of the item parameters is invalid",
    MissionResult.INVALID_PARAM1: "param1 of an item is invalid",
    MissionResult.INVALID_PARAM2: "param2 of an item is invalid",
    MissionResult.INVALID_PARAM3: "param3 of an item is invalid",
    MissionResult.INVALID_PARAM4: "param4 of an item is invalid",
    MissionResult.INVALID_PARAM5_X: "the latitude (x / param5) of an item is invalid",
    MissionResult.INVALID_PARAM6_Y: "the longitude (y / param6) of an item is invalid",
    MissionResult.INVALID_PARAM7: "the altitude (z / param7) of an item is invalid",
    MissionResult.INVALID_SEQUENCE: "an item arrived out of sequence",
    MissionResult.DENIED: "the vehicle is busy (another transfer in progress, or it refuses now)",
    MissionResult.OPERATION_CANCELLED: "the transfer was cancelled",
}


def result_name(code: int) -> str:
    try:
        return f"MAV_MISSION_{MissionResult(code).name}"
    except ValueError:
        return f"MAV_MISSION_RESULT {code}"


def describe_result(code: int) -> str:
    """``"MAV_MISSION_NO_SPACE: the mission has more items ..."`` for any code, known or not."""
    text = RESULT_MESSAGES.get(code, "unknown result code")
    return f"{result_name(code)}: {text}"


def _f32(v: float) -> float:
    return float(np.float32(v))


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT. ``x``/``y`` are degrees x 1e7 for global frames."""

    seq: int
    command: int
    frame: int = Frame.GLOBAL_RELATIVE_ALT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1
    current: int = 0
    mission_type: int = MissionType.MISSION

    @property
    def lat(self) -> float:
        return self.x / 1e7

    @property
    def lon(self) -> float:
        return self.y / 1e7

    @property
    def has_position(self) -> bool:
        """x/y are a latitude/longitude (not a DO_/CONDITION_ item's parameters)."""
        return self.frame in GLOBAL_FRAMES

    @classmethod
    def at(
        cls, lat: float, lon: float, command: int = 16, *, seq: int = 0, **fields
    ) -> MissionItem:
        """An item at (lat, lon) degrees; the one place degrees become degrees x 1e7."""
        return cls(seq=seq, command=command, x=deg_e7(lat), y=deg_e7(lon), **fields)

    def with_seq(self, seq: int) -> MissionItem:
        return replace(self, seq=seq)

    def wire(self) -> MissionItem:
        """The item as it comes back from the wire: float fields rounded to float32."""
        return replace(
            self,
            param1=_f32(self.param1),
            param2=_f32(self.param2),
            param3=_f32(self.param3),
            param4=_f32(self.param4),
            z=_f32(self.z),
        )

    def to_message(self, target_system: int, target_component: int):
        return mavlink.MAVLink_mission_item_int_message(
            target_system,
            target_component,
            self.seq,
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
            self.param1,
            self.param2,
            self.param3,
            self.param4,
            self.x,
            self.y,
            self.z,
            self.mission_type,
        )

    @classmethod
    def from_message(cls, msg) -> MissionItem:
        """From MISSION_ITEM_INT, or from the legacy float MISSION_ITEM (lat/lon rounded)."""
        if msg.get_type() == "MISSION_ITEM":
            # A NaN or infinite float lat/lon has no integer form: MAVLink's "unset" INT32_MAX
            # stands for it, so a downloaded mission can still be shown (and flagged).
            x, y = (deg_e7(v) if math.isfinite(v) else INT32_MAX for v in (msg.x, msg.y))
        else:
            x, y = int(msg.x), int(msg.y)
        return cls(
            seq=int(msg.seq),
            command=int(msg.command),
            frame=int(msg.frame),
            param1=float(msg.param1),
            param2=float(msg.param2),
            param3=float(msg.param3),
            param4=float(msg.param4),
            x=x,
            y=y,
            z=float(msg.z),
            autocontinue=int(msg.autocontinue),
            current=int(msg.current),
            mission_type=int(getattr(msg, "mission_type", 0) or 0),
        )

    def to_legacy_message(self, target_system: int, target_component: int):
        """MISSION_ITEM (float lat/lon), for vehicles asked with the legacy MISSION_REQUEST."""
        return mavlink.MAVLink_mission_item_message(
            target_system,
            target_component,
            self.seq,
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
            self.param1,
            self.param2,
            self.param3,
            self.param4,
            self.x / 1e7,
            self.y / 1e7,
            self.z,
            self.mission_type,
        )


def _same_float(a: float, b: float) -> bool:
    fa, fb = np.float32(a), np.float32(b)
    if math.isnan(fa) and math.isnan(fb):
        return True
    return bool(fa == fb)


def item_differences(
    sent: MissionItem,
    got: MissionItem,
    *,
    by_kind: bool = False,
    ignore: frozenset[str] = frozenset(),
) -> list[str]:
    """Fields in which a downloaded item differs from the uploaded one ([] when equal).

    ``by_kind`` compares the command only: ArduPilot returns its current home at seq 0.
    ``ignore`` names fields the vehicle does not store (see :func:`unstored_fields`).
    """
    if sent.command != got.command:
        return [f"command {sent.command} != {got.command}"]
    if by_kind:
        return []
    diffs = []
    for name in ("frame", "x", "y", "autocontinue", "mission_type"):
        if name not in ignore and getattr(sent, name) != getattr(got, name):
            diffs.append(f"{name} {getattr(sent, name)} != {getattr(got, name)}")
    for name in ("param1", "param2", "param3", "param4", "z"):
        if name not in ignore and not _same_float(getattr(sent, name), getattr(got, name)):
            diffs.append(f"{name} {getattr(sent, name)!r} != {getattr(got, name)!r}")
    return diffs


_FENCE_COMMANDS = frozenset({5000, 5001, 5002, 5003, 5004})  # MAV_CMD_NAV_FENCE_*


def unstored_fields(item: MissionItem, *, ardupilot: bool) -> frozenset[str]:
    """Fields of ``item`` a vehicle does not store, so a download cannot return them.

    The frame of an item without a position means nothing: ArduPilot sends it back as 0
    (AP_Mission::mission_cmd_to_mavlink_int sets frame 0 and only a location sets another).
    ArduPilot keeps only type, vertex count / radius and lat/lon of a fence item and sends it
    back with autocontinue, param2..4 and z zero (MissionItemProtocol_Fence.cpp,
    get_item_as_mission_item).
    """
    out: set[str] = set()
    if not item.has_position:
        out.add("frame")
    if ardupilot and (item.mission_type == MissionType.FENCE or item.command in _FENCE_COMMANDS):
        out.update(("frame", "autocontinue", "param2", "param3", "param4", "z"))
    return frozenset(out)


def renumber(items: list[MissionItem]) -> list[MissionItem]:
    """Items with seq 0..n-1 in list order (a slice of a mission becomes a mission)."""
    return [it if it.seq == i else it.with_seq(i) for i, it in enumerate(items)]
