"""The simulated rover as a ground station sees it, in-process on its own clock: capabilities,
parameters (and their effect), SYS_STATUS health, the GCS failsafe, refused NaN commands,
legacy MISSION_ITEM precision."""

from __future__ import annotations

import math
import random
import time
from fractions import Fraction

import numpy as np
import pytest

from geodesy import TopocentricFrame
from link.mavlink import mavutil
from link.mavlink.items import Cmd, Frame, MissionItem, MissionResult, MissionType
from link.sim.clock import SimClock
from link.sim.gnss import GnssConfig
from link.sim.params import PARAMS
from link.sim.rover import CAPABILITIES, Mode, Rover, RoverConfig

mavlink = mavutil.mavlink
FRAME = TopocentricFrame(45.0, 7.0, 100.0)


def wire(msg, src=(255, 190)):
    """``msg`` as the rover receives it from system ``src`` (packed and parsed)."""
    mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    return mavlink.MAVLink(None).parse_buffer(msg.pack(mav))[0]


def command(cmd: int, *params: float, src=(255, 190)):
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    return wire(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p), src)


def heartbeat(src=(255, 190)):
    return wire(
        mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        ),
        src,
    )


def acks(out) -> list[int]:
    return [m.result for m in out if m.get_type() == "COMMAND_ACK"]


def of_type(out, kind: str) -> list:
    return [m for m in out if m.get_type() == kind]


def make_rover(**kw) -> Rover:
    kw.setdefault("gnss", GnssConfig(sigma_m=0.0))
    return Rover(RoverConfig(**kw), FRAME, SimClock(1.0))


def wp(seq: int, x: float, y: float) -> MissionItem:
    lat, lon, _ = FRAME.to_geodetic(x, y)
    return MissionItem.at(float(lat), float(lon), Cmd.NAV_WAYPOINT, seq=seq)


def upload(rover: Rover, items, mission_type: int = 0) -> list:
    out = rover.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, len(items), mission_type)))
    for _ in range(4 * len(items)):
        reqs = [m for m in out if m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT")]
        if not reqs:
            return out
        out = rover.handle(wire(items[reqs[-1].seq].to_message(1, 1)))
    raise AssertionError("upload did not finish")


def param_set(name: str, value: float):
    return wire(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, 9))


def start_auto(rover: Rover) -> None:
    assert acks(rover.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))) == [0]
    assert acks(rover.handle(command(mavlink.MAV_CMD_MISSION_START))) == [0]
    assert rover.mode == Mode.AUTO and rover.armed


# -- capabilities ---------------------------------------------------------------------------


def test_autopilot_version_claims_mission_int_and_what_the_simulator_supports() -> None:
    rover = make_rover()
    out = rover.handle(command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1))
    assert acks(out) == [mavlink.MAV_RESULT_ACCEPTED]
    (ver,) = of_type(out, "AUTOPILOT_VERSION")
    caps = ver.capabilities
    for bit in (
        mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT,
        mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
        mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
    ):
        assert caps & bit, bit
    for bit in (  # no GUIDED mode, no FTP: not claimed
        mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
        mavlink.MAV_PROTOCOL_CAPABILITY_FTP,
        mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
    ):
        assert not caps & bit, bit
    assert ver.flight_sw_version >> 24 == 4  # an ArduPilot 4.x release
    # the same through REQUEST_MESSAGE (what QGroundControl and MAVSDK send)
    out = rover.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148))
    assert acks(out) == [0] and of_type(out, "AUTOPILOT_VERSION")[0].capabilities == CAPABILITIES
    out = rover.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, 242))
    home = of_type(out, "HOME_POSITION")[0]
    assert (home.latitude, home.longitude) == (450000000, 70000000)
    assert acks(rover.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999))) == [
        mavlink.MAV_RESULT_FAILED
    ]


# -- parameters -----------------------------------------------------------------------------


