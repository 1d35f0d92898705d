"""The simulated ArduPilot Rover: MAVLink vehicle, mission server host, telemetry, main loop.

:class:`Rover` is the vehicle without sockets: :meth:`Rover.handle` reacts to one received
message, :meth:`Rover.step` advances the simulated clock, the car, the GNSS and the mission by
``dt`` and returns what the vehicle sends in that time. Tests drive it directly and
deterministically. :class:`RoverHost` puts it on pymavlink connections (and an optional
in-process CAN tool simulator), paces the steps against wall time with the speed-up and stops
on request, after ``duration_s`` simulated seconds, or when the mission is done.

What it emulates (see docs/sim.md): HEARTBEAT as MAV_TYPE_GROUND_ROVER /
MAV_AUTOPILOT_ARDUPILOTMEGA with Rover custom modes (MANUAL 0, HOLD 4, AUTO 10); the mission
protocol through :class:`link.mavlink.mission_server.MissionServer` (ArduPilot flavour, home at
seq 0); COMMAND_LONG / COMMAND_INT: COMPONENT_ARM_DISARM, DO_SET_MODE, MISSION_START,
DO_SET_MISSION_CURRENT, DO_CHANGE_SPEED; the SET_MODE message; telemetry GLOBAL_POSITION_INT,
GPS_RAW_INT, ATTITUDE, SYS_STATUS, SYSTEM_TIME, MISSION_CURRENT, MISSION_ITEM_REACHED. As a
ground station sees it (docs/sim.md): AUTOPILOT_VERSION with the capability bits it supports
(REQUEST_AUTOPILOT_CAPABILITIES, REQUEST_MESSAGE), HOME_POSITION, the parameter protocol for
the parameters in :mod:`link.sim.params`, SYS_STATUS health bits as ArduPilot sets them, and
ArduPilot's GCS failsafe (FS_GCS_ENABLE) on the simulated clock.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import select
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from link.mavlink import mavutil
from link.mavlink.backlog import recv_msg
from link.mavlink.heading import (
    cdeg_from_plan_yaw,
    mavlink_rate_from_plan_rate,
    mavlink_yaw_from_plan_yaw,
)
from link.mavlink.items import MissionType, deg_e7
from link.mavlink.mission_server import MissionServer, ServerConfig, default_item_check
from link.mavlink.modes import ROVER_MODE_NAMES, RoverMode
from link.sim import lockstep as lockstep_msgs
from link.sim.clock import SimClock
from link.sim.follower import Event, FollowerConfig, MissionExecutor
from link.sim.gnss import Gnss, GnssConfig, GnssFix
from link.sim.lockstep import LockstepGate
from link.sim.params import NO_INDEX, PARAMS, ParamTable, param_name
from link.sim.vehicle import Car, CarLimits, CarState

mavlink = mavutil.mavlink


class Mode:
    """ArduPilot Rover custom_mode numbers (the ones this simulator drives), from
    :mod:`link.mavlink.modes`."""

    MANUAL = int(RoverMode.MANUAL)
    HOLD = int(RoverMode.HOLD)
    AUTO = int(RoverMode.AUTO)

    NAMES = {m: ROVER_MODE_NAMES[m] for m in (MANUAL, HOLD, AUTO)}


FORCE_ARM_MAGIC = 21196  # COMPONENT_ARM_DISARM param2 that skips the pre-arm checks
_SENSOR_GPS = mavlink.MAV_SYS_STATUS_SENSOR_GPS
_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
_FENCE = mavlink.MAV_SYS_STATUS_GEOFENCE
_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | _SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | _PREARM
)
# What the simulator does of ArduPilot Rover's AUTOPILOT_VERSION.capabilities
# (GCS_MAVLINK_Rover::capabilities + GCS_MAVLINK::capabilities): both mission item kinds,
# C-cast float parameters, COMMAND_INT, MAVLink 2, fence and rally storage. Not claimed:
# SET_POSITION_TARGET_* / SET_ATTITUDE_TARGET (no GUIDED mode), FTP, compass calibration.
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
FIRMWARE_VERSION = (4, 5, 0)  # the ArduPilot Rover release whose behaviour is modelled
_CUSTOM_VERSION = b"wmsim\x00\x00\x00"  # flight_custom_version: 8 bytes (a git hash on AP)
# COMMAND_LONG / COMMAND_INT parameters (1-based) each handled command reads: a NaN or an
# infinity there is refused (DENIED); MAVLink lets unused parameters be NaN.
_USED_PARAMS = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: (1, 2),
    mavlink.MAV_CMD_DO_SET_MODE: (1, 2),
    mavlink.MAV_CMD_MISSION_START: (1, 2),
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: (1,),
    mavlink.MAV_CMD_DO_CHANGE_SPEED: (2,),
    mavlink.MAV_CMD_REQUEST_MESSAGE: (1,),
}


class Frame(Protocol):
    """Geodetic <-> local ENU, e.g. :class:`geodesy.TopocentricFrame` (mission.geo.EnuFrame is one)."""

    def to_enu(self, lat, lon, alt=None): ...

    def to_geodetic(self, x, y, z=None): ...


@dataclass
class RoverConfig:
    start_xy: tuple[float, float] = (0.0, 0.0)  # ENU metres in ``frame``
    start_yaw: float = 0.0  # rad, CCW from east
    limits: CarLimits = field(default_factory=CarLimits)
    follower: FollowerConfig = field(default_factory=FollowerConfig)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    telemetry_hz: float = 10.0  # position, attitude, GPS, SYS_STATUS, MISSION_CURRENT
    heartbeat_hz: float = 1.0
    capacity: int = 700  # mission items accepted, home included
    system_id: int = 1
    component_id: int = 1
    link_timeout_scale: float = 1.0  # mission-protocol timeouts x this (the host: speed-up)
    # Parameters (link/sim/params.py gives each its ArduPilot name)
    wp_speed_mps: float | None = None  # WP_SPEED; None: follower.default_speed_mps
    cruise_speed_mps: float | None = None  # CRUISE_SPEED (used while WP_SPEED is 0)
    fs_gcs_enable: int = 1  # FS_GCS_ENABLE (ArduPilot's default is 0: set it, docs/run.md)
    fs_gcs_timeout_s: float = 5.0  # FS_GCS_TIMEOUT, simulated seconds
    fs_timeout_s: float = 1.5  # FS_TIMEOUT
    fs_action: int = 2  # FS_ACTION: Hold
    sysid_mygcs: int = 255  # SYSID_MYGCS

    def __post_init__(self) -> None:
        if not self.telemetry_hz > 0 or not self.heartbeat_hz > 0:
            raise ValueError("telemetry and heartbeat rates must be positive")
        if self.capacity < 2:
            raise ValueError("capacity must hold home and at least one item")
        if self.wp_speed_mps is None:
            self.wp_speed_mps = self.follower.default_speed_mps
        if self.cruise_speed_mps is None:
            self.cruise_speed_mps = self.wp_speed_mps or self.follower.default_speed_mps

    @property
    def mission_speed_mps(self) -> float:
        """The default mission speed: WP_SPEED, or CRUISE_SPEED when WP_SPEED is 0."""
        return self.wp_speed_mps if self.wp_speed_mps else self.cruise_speed_mps


class Rover:
    """The vehicle; every time it uses is ``clock``'s (simulated seconds)."""

    def __init__(self, config: RoverConfig, frame: Frame, clock: SimClock | None = None) -> None:
        self.params = ParamTable(config)
        self.frame = frame
        self.clock = clock or SimClock()
        x0, y0 = config.start_xy
        self.car = Car(config.limits, CarState(x0, y0, config.start_yaw))
        self.gnss = Gnss(config.gnss)
        self.fix: GnssFix = self.gnss.update(self.clock.now(), x0, y0)
        self._est_offset = self.gnss.error  # autopilot estimate = truth + this
        scale = max(config.link_timeout_scale, 1.0)
        home_lat, home_lon, home_alt = self._geodetic(x0, y0)
        self.server = MissionServer(
            ServerConfig(
                flavour="ardupilot",
                system_id=config.system_id,
                component_id=config.component_id,
                capacity=config.capacity,
                # A lost item is asked for again after 0.25 s, or 40 ms of wall time when the
                # clock runs fast: a loopback companion answers in a few ms, so waiting a
                # quarter of a wall second per lost item made uploads under loss crawl.
                request_timeout_s=max(0.25, 0.04 * scale),
                transfer_timeout_s=5.0 * scale,
                current_interval_s=1.0 / config.telemetry_hz,
                home=(home_lat, home_lon, home_alt),
                item_check=default_item_check,  # DO_SET_REVERSE is a supported command
            )
        )
        self.executor = MissionExecutor(config.follower, home_at_zero=True)
        self._apply_config()
        self.armed = False
        self.mode = Mode.HOLD
        self.mission_done = False
        self.reached: list[int] = []  # every MISSION_ITEM_REACHED sent, in order
        self.statustexts: list[str] = []
        self._pending: list = []  # produced by a mode change, sent with the next step
        self._mission_sig = self._signature()
        t = self.clock.now()
        self._next_hb = t
        self._next_telemetry = t
        self._next_time = t
        self._origin_alt = home_alt
        # GCS failsafe (ArduPilot Rover's gcs_failsafe_check / failsafe_trigger)
        self._gcs_seen_t: float | None = None  # last HEARTBEAT from SYSID_MYGCS
        self._fs_start_t: float | None = None  # when the failsafe event began
        self.failsafe_triggered = False
        self.refused_commands = 0  # COMMAND_* refused for a non-finite parameter

    @property
    def config(self) -> RoverConfig:
        """The configuration in force (parameters write into it)."""
        return self.params.config

    def _apply_config(self) -> None:
        """Make the parts follow the parameters (after construction and every PARAM_SET)."""
        cfg = self.config
        new = cfg.mission_speed_mps
        self.executor.config = dataclasses.replace(cfg.follower, default_speed_mps=new)
        if not self.executor.speed_override:  # no DO_CHANGE_SPEED in force: follow WP_SPEED
            self.executor.speed_mps = new
        self.car.limits = cfg.limits

    # -- geometry ----------------------------------------------------------------------

    def _geodetic(self, x: float, y: float) -> tuple[float, float, float]:
        lat, lon, alt = self.frame.to_geodetic(x, y)
        return float(lat), float(lon), float(alt)

    def _enu(self, lat: float, lon: float) -> tuple[float, float]:
        x, y, _ = self.frame.to_enu(lat, lon)
        return float(x), float(y)

    def true_pose(self, _t: float | None = None) -> tuple[float, float, float]:
        """Ground-truth antenna pose (x, y, yaw) in ENU; the CAN tool's ``truth_pose``."""
        return self.car.state.pose()

    def odometer(self) -> float:
        """Metres driven: what a wheel encoder on the tool measures (the CAN tool's odometer)."""
        return self.car.state.odometer_m

    def estimated_pose(self) -> tuple[float, float, float]:
        """What the autopilot believes: GNSS position (held offset in a dropout), true yaw."""
        s = self.car.state
        return (s.x + self._est_offset[0], s.y + self._est_offset[1], s.yaw)

    # -- receiving ---------------------------------------------------------------------

    def _signature(self) -> tuple[int, int]:
        st = self.server.stats
        return (st.uploads_completed, st.received.get("MISSION_CLEAR_ALL", 0))

    def handle(self, msg) -> list:
        """React to one received message; returns the messages to send."""
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return []
        now = self.clock.now()
        out: list = []
        if mtype == "HEARTBEAT" and msg.get_srcSystem() == self.config.sysid_mygcs:
            self._gcs_seen_t = now  # GCS_MAVLINK::handle_heartbeat: sysid_mygcs_seen()
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_me(msg):
                out += self._on_command(msg)
            return out
        if mtype in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            if self._for_me(msg):
                out += self._on_param(msg)
            return out
        if mtype == "SET_MODE":
            if msg.target_system == self.config.system_id:
                ok, text = self._set_mode(int(msg.custom_mode))
                # ArduPilot answers the SET_MODE message with a COMMAND_ACK for message id 11.
                out.append(
                    mavlink.MAVLink_command_ack_message(
                        mavlink.MAVLINK_MSG_ID_SET_MODE,
                        mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_FAILED,
                        0,
                        0,
                        msg.get_srcSystem(),
                        msg.get_srcComponent(),
                    )
                )
                if text:
                    out.append(self._text(text))
            return out
        before_current = self.server.current
        out += self.server.handle(msg, now)
        sig = self._signature()
        if sig != self._mission_sig:  # an upload completed or the mission was cleared
            self._mission_sig = sig
            out += self._load_mission()
        elif mtype == "MISSION_SET_CURRENT" and self.server.current != before_current:
            out += self._emit(self.executor.set_current(self.server.current, self._est_xy()))
        return out

    def _for_me(self, msg) -> bool:
        return msg.target_system in (0, self.config.system_id) and msg.target_component in (
            0,
            self.config.component_id,
        )

    def _load_mission(self) -> list:
        items = self.server.items(MissionType.MISSION)
        running = self.executor.running
        self.executor.load(items, self._enu)
        self.mission_done = False
        if running and self.mode == Mode.AUTO:
            # ArduPilot restarts the active command when the mission changes under it.
            return self._emit(self.executor.start(self.server.current, self._est_xy()))
        self.executor.current = self.server.current
        return []

    def _est_xy(self) -> tuple[float, float]:
        x, y, _ = self.estimated_pose()
        return (x, y)

    def _ack(self, msg, result: int) -> object:
        return mavlink.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _on_command(self, msg) -> list:
        cmd = int(msg.command)
        params = [float(getattr(msg, f"param{i}")) for i in range(1, 5)]
        used = _USED_PARAMS.get(cmd, ())
        if any(not math.isfinite(params[i - 1]) for i in used):
            self.refused_commands += 1
            text = f"Command {cmd}: parameter not a number"
            return [self._ack(msg, mavlink.MAV_RESULT_DENIED), self._text(text)]
        p1, p2 = params[0], params[1]
        out: list = []
        result = mavlink.MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            out.append(self.autopilot_version())
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            reply = self._requested(int(p1))
            if reply is None:
                result = mavlink.MAV_RESULT_FAILED  # GCS_MAVLINK: no such message to send
            else:
                out.append(reply)
        elif cmd == mavlink.MAV_CMD_GET_HOME_POSITION:
            out.append(self.home_position())
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result, text = self._arm(p1 >= 0.5, int(round(p2)) == FORCE_ARM_MAGIC)
            if text:
                out.append(self._text(text))
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = mavlink.MAV_RESULT_UNSUPPORTED
            else:
                ok, text = self._set_mode(int(round(p2)))
                result = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_FAILED
                if text:
                    out.append(self._text(text))
        elif cmd == mavlink.MAV_CMD_MISSION_START:
            if p1 != 0 or p2 != 0:
                # ArduPilot does not run partial missions: set the current item first.
                result = mavlink.MAV_RESULT_DENIED
                out.append(self._text("MISSION_START: first/last item unsupported"))
            else:
                ok, text = self._set_mode(Mode.AUTO, restart=True)
                result = mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_FAILED
                if text:
                    out.append(self._text(text))
        elif cmd == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(round(p1))
            total = len(self.server.items(MissionType.MISSION))
            seq = max(seq, 1)  # seq 0 is home: ArduPilot goes to the first real item
            if seq >= total:
                result = mavlink.MAV_RESULT_DENIED
                out.append(self._text(f"Mission seq {seq} out of range"))
            else:
                out += self.server.set_current(seq, self.clock.now())
                out += self._emit(self.executor.set_current(seq, self._est_xy()))
                self.mission_done = False
        elif cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if p2 > 0:
                self.executor.change_speed(p2)
            else:
                result = mavlink.MAV_RESULT_DENIED
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        return [self._ack(msg, result), *out]

    def _on_param(self, msg) -> list:
        """The parameter protocol, as ArduPilot answers it (link/sim/params.py)."""
        table = self.params
        mtype = msg.get_type()
        if mtype == "PARAM_REQUEST_LIST":
            return [table.message(i) for i in range(len(PARAMS))]
        if mtype == "PARAM_REQUEST_READ":
            index = int(msg.param_index)
            if index >= 0:
                return [table.message(index)] if index < len(PARAMS) else []
            found = table.index_of(param_name(msg.param_id))  # by name: index -1 echoed
            return [] if found is None else [table.message(found, wire_index=NO_INDEX)]
        name = param_name(msg.param_id)  # PARAM_SET
        index = table.index_of(name)
        if index is None:
            return []  # ArduPilot ignores a set of a parameter it does not have
        why = self.set_param(name, float(msg.param_value))
        out = [table.message(index, wire_index=NO_INDEX)]  # as ArduPilot's set-and-notify
        if why:
            out.append(self._text(why, mavlink.MAV_SEVERITY_WARNING))
        return out

    def set_param(self, name: str, value: float) -> str:
        """Set a parameter as PARAM_SET does; returns why not ("" when in force)."""
        why = self.params.set(name, value)
        if not why:
            self._apply_config()
        return why

    def autopilot_version(self):
        major, minor, patch = FIRMWARE_VERSION
        version = (
            (major << 24) | (minor << 16) | (patch << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL
        )
        return mavlink.MAVLink_autopilot_version_message(
            CAPABILITIES,
            version,
            0,
            0,
            0,
            list(_CUSTOM_VERSION),
            [0] * 8,
            [0] * 8,
            0,
            0,
            0x5753494D00000000 | self.config.system_id,  # "WSIM" + system id
        )

    def home_position(self):
        lat, lon, alt = self.server.config.home
        return mavlink.MAVLink_home_position_message(
            deg_e7(lat),
            deg_e7(lon),
            int(round(alt * 1000)),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(round(self.clock.now() * 1e6)),
        )

    def _requested(self, msg_id: int):
        """MAV_CMD_REQUEST_MESSAGE: the message with this id now, or None (not sent here)."""
        makers = {
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw,
            mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: lambda: self.system_time()[0],
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda: self.telemetry()[0],
            mavlink.MAVLINK_MSG_ID_ATTITUDE: lambda: self.telemetry()[1],
            mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: lambda: self.server.set_current(
                self.server.current, self.clock.now()
            )[0],
        }
        make = makers.get(msg_id)
        return make() if make is not None else None

    def _arm(self, arm: bool, force: bool) -> tuple[int, str]:
        if not arm:
            self.armed = False
            return mavlink.MAV_RESULT_ACCEPTED, "Throttle disarmed"
        if self.armed:
            return mavlink.MAV_RESULT_ACCEPTED, ""
        if not force and not self.fix.valid:
            return mavlink.MAV_RESULT_FAILED, "PreArm: GPS 1: Bad fix"
        self.armed = True
        return mavlink.MAV_RESULT_ACCEPTED, "Throttle armed"

    def _set_mode(self, mode: int, *, restart: bool = False) -> tuple[bool, str]:
        if mode not in Mode.NAMES:
            return False, f"Mode {mode} not supported by the simulator"
        if mode == Mode.AUTO:
            if not self.executor.has_mission:
                return False, "No Mission. Can't set AUTO."
            if self.mode != Mode.AUTO or restart or not self.executor.running:
                if self.mode != Mode.AUTO:  # entering AUTO: WP_SPEED until a DO_CHANGE_SPEED
                    self.executor.reset_speed()
                self.mode = Mode.AUTO
                seq = self.executor.current if not self.mission_done else None
                events = self.executor.start(seq, self._est_xy())
                self.mission_done = False
                self._pending.extend(self._emit(events))
            return True, ""
        self.mode = mode
        self.executor.stop()
        return True, ""

    # -- sending -----------------------------------------------------------------------

    def _text(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO):
        self.statustexts.append(text)
        return mavlink.MAVLink_statustext_message(severity, text.encode()[:50])

    def _emit(self, events: list[Event]) -> list:
        """Mission events -> MAVLink (MISSION_CURRENT via the server, which owns ``current``)."""
        now = self.clock.now()
        out: list = []
        for ev in events:
            if ev.kind == "current":
                out += self.server.set_current(ev.seq, now)
            elif ev.kind == "reached":
                self.reached.append(ev.seq)
                out.append(mavlink.MAVLink_mission_item_reached_message(ev.seq))
            elif ev.kind == "complete":
                self.mission_done = True
            elif ev.kind == "text":
                out.append(self._text(ev.text))
        return out

    def heartbeat(self):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode == Mode.AUTO:
            base |= (
                mavlink.MAV_MODE_FLAG_AUTO_ENABLED
                | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            )
        elif self.mode == Mode.MANUAL:
            base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GROUND_ROVER,
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base,
            self.mode,
            state,
            3,
        )

    def telemetry(self) -> list:
        """One round of the periodic messages, stamped with the simulated clock."""
        clk = self.clock
        boot_ms = clk.time_boot_ms()
        s = self.car.state
        ex, ey, _ = self.estimated_pose()
        lat, lon, alt = self._geodetic(ex, ey)
        vx_e, vy_n = s.speed * math.cos(s.yaw), s.speed * math.sin(s.yaw)
        hdg = cdeg_from_plan_yaw(s.yaw)
        out = [
            mavlink.MAVLink_global_position_int_message(
                boot_ms,
                deg_e7(lat),
                deg_e7(lon),
                int(round(alt * 1000)),
                int(round((alt - self._origin_alt) * 1000)),
                int(round(vy_n * 100)),
                int(round(vx_e * 100)),
                0,
                hdg,
            ),
            mavlink.MAVLink_attitude_message(
                boot_ms,
                0.0,
                0.0,
                float(mavlink_yaw_from_plan_yaw(s.yaw)),
                0.0,
                0.0,
                float(mavlink_rate_from_plan_rate(s.yaw_rate)),
            ),
            self._gps_raw(),
            self._sys_status(),
        ]
        return out

    def _gps_raw(self):
        f = self.fix
        usec = int(round(self.clock.now() * 1e6))
        s = self.car.state
        if f.valid:
            lat, lon, alt = self._geodetic(f.x, f.y)
            vel = int(round(abs(s.speed) * 100))  # ground speed; the course shows reversing
            course = s.yaw if s.speed >= 0 else s.yaw + math.pi
            cog = cdeg_from_plan_yaw(course) if abs(s.speed) > 0.05 else 65535
            return mavlink.MAVLink_gps_raw_int_message(
                usec,
                f.fix_type,
                deg_e7(lat),
                deg_e7(lon),
                int(round(alt * 1000)),
                80,
                120,
                vel,
                cog,
                24,
                int(round(alt * 1000)),
                int(round(max(f.h_acc_m, 0.001) * 1000)),
                int(round(max(f.h_acc_m, 0.001) * 1500)),
                20,
                0,
                0,
            )
        return mavlink.MAVLink_gps_raw_int_message(
            usec, f.fix_type, 0, 0, 0, 65535, 65535, 65535, 65535, 0, 0, 0, 0, 0, 0, 0
        )

    def _sys_status(self):
        """As ArduPilot's update_sensor_status_flags: a sensor's health bit is set unless it
        has failed. The fence is present as on a Rover with the default FENCE_TYPE 6 (circle
        and polygons: AC_Fence::present() counts the home circle whether or not a polygon is
        stored), not enabled (the simulator never enforces one: FENCE_ENABLE 0) and healthy,
        never "breached"; the pre-arm bit is the GNSS check's result."""
        present = _SENSORS | _FENCE
        enabled = _SENSORS
        health = _SENSORS | _FENCE
        if not self.fix.valid:
            health &= ~_SENSOR_GPS
            if not self.armed:
                health &= ~_PREARM
        return mavlink.MAVLink_sys_status_message(
            present, enabled, health, 100, 12600, -1, -1, 0, 0, 0, 0, 0, 0
        )

    def system_time(self) -> list:
        return [
            mavlink.MAVLink_system_time_message(
                self.clock.time_unix_usec(), self.clock.time_boot_ms()
            ),
            mavlink.MAVLink_named_value_float_message(
                self.clock.time_boot_ms(), b"SIM_SPEED", float(self.clock.speedup)
            ),
        ]

    # -- failsafe ----------------------------------------------------------------------

    def _gcs_failsafe(self, t: float) -> list:
        """ArduPilot Rover's GCS failsafe on the simulated clock.

        Only after a HEARTBEAT from SYSID_MYGCS was ever seen; the event begins when none came
        for FS_GCS_TIMEOUT, and its action (FS_ACTION) follows once it has lasted FS_TIMEOUT,
        unless the rover is in HOLD already (Rover/failsafe.cpp, failsafe_trigger).
        FS_GCS_ENABLE 2 lets a mission in AUTO carry on.
        """
        cfg = self.config
        seen = self._gcs_seen_t
        on = bool(cfg.fs_gcs_enable) and seen is not None and t - seen >= cfg.fs_gcs_timeout_s
        if not on:
            out = [self._text("GCS Failsafe Cleared")] if self.failsafe_triggered else []
            self._fs_start_t, self.failsafe_triggered = None, False
            return out
        if self._fs_start_t is None:
            self._fs_start_t = t
        if self.failsafe_triggered or t - self._fs_start_t <= cfg.fs_timeout_s:
            return []
        if self.mode == Mode.HOLD:
            return []
        self.failsafe_triggered = True
        out = [self._text("GCS Failsafe", mavlink.MAV_SEVERITY_WARNING)]
        if self.mode == Mode.AUTO and cfg.fs_gcs_enable == 2:
            out.append(self._text("Failsafe - Continuing Auto Mode", mavlink.MAV_SEVERITY_WARNING))
        elif cfg.fs_action == 5:
            self.armed = False
            out.append(self._text("Throttle disarmed"))
        elif cfg.fs_action != 0:  # Hold; RTL and SmartRTL are not modelled: Hold instead
            self._set_mode(Mode.HOLD)
        return out

    # -- stepping ----------------------------------------------------------------------

    def step(self, dt: float) -> list:
        """Advance everything by ``dt`` simulated seconds; the messages due in that time."""
        out: list = list(self._pending)
        self._pending.clear()
        t = self.clock.advance(dt)
        s = self.car.state
        if self.armed and self.mode == Mode.AUTO and self.executor.running:
            v, k, events = self.executor.update(self.estimated_pose(), s.speed)
            out += self._emit(events)
        else:
            v, k = 0.0, s.curvature  # HOLD / disarmed / done: brake, steering where it is
        self.car.step(dt, v, k, reverse_ok=True)  # Rover reverses on DO_SET_REVERSE
        self.fix = self.gnss.update(t, self.car.state.x, self.car.state.y)
        if self.fix.valid:
            self._est_offset = self.gnss.error
        out += self.server.tick(t)
        out += self._gcs_failsafe(t)
        if t >= self._next_hb:
            self._next_hb = max(self._next_hb + 1.0 / self.config.heartbeat_hz, t)
            out.append(self.heartbeat())
            out += self.system_time()
        if t >= self._next_telemetry:
            self._next_telemetry = max(self._next_telemetry + 1.0 / self.config.telemetry_hz, t)
            out += self.telemetry()
        return out


