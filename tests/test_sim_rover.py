"""The simulated rover in-process: commands, telemetry conventions, the CAN tool's truth."""

from __future__ import annotations

import math

import can
import pytest

from geodesy import TopocentricFrame
from link.can.tool_client import Outcome, ToolClient
from link.can.tool_sim import ToolSim
from link.mavlink import mavutil
from link.sim.clock import SimClock
from link.sim.gnss import GnssConfig
from link.sim.rover import Mode, Rover, RoverConfig

mavlink = mavutil.mavlink
GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def wire(msg):
    """``msg`` as the rover would receive it from a ground station (packed and parsed)."""
    buf = msg.pack(GCS)
    parser = mavlink.MAVLink(None)
    return parser.parse_buffer(buf)[0]


def command(cmd: int, *params: float):
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    return wire(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))


def acks(out) -> list[int]:
    return [m.result for m in out if m.get_type() == "COMMAND_ACK"]


def make_rover(**kw) -> Rover:
    cfg = RoverConfig(**kw)
    return Rover(cfg, TopocentricFrame(45.0, 7.0, 100.0), SimClock(1.0))


def test_arming_needs_a_gnss_fix_unless_forced() -> None:
    rover = make_rover(gnss=GnssConfig(dropout_rate_hz=1e6, dropout_duration_s=1e6))
    rover.step(0.02)
    out = rover.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert acks(out) == [mavlink.MAV_RESULT_FAILED] and not rover.armed
    assert any("GPS" in t for t in rover.statustexts)
    out = rover.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196))
    assert acks(out) == [mavlink.MAV_RESULT_ACCEPTED] and rover.armed
    hb = rover.heartbeat()
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert (hb.type, hb.autopilot) == (
        mavlink.MAV_TYPE_GROUND_ROVER,
        mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    )


def test_auto_needs_a_mission_and_unknown_commands_are_unsupported() -> None:
    rover = make_rover()
    out = rover.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO))
    assert acks(out) == [mavlink.MAV_RESULT_FAILED] and rover.mode == Mode.HOLD
    assert "No Mission. Can't set AUTO." in rover.statustexts
    assert acks(rover.handle(command(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.HOLD))) == [0]
    assert acks(rover.handle(command(mavlink.MAV_CMD_NAV_TAKEOFF))) == [
        mavlink.MAV_RESULT_UNSUPPORTED
    ]
    assert acks(rover.handle(command(mavlink.MAV_CMD_MISSION_START, 3, 5))) == [
        mavlink.MAV_RESULT_DENIED
    ]


def test_telemetry_uses_the_simulated_clock_and_compass_headings() -> None:
    rover = make_rover(start_yaw=math.pi / 2, gnss=GnssConfig(sigma_m=0.0))  # facing north
    out = []
    for _ in range(150):
        out += rover.step(0.02)
    t_ms = round(rover.clock.now() * 1000)
    pos = [m for m in out if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    att = [m for m in out if m.get_type() == "ATTITUDE"][-1]
    st = [m for m in out if m.get_type() == "SYSTEM_TIME"][-1]
    assert 0 <= t_ms - pos.time_boot_ms < 100  # 10 Hz telemetry, stamped in sim time
    assert st.time_boot_ms <= t_ms and st.time_unix_usec > 1_600_000_000 * 10**6
    assert pos.hdg == 0 and att.yaw == pytest.approx(0.0, abs=1e-6)
    assert pos.lat == pytest.approx(45.0e7, abs=1) and pos.lon == pytest.approx(7.0e7, abs=1)
    kinds = {m.get_type() for m in out}
    assert {"HEARTBEAT", "GPS_RAW_INT", "SYS_STATUS", "MISSION_CURRENT"} <= kinds


def _tool_world(weed_xy):
    rover = make_rover(gnss=GnssConfig(sigma_m=0.0))
    sim_bus = can.Bus(interface="virtual", channel="sim-rover-test")
    gcs_bus = can.Bus(interface="virtual", channel="sim-rover-test")
    tool = ToolSim(
        sim_bus,
        truth_pose=rover.true_pose,
        weed_truth={0: weed_xy},
        tool_width_m=0.6,
        tool_length_m=0.3,
        clock=rover.clock,
    )
    client = ToolClient(gcs_bus, ["w0"], clock=rover.clock)
    return rover, tool, client, (sim_bus, gcs_bus)


@pytest.mark.parametrize(
    ("truth", "expected"), [((0.05, 0.1), Outcome.EXTRACTED), ((0.0, 0.5), Outcome.MISSED)]
)
def test_the_tool_decides_from_the_true_weed_position(truth, expected) -> None:
    rover, tool, client, buses = _tool_world(truth)
    try:
        for _ in range(50):  # the companion's heartbeat arms the tool
            rover.step(0.02)
            client.poll()
            tool.poll()
        client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)  # the plan says "here"
        outcomes = []
        for _ in range(200):
            rover.step(0.02)
            tool.poll()
            outcomes += client.poll()
            if outcomes:
                break
        assert [o.outcome for o in outcomes] == [expected]
        assert tool.actuations[0].tool_pose_start[:2] == pytest.approx((0.0, 0.0))
    finally:
        client.close()
        tool.close()
        for b in buses:
            b.shutdown()