def test_param_list_read_and_unknown_names() -> None:
    rover = make_rover()
    out = rover.handle(wire(mavlink.MAVLink_param_request_list_message(1, 1)))
    values = of_type(out, "PARAM_VALUE")
    assert [v.param_index for v in values] == list(range(len(PARAMS)))
    assert {v.param_count for v in values} == {len(PARAMS)}
    names = [v.param_id for v in values]
    assert {"WP_RADIUS", "WP_SPEED", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "SYSID_MYGCS"} <= set(names)
    i = names.index("WP_RADIUS")
    by_name = rover.handle(wire(mavlink.MAVLink_param_request_read_message(1, 1, b"WP_RADIUS", -1)))
    by_index = rover.handle(wire(mavlink.MAVLink_param_request_read_message(1, 1, b"", i)))
    # ArduPilot echoes the request's index: -1 (65535 on the wire) for a read by name
    for out, index in ((by_name, 65535), (by_index, i)):
        (v,) = of_type(out, "PARAM_VALUE")
        assert (v.param_id, v.param_index, v.param_count) == ("WP_RADIUS", index, len(PARAMS))
        assert v.param_value == pytest.approx(0.25) and v.param_type == 9
    mygcs = values[names.index("SYSID_MYGCS")]
    assert mygcs.param_type == mavlink.MAV_PARAM_TYPE_INT16 and mygcs.param_value == 255.0
    # unknown: no answer, as ArduPilot
    assert (
        rover.handle(wire(mavlink.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1))) == []
    )
    assert rover.handle(wire(mavlink.MAVLink_param_request_read_message(1, 1, b"", 999))) == []
    assert rover.handle(param_set("NO_SUCH", 1.0)) == []


def test_param_set_answers_the_value_in_force_and_refuses_nonsense() -> None:
    rover = make_rover()
    (v,) = of_type(rover.handle(param_set("FS_ACTION", 5.2)), "PARAM_VALUE")
    assert v.param_value == 5.0 and v.param_type == mavlink.MAV_PARAM_TYPE_INT8
    assert v.param_index == 65535  # a set is answered as ArduPilot's set-and-notify: index -1
    assert rover.config.fs_action == 5
    # integers as AP_Param::set_float: +0.01 away from zero, then truncated (not rounded)
    for sent, kept in ((1.6, 1), (1.995, 2), (2.0, 2), (0.4, 0)):
        (v,) = of_type(rover.handle(param_set("FS_GCS_ENABLE", sent)), "PARAM_VALUE")
        assert (v.param_value, rover.config.fs_gcs_enable) == (kept, kept), sent
    assert rover.set_param("FS_ACTION", 5.7) == "" and rover.config.fs_action == 5
    for bad in (0.0, -1.0, math.nan, math.inf):
        out = rover.handle(param_set("WP_RADIUS", bad))
        assert of_type(out, "PARAM_VALUE")[0].param_value == pytest.approx(0.25)
        assert of_type(out, "STATUSTEXT"), bad
    assert rover.executor.config.wp_radius_m == pytest.approx(0.25)


def _reach_distance(rover: Rover, items) -> float:
    """Distance from waypoint 1 at the step MISSION_ITEM_REACHED 1 is sent."""
    upload(rover, items)
    start_auto(rover)
    x1, y1 = 6.0, 0.0
    for _ in range(2000):
        out = rover.step(0.02)
        if any(m.seq == 1 for m in of_type(out, "MISSION_ITEM_REACHED")):
            x, y, _ = rover.true_pose()
            return math.hypot(x - x1, y - y1)
    raise AssertionError("waypoint 1 never reached")


def test_wp_radius_set_by_param_is_the_acceptance_radius() -> None:
    items = [wp(0, 0, 0), wp(1, 6.0, 0.0), wp(2, 6.0, 8.0)]  # a left turn at waypoint 1
    rover = make_rover()
    assert _reach_distance(rover, items) < 1.0  # the default 0.25 m: at the corner
    rover = make_rover()
    (v,) = of_type(rover.handle(param_set("WP_RADIUS", 1.5)), "PARAM_VALUE")
    assert v.param_value == pytest.approx(1.5)
    d = _reach_distance(rover, items)
    assert 1.45 < d <= 1.5 + 0.02  # within 1.5 m, at the first step inside


def test_wp_speed_set_by_param_is_the_mission_speed() -> None:
    items = [wp(0, 0, 0), wp(1, 30.0, 0.0)]
    rover = make_rover()
    rover.handle(param_set("WP_SPEED", 0.4))
    upload(rover, items)
    start_auto(rover)
    top = 0.0
    for _ in range(1000):
        rover.step(0.02)
        top = max(top, rover.car.state.speed)
    assert top == pytest.approx(0.4, abs=0.01)
    rover.handle(param_set("WP_SPEED", 0.0))  # 0: CRUISE_SPEED (0.8 here)
    for _ in range(300):
        rover.step(0.02)
    assert rover.car.state.speed == pytest.approx(0.8, abs=0.01)
    # a DO_CHANGE_SPEED in force is not overridden by WP_SPEED
    assert acks(rover.handle(command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 0.6))) == [0]
    rover.handle(param_set("WP_SPEED", 0.3))
    for _ in range(300):
        rover.step(0.02)
    assert rover.car.state.speed == pytest.approx(0.6, abs=0.01)