# ---------------------------------------------------------------------- the host loop


# A udpin: peer silent this many wall seconds gets no more messages (pymavlink's udp_timeout;
# the last one left is kept). Without it every address that ever sent a datagram was sent
# everything for the rest of the run.
UDP_CLIENT_TIMEOUT_S = 10.0


def _connection_port(conn) -> int | None:
    for attr in ("listen", "port"):
        sock = getattr(conn, attr, None)
        if sock is not None and hasattr(sock, "getsockname"):
            with contextlib.suppress(OSError):
                return int(sock.getsockname()[1])
    return None


def client_address(device: str, conn) -> str | None:
    """The connection string a peer uses for our listening ``device`` (None: not listening)."""
    kind, _, rest = device.partition(":")
    host = rest.rpartition(":")[0] or "127.0.0.1"
    port = _connection_port(conn)
    if port is None:
        return None
    if kind in ("udpin", "udp"):
        return f"udpout:{host}:{port}"
    if kind == "tcpin":
        return f"tcp:{host}:{port}"
    return None


class RoverHost:
    """Runs a :class:`Rover` on pymavlink connections, paced by its clock's speed-up.

    ``listen`` devices are servers (``udpin:`` / ``tcpin:``; port 0 picks a free port),
    ``outputs`` are ``udpout:`` destinations. Every message goes to every connection.
    ``tool`` is anything with ``poll()`` (the CAN tool simulator), polled after each step.
    ``lockstep`` (a :class:`link.sim.lockstep.LockstepGate`) makes the clock wait for a
    companion that reports its progress: ``--speedup`` is then a ceiling, not a promise.
    """

    def __init__(
        self,
        rover: Rover,
        listen: list[str],
        outputs: list[str] = (),
        *,
        tool=None,
        step_s: float = 0.02,
        duration_s: float | None = None,
        exit_when_done: bool = False,
        done_grace_s: float = 5.0,
        quiet_wall_s: float = 3.0,
        on_step: Callable[[Rover], None] | None = None,
        lockstep: LockstepGate | None = None,
        wait_for_companion: bool = False,
        can_wait_wall_s: float = 2.0,
        resync_wall_s: float = 0.05,
    ) -> None:
        self.rover = rover
        self.tool = tool
        self.step_s = step_s
        self.duration_s = duration_s
        self.exit_when_done = exit_when_done
        self.done_grace_s = done_grace_s
        self.quiet_wall_s = quiet_wall_s
        self.lockstep = lockstep
        self.wait_for_companion = wait_for_companion  # lockstep from time 0 (see the gate)
        self._advert_wall = -math.inf
        self.can_wait_wall_s = can_wait_wall_s  # counted CAN frames that never come: realign
        self.resync_wall_s = resync_wall_s  # waiting this long for a report: LS_SYNC again
        self._last_rx: float | None = None  # simulated time of the last message received
        self._detached = False  # the companion said it left (lockstep): no wall grace
        self._synced_ms: int | None = None  # time of the last LS_SYNC sent
        self._synced_wall = -math.inf  # ... and when (wall)
        self.on_step = on_step
        self.stop_requested = False
        self.exit_reason = ""
        cfg = rover.config
        self.conns: list = []
        self.addresses: list[str] = []
        try:
            for dev in [*listen, *outputs]:
                conn = mavutil.mavlink_connection(
                    dev,
                    source_system=cfg.system_id,
                    source_component=cfg.component_id,
                    udp_timeout=UDP_CLIENT_TIMEOUT_S,
                )
                self.conns.append(conn)
                addr = client_address(dev, conn) if dev in listen else None
                if addr:
                    self.addresses.append(addr)
        except Exception:
            self.close()
            raise
        self.sent = 0
        self.received = 0
        self.bad_frames = 0  # BAD_DATA: garbage, bad CRC, missing or wrong signature
        self.dropped_bytes = 0  # unparsed input dropped above the backlog limit

    def _send(self, msgs: list) -> None:
        for m in msgs:
            for conn in self.conns:
                with contextlib.suppress(OSError):
                    conn.mav.send(m)
            self.sent += 1

    def _tool_frames(self) -> int:
        fetch = getattr(self.tool, "fetch", None)
        return int(fetch()) if fetch is not None else 0

    def _receive(self) -> None:
        gate = self.lockstep
        for conn in self.conns:
            for _ in range(200):  # bounded: a flood cannot starve the physics
                try:
                    msg, dropped = recv_msg(conn)  # garbage costs bounded memory and work
                except (OSError, ConnectionError):
                    msg, dropped = None, 0
                self.dropped_bytes += dropped
                if msg is None:
                    break
                if msg.get_type() == "BAD_DATA":  # noise, or unsigned with --signing-key
                    self.bad_frames += 1
                    continue
                self.received += 1
                now = self.rover.clock.now()
                self._last_rx = now
                if gate is None:
                    self._send(self.rover.handle(msg))
                    continue
                was = gate.engaged
                for m in gate.accept(msg, now, self._tool_frames):
                    self._send(self.rover.handle(m))
                if was and not gate.engaged:  # the companion detached: run free from here
                    self._detached = True
                    self.rover.clock.start_pacing()
                elif gate.engaged:
                    self._detached = False

    def _fds(self) -> list:
        fds = []
        for conn in self.conns:
            for attr in ("port", "listen"):
                sock = getattr(conn, attr, None)
                if sock is not None and hasattr(sock, "fileno"):
                    with contextlib.suppress(OSError, ValueError):
                        if sock.fileno() >= 0:
                            fds.append(sock)
        return fds

    def _poll_tool(self) -> None:
        """The CAN tool's turn; in lockstep it reads exactly the frames reported by now."""
        gate = self.lockstep
        if gate is None or not gate.engaged or not hasattr(self.tool, "fetch"):
            self.tool.poll()
            return
        need = gate.tool_frames_due()
        have = self.tool.fetch()
        if have < need:  # the frames are on their way (TCP): wait for them, bounded
            end = time.monotonic() + self.can_wait_wall_s
            while have < need and time.monotonic() < end:
                time.sleep(0.0002)
                have = self.tool.fetch()
            if have < need:
                gate.can_resync(have)
                need = have
        self.tool.poll(rx_limit=need - self.tool.frames_received)

    def _step(self) -> None:
        """One physics step; then the companion's input due now, the tool, the messages."""
        out = self.rover.step(self.step_s)
        gate = self.lockstep
        t = self.rover.clock.now()
        if gate is not None:
            for m in gate.due(t):
                out += self.rover.handle(m)
            if any(m.get_type() == "HEARTBEAT" for m in out):
                out.append(lockstep_msgs.advert(self.rover.clock.time_boot_ms(), gate.delay_s))
        if self.tool is not None:
            self._poll_tool()
        if self.on_step is not None:
            self.on_step(self.rover)
        self._send(out)
        self._sync()

    def _sync(self) -> None:
        """LS_SYNC for the current time, once: after every step, and at engagement (the
        companion may have seen an older stamp than the clock's, which it must catch up to)."""
        gate = self.lockstep
        ms = self.rover.clock.time_boot_ms()
        if gate is not None and gate.engaged and ms != self._synced_ms:
            self._synced_ms, self._synced_wall = ms, time.monotonic()
            frames = getattr(self.tool, "frames_delivered", 0)
            self._send([lockstep_msgs.sync(ms, frames)])

    def _advertise(self) -> None:
        """Waiting at time 0 for a companion: HEARTBEAT, SYSTEM_TIME and advert again (every
        0.1 s of wall time), since the ones sent at the first step went before anyone
        listened."""
        w = time.monotonic()
        if w - self._advert_wall >= 0.1:
            self._advert_wall = w
            ms = self.rover.clock.time_boot_ms()
            self._send(
                [
                    self.rover.heartbeat(),
                    *self.rover.system_time(),  # the clock's epoch, before the log opens
                    lockstep_msgs.advert(ms, self.lockstep.delay_s),
                ]
            )
            self._synced_ms = None
            self._sync()

    def _check_lost(self) -> None:
        gate = self.lockstep
        if gate is not None and gate.lost():
            gate.stats.releases += 1
            print(
                f"sim: lockstep: no report from the companion for {gate.release_wall_s:g} s "
                f"of wall time at t = {self.rover.clock.now():.2f} s: running free",
                file=sys.stderr,
                flush=True,
            )
            for m in gate.release():
                self._send(self.rover.handle(m))
            self.rover.clock.start_pacing()  # free-running from here, not racing to catch up

    def run(self) -> str:
        """Loop until :meth:`stop`, the duration or the end of the mission; returns why."""
        clock = self.rover.clock
        clock.start_pacing()
        done_at: float | None = None
        gate = self.lockstep
        if gate is not None:
            gate.start(wait_for_companion=self.wait_for_companion)
        while not self.stop_requested:
            self._receive()
            due = clock.behind()
            n = 0
            gated = False
            while due >= self.step_s and n < 50 and not self.stop_requested:
                if gate is not None and not gate.may_step(clock.now() + self.step_s):
                    gated = True
                    break
                self._step()
                due -= self.step_s
                n += 1
                if n % 5 == 0 or (gate is not None and gate.engaged):
                    self._receive()
            self._check_lost()
            self._sync()
            if gated and gate is not None and gate.awaiting_first_report:
                self._advertise()
            elif gated and time.monotonic() - self._synced_wall > self.resync_wall_s:
                # waiting long for a report: the last LS_SYNC may have been lost (a lossy
                # link), and the companion reports only whole steps; say it again (harmless
                # if it arrived: the companion handles the same step once more)
                self._synced_ms = None
                self._sync()
            t = clock.now()
            if self.duration_s is not None and t >= self.duration_s:
                self.exit_reason = "duration"
                break
            if not self.rover.mission_done:
                done_at = None  # a new mission (the next segment) arrived in time
            elif self.exit_when_done:
                done_at = t if done_at is None else done_at
                # The end of a mission is the end of the run only once the companion has
                # gone quiet: while it drives a plan in segments it keeps talking (its
                # heartbeat every wall second, the next upload), so the end of one segment
                # is not taken for the end of the plan. A companion in lockstep says when it
                # leaves; then the simulated grace is enough.
                grace = self.done_grace_s
                if not self._detached:
                    grace = max(grace, self.quiet_wall_s * clock.speedup)
                quiet = t - (self._last_rx if self._last_rx is not None else -math.inf)
                if t - done_at >= grace and quiet >= grace:
                    self.exit_reason = "mission complete"
                    break
            wait = 0.002 if gated else min(clock.wall_delay(t + self.step_s), 0.005)
            if wait > 0:
                fds = self._fds()
                if fds:
                    with contextlib.suppress(OSError, ValueError):
                        select.select(fds, [], [], wait)
                else:
                    time.sleep(wait)
        if not self.exit_reason:
            self.exit_reason = "stopped"
        return self.exit_reason

    def stop(self) -> None:
        self.stop_requested = True

    def close(self) -> None:
        for conn in self.conns:
            with contextlib.suppress(OSError):
                conn.close()
        self.conns = []
