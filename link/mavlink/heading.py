"""THE conversion between MAVLink headings and the plan's yaw; nothing else converts angles.

The plan (and every ENU quantity in this project) measures yaw in radians counter-clockwise
from east. MAVLink measures clockwise from north: ATTITUDE.yaw in radians (-pi..pi],
GLOBAL_POSITION_INT.hdg and GPS_RAW_INT.cog in centidegrees 0..35999 (65535 = unknown),
VFR_HUD.heading in whole degrees. Both are the same rotation read from opposite ends:
``heading = pi/2 - yaw``, an involution, so one formula converts both ways. Rates flip sign
(ATTITUDE.yawspeed is clockwise-positive). Velocities: ENU (east, north, up) <-> NED.
All functions accept scalars or numpy arrays.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from geodesy.angles import float_if_scalar as _out
from geodesy.angles import wrap_2pi, wrap_pi  # re-exported: link/sim uses them from here

UNKNOWN_CDEG = 65535  # MAVLink's "heading unknown" for hdg / cog


def mavlink_yaw_from_plan_yaw(yaw: ArrayLike):
    """Plan yaw (rad, CCW from east) -> ATTITUDE.yaw (rad, CW from north, (-pi, pi])."""
    return wrap_pi(np.pi / 2.0 - np.asarray(yaw, dtype=float))


def plan_yaw_from_mavlink_yaw(mav_yaw: ArrayLike):
    """ATTITUDE.yaw (rad, CW from north) -> plan yaw (rad, CCW from east, (-pi, pi])."""
    return wrap_pi(np.pi / 2.0 - np.asarray(mav_yaw, dtype=float))


def heading_deg_from_plan_yaw(yaw: ArrayLike):
    """Plan yaw (rad) -> compass heading in degrees [0, 360), CW from north."""
    return _out(np.degrees(wrap_2pi(np.pi / 2.0 - np.asarray(yaw, dtype=float))) % 360.0)


def plan_yaw_from_heading_deg(heading_deg: ArrayLike):
    """Compass heading (deg, CW from north) -> plan yaw (rad, (-pi, pi])."""
    return wrap_pi(np.pi / 2.0 - np.radians(np.asarray(heading_deg, dtype=float)))


def cdeg_from_plan_yaw(yaw: ArrayLike):
    """Plan yaw -> centidegrees 0..35999 for GLOBAL_POSITION_INT.hdg / GPS_RAW_INT.cog."""
    c = np.rint(np.asarray(heading_deg_from_plan_yaw(yaw)) * 100.0).astype(np.int64) % 36000
    return int(c) if np.ndim(c) == 0 else c


def plan_yaw_from_cdeg(cdeg: ArrayLike):
    """Centidegrees (CW from north) -> plan yaw; 65535 (unknown) -> NaN."""
    c = np.asarray(cdeg, dtype=float)
    yaw = np.asarray(plan_yaw_from_heading_deg(c / 100.0), dtype=float)
    return _out(np.where(c == UNKNOWN_CDEG, np.nan, yaw))


def mavlink_rate_from_plan_rate(yaw_rate: ArrayLike):
    """Yaw rate CCW-positive (rad/s) -> ATTITUDE.yawspeed, CW-positive (and back)."""
    return _out(-np.asarray(yaw_rate, dtype=float))


plan_rate_from_mavlink_rate = mavlink_rate_from_plan_rate


def ned_from_enu(east: ArrayLike, north: ArrayLike, up: ArrayLike = 0.0):
    """ENU vector -> (north, east, down)."""
    e, n, u = (np.asarray(v, dtype=float) for v in (east, north, up))
    return _out(n), _out(e), _out(-u)


def enu_from_ned(north: ArrayLike, east: ArrayLike, down: ArrayLike = 0.0):
    """NED vector -> (east, north, up)."""
    n, e, d = (np.asarray(v, dtype=float) for v in (north, east, down))
    return _out(e), _out(n), _out(-d)