def _speed_after(rover: Rover, steps: int = 300) -> float:
    for _ in range(steps):
        rover.step(0.02)
    return rover.car.state.speed


def test_a_do_change_speed_equal_to_wp_speed_still_stays_in_force() -> None:
    """The override is a flag, not "speed == WP_SPEED": DO_CHANGE_SPEED 0.5 while WP_SPEED is
    0.5 must survive WP_SPEED=0.3 (it used to follow WP_SPEED then)."""
    rover = make_rover()
    rover.handle(param_set("WP_SPEED", 0.5))
    upload(rover, [wp(0, 0, 0), wp(1, 60.0, 0.0)])
    start_auto(rover)
    assert _speed_after(rover) == pytest.approx(0.5, abs=0.01)
    assert acks(rover.handle(command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 0.5))) == [0]
    rover.handle(param_set("WP_SPEED", 0.3))
    assert _speed_after(rover) == pytest.approx(0.5, abs=0.01)
    # entering AUTO again starts at WP_SPEED: the override ends with the mission run
    rover.handle(wire(mavlink.MAVLink_set_mode_message(1, 1, Mode.HOLD)))
    assert _speed_after(rover) == 0.0
    rover.handle(wire(mavlink.MAVLink_set_mode_message(1, 1, Mode.AUTO)))
    assert rover.mode == Mode.AUTO
    assert _speed_after(rover) == pytest.approx(0.3, abs=0.01)


def test_a_do_change_speed_mission_item_is_an_override_too() -> None:
    speed = MissionItem(
        seq=1, command=Cmd.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=1.0, param2=0.5
    )
    rover = make_rover()
    rover.handle(param_set("WP_SPEED", 0.5))  # the item's speed equals WP_SPEED (both exact)
    upload(rover, [wp(0, 0, 0), speed, wp(2, 60.0, 0.0)])
    start_auto(rover)
    rover.handle(param_set("WP_SPEED", 0.25))
    assert _speed_after(rover) == pytest.approx(0.5, abs=0.01)


# -- SYS_STATUS -----------------------------------------------------------------------------


def test_sys_status_fence_is_healthy_and_prearm_follows_the_gnss() -> None:
    rover = make_rover()
    st = rover._sys_status()
    fence, prearm = mavlink.MAV_SYS_STATUS_GEOFENCE, mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert st.onboard_control_sensors_health & fence  # MAVProxy: no "fence breach" on connect
    # present with no fence stored: Rover's default FENCE_TYPE 6 includes the home circle
    assert st.onboard_control_sensors_present & fence
    assert not st.onboard_control_sensors_enabled & fence
    assert st.onboard_control_sensors_health & prearm
    vertex = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    fence_items = [
        MissionItem.at(45.0 + dy, 7.0 + dx, vertex, seq=i, param1=3, mission_type=1)
        for i, (dx, dy) in enumerate([(0, 0), (1e-4, 0), (0, 1e-4)])
    ]
    out = upload(rover, fence_items, MissionType.FENCE)
    assert of_type(out, "MISSION_ACK")[-1].type == MissionResult.ACCEPTED
    st = rover._sys_status()
    assert st.onboard_control_sensors_present & fence
    assert not st.onboard_control_sensors_enabled & fence  # stored, never enforced
    assert st.onboard_control_sensors_health & fence
    lost = make_rover(gnss=GnssConfig(dropout_rate_hz=1e6, dropout_duration_s=1e6))
    lost.step(0.02)
    st = lost._sys_status()
    assert not st.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert not st.onboard_control_sensors_health & prearm


# -- GCS failsafe ---------------------------------------------------------------------------


def _drive_with_heartbeats(rover: Rover, src, until_s: float) -> float:
    """Steps with a heartbeat every simulated second; the time of the last one."""
    next_hb, last = 0.0, 0.0
    while rover.clock.now() < until_s:
        if rover.clock.now() >= next_hb:
            rover.handle(heartbeat(src))
            next_hb += 1.0
            last = rover.clock.now()
        rover.step(0.02)
    return last