def upload(rover: Rover, items) -> list:
    """The ground side of an upload, by hand, through the rover's mission server."""
    out = rover.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0)))
    for _ in range(4 * len(items)):
        reqs = [m for m in out if m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT")]
        if not reqs:
            return out
        out = rover.handle(wire(items[reqs[-1].seq].to_message(1, 1)))
    raise AssertionError("upload did not finish")


def test_set_mission_current_restarts_the_drive_there() -> None:
    from link.mavlink.items import Cmd, Frame, MissionItem

    frame = TopocentricFrame(45.0, 7.0, 100.0)
    rover = Rover(RoverConfig(gnss=GnssConfig(sigma_m=0.0)), frame, SimClock(1.0))

    def wp(seq, x, y):
        lat, lon, _ = frame.to_geodetic(x, y)
        return MissionItem(
            seq=seq,
            command=Cmd.NAV_WAYPOINT,
            frame=Frame.GLOBAL_RELATIVE_ALT,
            x=int(round(float(lat) * 1e7)),
            y=int(round(float(lon) * 1e7)),
        )

    items = [wp(0, 0, 0)] + [wp(i, 3.0 * i, 0.0) for i in range(1, 5)]
    acks_ = [m.type for m in upload(rover, items) if m.get_type() == "MISSION_ACK"]
    assert acks_ == [0]
    assert acks(rover.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))) == [0]
    mode = wire(mavlink.MAVLink_set_mode_message(1, 1, Mode.AUTO))
    assert acks(rover.handle(mode)) == [0] and rover.mode == Mode.AUTO
    out = rover.handle(command(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 3))
    assert acks(out) == [0]
    assert [m.seq for m in out if m.get_type() == "MISSION_CURRENT"][-1] == 3
    assert acks(rover.handle(command(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 9))) == [
        mavlink.MAV_RESULT_DENIED
    ]
    for _ in range(3000):
        rover.step(0.02)
        if rover.mission_done:
            break
    assert rover.reached == [3, 4]  # 1 and 2 were skipped on request, not by the follower
    assert rover.true_pose()[0] == pytest.approx(12.0, abs=0.05)


def test_exit_when_done_waits_until_the_companion_has_gone_quiet() -> None:
    """The end of a mission is the end of the run only once nothing arrives any more: a
    companion driving a plan in segments keeps talking while it uploads the next one."""
    import threading
    import time

    from link.sim.rover import RoverHost

    frame = TopocentricFrame(45.0, 7.0, 100.0)
    rover = Rover(RoverConfig(), frame, SimClock(10.0))
    host = RoverHost(
        rover, ["udpin:127.0.0.1:0"], exit_when_done=True, done_grace_s=0.5, quiet_wall_s=0.3
    )
    rover.mission_done = True  # as at the end of a segment
    reason: list[str] = []
    thread = threading.Thread(target=lambda: reason.append(host.run()), daemon=True)
    peer = mavutil.mavlink_connection(host.addresses[0])
    try:
        thread.start()
        end = time.monotonic() + 1.5
        while time.monotonic() < end:  # the companion talks: the simulator stays
            peer.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            time.sleep(0.05)
            assert thread.is_alive()
        thread.join(5.0)  # silence: it ends by itself, 0.3 wall s later
        assert not thread.is_alive()
        assert reason == ["mission complete"]
    finally:
        host.stop()
        thread.join(5.0)
        host.close()
        peer.close()
