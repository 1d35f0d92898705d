"""The autopilot parameters the simulated rover models, and the MAVLink parameter protocol.

Each :class:`ParamDef` names an ArduPilot Rover parameter, its MAVLink type, the range the
simulator accepts and the :class:`~link.sim.rover.RoverConfig` field it *is* (a dotted path:
``follower.wp_radius_m``). The value lives in that field only, so a PARAM_SET changes what the
simulator does (the rover re-reads its config), and the default is whatever the config was
built with (``--wp-radius``, robot.toml speeds, ...). Names, types and meanings follow
ArduPilot Rover (ardupilot.org/rover/docs/parameters.html); the simulator's defaults differ
where the plan needs them (WP_RADIUS 0.25 m, not 2 m) and are listed in docs/sim.md.

The protocol (mavlink.io/en/services/parameter.html, as ArduPilot answers it, GCS_Param.cpp):
PARAM_REQUEST_LIST streams one PARAM_VALUE per parameter with ``param_count`` and
``param_index``; PARAM_REQUEST_READ by index answers one PARAM_VALUE with that index, by name
(``param_index`` -1) one whose ``param_index`` is -1 (65535 on the wire: ArduPilot echoes the
request's index), an unknown one nothing; PARAM_SET answers the PARAM_VALUE now in force with
``param_index`` -1 too (AP_Param's set-and-notify, GCS::send_parameter_value). ArduPilot
sends every value as a float holding the number (C cast: MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT /
PARAM_ENCODE_C_CAST) with ``param_type`` the real type, and stores a float set into an integer
parameter as AP_Param::set_float does: 0.01 added away from zero, then truncated (1.6 -> 1,
1.999 -> 2, -0.5 -> 0). Departure from ArduPilot, for safety of the simulation: a value
outside the range below (or NaN: ArduPilot ignores it silently) is not stored; the answer
carries the unchanged value and a STATUSTEXT says why, so a ground station sees the set did
not take.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from link.mavlink import mavutil

mavlink = mavutil.mavlink
NO_INDEX = 65535  # param_index -1 as the uint16 on the wire

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
_INT_TYPES = frozenset({INT8, INT16, mavlink.MAV_PARAM_TYPE_INT32})


@dataclass(frozen=True)
class ParamDef:
    name: str  # the ArduPilot name (<= 16 characters)
    ptype: int  # MAV_PARAM_TYPE_*
    lo: float  # inclusive range the simulator accepts
    hi: float
    field: str  # RoverConfig attribute path it is stored in
    meaning: str  # what it does in the simulator (docs/sim.md repeats this)

    @property
    def is_int(self) -> bool:
        return self.ptype in _INT_TYPES


PARAMS: tuple[ParamDef, ...] = (
    ParamDef(
        "WP_RADIUS", REAL32, 0.01, 100.0, "follower.wp_radius_m", "waypoint acceptance radius, m"
    ),
    ParamDef(
        "WP_SPEED",
        REAL32,
        0.0,
        10.0,
        "wp_speed_mps",
        "mission speed while no DO_CHANGE_SPEED is in force, m/s (0: CRUISE_SPEED)",
    ),
    ParamDef(
        "CRUISE_SPEED", REAL32, 0.05, 10.0, "cruise_speed_mps", "the speed used when WP_SPEED is 0"
    ),
    ParamDef("ATC_ACCEL_MAX", REAL32, 0.05, 10.0, "limits.accel_mps2", "acceleration, m/s/s"),
    ParamDef("ATC_DECEL_MAX", REAL32, 0.05, 10.0, "limits.decel_mps2", "deceleration, m/s/s"),
    ParamDef(
        "FS_GCS_ENABLE",
        INT8,
        0,
        2,
        "fs_gcs_enable",
        "GCS failsafe: 0 off, 1 on, 2 on but AUTO carries on",
    ),
    ParamDef(
        "FS_GCS_TIMEOUT",
        REAL32,
        2.0,
        1e6,
        "fs_gcs_timeout_s",
        "no HEARTBEAT from SYSID_MYGCS for this long starts the GCS failsafe, s",
    ),
    ParamDef(
        "FS_TIMEOUT",
        REAL32,
        1.0,
        100.0,
        "fs_timeout_s",
        "a failsafe event must last this long before its action, s",
    ),
    ParamDef(
        "FS_ACTION",
        INT8,
        0,
        5,
        "fs_action",
        "failsafe action: 0 none, 2 Hold, 5 disarm; 1, 3, 4 (RTL, SmartRTL) Hold (not modelled)",
    ),
    ParamDef(
        "SYSID_MYGCS",
        INT16,
        1,
        255,
        "sysid_mygcs",
        "the system id whose HEARTBEAT the GCS failsafe watches",
    ),
)
BY_NAME = {p.name: p for p in PARAMS}


def _get(obj, path: str):
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _replaced(obj, path: str, value):
    """``obj`` (a frozen or plain dataclass) with the field at ``path`` set to ``value``."""
    head, _, rest = path.partition(".")
    if rest:
        return dataclasses.replace(obj, **{head: _replaced(getattr(obj, head), rest, value)})
    return dataclasses.replace(obj, **{head: value})


class ParamTable:
    """The parameters over a config object; ``config`` is replaced, never mutated, on a set."""

    def __init__(self, config) -> None:
        self.config = config

    def value(self, name: str) -> float:
        return float(_get(self.config, BY_NAME[name].field))

    def check(self, name: str, value: float) -> str:
        """Why ``value`` cannot be set ("" if it can)."""
        p = BY_NAME.get(name)
        if p is None:
            return f"{name}: no such parameter"
        if not math.isfinite(value):
            return f"{name}: {value} is not a number"
        v = as_int(value) if p.is_int else value
        if not p.lo <= v <= p.hi:
            return f"{name}: {value:g} outside {p.lo:g}..{p.hi:g}"
        return ""

    def set(self, name: str, value: float) -> str:
        """Store ``value`` (ints as :func:`as_int`, as ArduPilot); returns why not ("" if stored).

        Raises nothing: a refusal is for the ground station to see.
        """
        why = self.check(name, value)
        if why:
            return why
        p = BY_NAME[name]
        stored = as_int(value) if p.is_int else float(value)
        try:
            self.config = _replaced(self.config, p.field, stored)
        except ValueError as exc:  # a dataclass's own check (e.g. CarLimits)
            return f"{name}: {exc}"
        return ""

    # -- MAVLink ---------------------------------------------------------------------------

    def message(self, index: int, *, wire_index: int | None = None):
        """PARAM_VALUE of parameter ``index``; ``wire_index`` the ``param_index`` sent (default
        ``index``; :data:`NO_INDEX` for answers to a read by name and to a set)."""
        p = PARAMS[index]
        sent = index if wire_index is None else wire_index
        return mavlink.MAVLink_param_value_message(
            p.name.encode(), self.value(p.name), p.ptype, len(PARAMS), sent
        )

    def index_of(self, name: str) -> int | None:
        for i, p in enumerate(PARAMS):
            if p.name == name:
                return i
        return None


def as_int(value: float) -> int:
    """A float as ArduPilot stores it in an integer parameter (AP_Param::set_float): 0.01
    added away from zero, so 2.9999 from a float32 round trip is 3, then truncated."""
    return math.trunc(value + (-0.01 if value < 0 else 0.01))


def param_name(raw) -> str:
    """PARAM_*.param_id as text (pymavlink gives str or bytes, NUL-padded to 16)."""
    if isinstance(raw, bytes | bytearray):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0].strip()