def test_gcs_failsafe_holds_once_the_heartbeat_stops() -> None:
    rover = make_rover()
    upload(rover, [wp(0, 0, 0), wp(1, 200.0, 0.0)])
    rover.handle(heartbeat())
    start_auto(rover)
    last = _drive_with_heartbeats(rover, (255, 190), 20.0)  # far longer than the timeout
    assert rover.mode == Mode.AUTO and not rover.failsafe_triggered
    due = last + rover.config.fs_gcs_timeout_s + rover.config.fs_timeout_s
    texts = []
    while rover.clock.now() < due + 1.0 and rover.mode == Mode.AUTO:
        out = rover.step(0.02)
        texts += [m.text for m in of_type(out, "STATUSTEXT")]
    assert rover.mode == Mode.HOLD and rover.armed
    assert due < rover.clock.now() <= due + 0.041  # 5 s + FS_TIMEOUT 1.5 s, checked per step
    assert "GCS Failsafe" in texts
    for _ in range(200):  # HOLD brakes
        rover.step(0.02)
    assert rover.car.state.speed == 0.0
    out = rover.handle(heartbeat())  # the companion is back: the event ends
    assert "GCS Failsafe Cleared" in [m.text for m in of_type(rover.step(0.02), "STATUSTEXT")]
    assert rover.mode == Mode.HOLD  # as ArduPilot: the ground station changes mode again


CONTINUE = "Failsafe - Continuing Auto Mode"


@pytest.mark.parametrize(
    ("params", "src", "mode", "armed", "triggered", "text"),
    [
        # heartbeats from another system never arm the failsafe
        ({}, (245, 190), Mode.AUTO, True, False, None),
        ({"FS_GCS_ENABLE": 0}, (255, 190), Mode.AUTO, True, False, None),
        ({"FS_GCS_ENABLE": 2}, (255, 190), Mode.AUTO, True, True, CONTINUE),  # AUTO carries on
        ({"FS_ACTION": 0}, (255, 190), Mode.AUTO, True, True, None),  # triggered, no action
        ({"FS_ACTION": 1}, (255, 190), Mode.HOLD, True, True, None),  # RTL: Hold (not modelled)
        ({"FS_ACTION": 3}, (255, 190), Mode.HOLD, True, True, None),  # SmartRTL: Hold
        ({"FS_ACTION": 4}, (255, 190), Mode.HOLD, True, True, None),  # SmartRTL/Hold: Hold
        ({"FS_ACTION": 5}, (255, 190), Mode.AUTO, False, True, "Throttle disarmed"),
        ({"SYSID_MYGCS": 245}, (245, 190), Mode.HOLD, True, True, None),
    ],
)
def test_gcs_failsafe_parameters(params, src, mode, armed, triggered, text) -> None:
    rover = make_rover()
    for name, value in params.items():
        assert rover.set_param(name, value) == ""
    upload(rover, [wp(0, 0, 0), wp(1, 200.0, 0.0)])
    rover.handle(heartbeat(src))
    start_auto(rover)
    _drive_with_heartbeats(rover, src, 3.0)
    texts: list[str] = []
    for _ in range(600):  # 12 s of silence > FS_GCS_TIMEOUT + FS_TIMEOUT
        texts += [m.text for m in of_type(rover.step(0.02), "STATUSTEXT")]
    assert (rover.mode, rover.armed, rover.failsafe_triggered) == (mode, armed, triggered)
    assert ("GCS Failsafe" in texts) == triggered, texts
    assert (CONTINUE in texts) == (text == CONTINUE), texts
    if text is not None:
        assert text in texts
    if not armed:
        assert _speed_after(rover) == 0.0  # disarmed: the motors stop


def test_fs_gcs_timeout_param_sets_the_delay() -> None:
    rover = make_rover()
    assert rover.set_param("FS_GCS_TIMEOUT", 10.0) == ""
    upload(rover, [wp(0, 0, 0), wp(1, 200.0, 0.0)])
    rover.handle(heartbeat())
    start_auto(rover)
    while rover.mode == Mode.AUTO and rover.clock.now() < 30.0:
        rover.step(0.02)
    assert 11.5 < rover.clock.now() <= 11.5 + 0.041


# -- refused commands -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "cmd, params",
    [
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (math.nan,)),
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1, math.inf)),
        (mavlink.MAV_CMD_DO_SET_MODE, (1, math.nan)),
        (mavlink.MAV_CMD_DO_SET_MODE, (math.nan, 10)),
        (mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, (math.nan,)),
        (mavlink.MAV_CMD_MISSION_START, (math.nan,)),
        (mavlink.MAV_CMD_DO_CHANGE_SPEED, (1, math.nan)),
        (mavlink.MAV_CMD_REQUEST_MESSAGE, (math.nan,)),
    ],
)
def test_a_nan_parameter_is_refused(cmd, params) -> None:
    rover = make_rover()
    upload(rover, [wp(0, 0, 0), wp(1, 10.0, 0.0)])
    out = rover.handle(command(cmd, *params))
    assert acks(out) == [mavlink.MAV_RESULT_DENIED]
    assert not rover.armed and rover.mode == Mode.HOLD and rover.refused_commands == 1
    rover.step(0.02)  # and it goes on
    # NaN in a parameter the command does not read is allowed (MAVLink: unused may be NaN)
    out = rover.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, math.nan))
    assert acks(out) == [0] and rover.armed


# -- legacy MISSION_ITEM --------------------------------------------------------------------


def _nearest_float32(x: int) -> float:
    """The float32 nearest to x / 1e7 exactly (ties to even), by exact arithmetic."""
    exact = Fraction(x, 10**7)
    f = np.float32(x / 1e7)
    candidates = [np.nextafter(f, np.float32(-np.inf)), f, np.nextafter(f, np.float32(np.inf))]
    return float(min(candidates, key=lambda c: abs(Fraction(float(c)) - exact)))


def test_legacy_mission_item_answers_are_float32_exact() -> None:
    """A GCS that asks with MISSION_REQUEST gets MISSION_ITEM whose lat/lon are the stored
    integers rounded once to float32: the 0.21 m seen at 45 deg is float32's own limit
    (half a unit in the last place of 45 is 2^-19 deg), and MISSION_ITEM_INT is exact."""
    rng = random.Random(3)
    rover = make_rover()
    items = [wp(0, 0, 0)] + [
        MissionItem(
            seq=i,
            command=Cmd.NAV_WAYPOINT,
            frame=Frame.GLOBAL_RELATIVE_ALT,
            x=rng.randint(449_000_000, 451_000_000),
            y=rng.randint(-1_800_000_000, 1_800_000_000),
        )
        for i in range(1, 60)
    ]
    upload(rover, items)
    worst = 0.0
    for it in items[1:]:
        (answer,) = rover.handle(wire(mavlink.MAVLink_mission_request_message(1, 1, it.seq, 0)))
        legacy = wire(answer, (1, 1))  # as the ground station receives it
        assert legacy.get_type() == "MISSION_ITEM"
        assert legacy.x == _nearest_float32(it.x) and legacy.y == _nearest_float32(it.y)
        worst = max(worst, abs(legacy.x - it.x / 1e7) * 111_132.0)
        (exact,) = rover.handle(wire(mavlink.MAVLink_mission_request_int_message(1, 1, it.seq, 0)))
        assert (exact.x, exact.y) == (it.x, it.y)
    assert worst <= 2.0**-19 * 111_132.0 + 1e-9  # <= 0.212 m of latitude


def test_a_legacy_mission_item_with_nan_coordinates_is_refused() -> None:
    rover = make_rover()
    out = rover.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, 2, 0)))
    out = rover.handle(wire(wp(0, 0, 0).to_legacy_message(1, 1)))
    bad = mavlink.MAVLink_mission_item_message(1, 1, 1, 3, 16, 0, 1, 0, 0, 0, 0, math.nan, 7, 0, 0)
    out = rover.handle(wire(bad))
    assert of_type(out, "MISSION_ACK")[0].type == MissionResult.INVALID_PARAM5_X
    assert not rover.server.upload_in_progress
    assert of_type(upload(rover, [wp(0, 0, 0), wp(1, 3, 0)]), "MISSION_ACK")[-1].type == 0


def _legacy(seq: int, cmd: int, x: float, y: float, frame: int = 3):
    return mavlink.MAVLink_mission_item_message(1, 1, seq, frame, cmd, 0, 1, 0, 1, 0, 0, x, y, 0, 0)


def test_a_nan_legacy_item_is_judged_after_the_upload_and_sequence_checks() -> None:
    rover = make_rover()
    out = rover.handle(wire(_legacy(1, 16, math.nan, 7)))  # no upload running
    assert of_type(out, "MISSION_ACK")[0].type == MissionResult.ERROR
    rover.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, 3, 0)))
    rover.handle(wire(wp(0, 0, 0).to_legacy_message(1, 1)))
    out = rover.handle(wire(_legacy(2, 16, math.nan, 7)))  # a stale item, not the one asked
    assert of_type(out, "MISSION_ACK")[0].type == MissionResult.INVALID_SEQUENCE
    assert rover.server.upload_in_progress  # ArduPilot: the upload goes on
    # x/y of a command without a location are parameters: a NaN one passes (stored as 0)
    out = rover.handle(wire(_legacy(1, Cmd.DO_CHANGE_SPEED, math.nan, math.nan, frame=2)))
    assert not of_type(out, "MISSION_ACK") and rover.server.upload_in_progress
    out = rover.handle(wire(_legacy(2, 16, 45.0, math.nan)))  # a waypoint's NaN: refused
    assert of_type(out, "MISSION_ACK")[0].type == MissionResult.INVALID_PARAM6_Y
    assert not rover.server.upload_in_progress
    rover.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, 3, 0)))
    rover.handle(wire(wp(0, 0, 0).to_legacy_message(1, 1)))
    rover.handle(wire(_legacy(1, Cmd.DO_CHANGE_SPEED, math.nan, 0, frame=2)))
    out = rover.handle(wire(wp(2, 3, 0).to_legacy_message(1, 1)))
    assert of_type(out, "MISSION_ACK")[0].type == MissionResult.ACCEPTED
    stored = rover.server.items(MissionType.MISSION)[1]
    assert (stored.command, stored.x, stored.y) == (Cmd.DO_CHANGE_SPEED, 0, 0)


def test_param_options_set_the_parameters_at_start_and_bad_ones_are_exit_2(capsys) -> None:
    from link.sim.app import SimOptions, build_rover, parse_param
    from mission.cli import main as mission
    from mission.commands.sim import sim_robot
    from planner.params import RobotParams

    assert parse_param("wp_radius=0.5") == ("WP_RADIUS", 0.5)
    robot = sim_robot(RobotParams())
    options = SimOptions(robot=robot, speedup=4, params={"WP_RADIUS": 0.5, "FS_ACTION": 0})
    rover = build_rover(options, FRAME, (0, 0), 0)
    assert rover.executor.config.wp_radius_m == 0.5 and rover.config.fs_action == 0
    assert rover.config.fs_gcs_timeout_s == 20.0  # 5 s of wall time at speed-up 4
    for bad in ("NO_SUCH=1", "WP_RADIUS=0", "WP_RADIUS=fast", "FS_GCS_ENABLE"):
        assert mission(["sim", "--origin", "45,7", "--param", bad, "--duration", "1"]) == 2
        assert "--param" in capsys.readouterr().err


def test_a_udp_peer_that_went_silent_is_no_longer_sent_to() -> None:
    """pymavlink's udpin kept every address that ever sent a datagram and sent it everything."""
    import socket

    from link.sim.rover import UDP_CLIENT_TIMEOUT_S, RoverHost

    host = RoverHost(make_rover(), ["udpin:127.0.0.1:0"])
    conn = host.conns[0]
    port = int(host.addresses[0].rsplit(":", 1)[1])
    peers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    try:
        hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink.MAVLink(None))
        for p in peers:
            p.bind(("127.0.0.1", 0))
            p.settimeout(2.0)
            p.sendto(hb, ("127.0.0.1", port))
        for _ in range(100):
            host._receive()
            if len(conn.clients) == 2:
                break
            time.sleep(0.01)
        assert len(conn.clients) == 2
        silent = peers[1].getsockname()
        conn.clients_last_alive[silent] -= UDP_CLIENT_TIMEOUT_S + 1.0  # as if long ago
        host._send([host.rover.heartbeat()])
        assert peers[0].recv(1024)
        peers[1].settimeout(0.3)
        with pytest.raises(TimeoutError):
            peers[1].recv(1024)
        assert silent not in conn.clients
    finally:
        for p in peers:
            p.close()
        host.close()
