"""The command client (link/mavlink/command.py) against the simulated rover, in-process: the
ACK exchange, retries on the vehicle clock, typed refusals; and the mode tables it uses."""

from __future__ import annotations

import pytest

from geodesy import TopocentricFrame
from link.mavlink import mavutil
from link.mavlink.command import (
    CommandClient,
    CommandRefused,
    CommandUnanswered,
    Refusal,
    refusal_reason,
)
from link.mavlink.connection import Target
from link.mavlink.errors import LinkError
from link.mavlink.items import Autopilot
from link.mavlink.modes import (
    PX4_MAIN_AUTO,
    Role,
    RoverMode,
    custom_mode,
    in_role,
    is_auto,
    mode_name,
    px4_custom_mode,
    set_mode_params,
)
from link.sim.clock import SimClock
from link.sim.gnss import GnssConfig
from link.sim.rover import Mode, Rover, RoverConfig

mavlink = mavutil.mavlink
GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
ROVER = Target(1, 1, Autopilot.ARDUPILOTMEGA, mavlink.MAV_TYPE_GROUND_ROVER)
STEP_S = 0.02


def _wire(msg):
    return mavlink.MAVLink(None).parse_buffer(msg.pack(GCS))[0]


class Peer:
    """The rover behind a client: what the client sends reaches it packed as on the wire;
    the first ``drop`` sent messages are lost, and the answers to the first ``mute`` that
    arrive; each wait is one 20 ms step of the rover's clock."""

    def __init__(self, rover: Rover, drop: int = 0, mute: int = 0, deaf: bool = False) -> None:
        self.rover, self.drop, self.mute, self.deaf = rover, drop, mute, deaf
        self.sent: list = []
        self._inbox: list = []
        self.client = CommandClient(self.send, ROVER, rover.clock.now, self.wait)

    def send(self, msg) -> None:
        self.sent.append(msg)
        if self.drop > 0:
            self.drop -= 1
            return
        if self.deaf:
            return
        answers = self.rover.handle(_wire(msg))
        if self.mute > 0:
            self.mute -= 1
        else:
            self._inbox += answers

    def wait(self) -> None:
        got, self._inbox = self._inbox + self.rover.step(STEP_S), []
        for msg in got:
            self.client.observe(msg)


def _rover(**kw) -> Rover:
    rover = Rover(RoverConfig(**kw), TopocentricFrame(45.0, 7.0, 100.0), SimClock(1.0))
    rover.step(STEP_S)
    return rover


def _no_fix() -> Rover:
    return _rover(gnss=GnssConfig(dropout_rate_hz=1e6, dropout_duration_s=1e6))


def test_arm_is_acknowledged_once() -> None:
    peer = Peer(_rover())
    peer.client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, what="arm")
    assert peer.rover.armed and len(peer.sent) == 1
    (msg,) = peer.sent
    assert (msg.command, msg.param1, msg.confirmation) == (
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
        1.0,
        0,
    )


def test_a_refused_arm_without_a_fix_is_a_gnss_refusal_with_the_vehicles_reason() -> None:
    peer = Peer(_no_fix())
    with pytest.raises(CommandRefused) as info:
        peer.client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, what="arm")
    exc = info.value
    assert isinstance(exc, LinkError)
    assert exc.result == mavlink.MAV_RESULT_FAILED and exc.reason == Refusal.GNSS
    assert "PreArm: GPS 1: Bad fix" in exc.texts
    assert str(exc).startswith("the vehicle refused to arm (MAV_RESULT 4): ")
    assert not peer.rover.armed


def test_auto_without_a_mission_is_refused_for_another_reason() -> None:
    peer = Peer(_rover())
    with pytest.raises(CommandRefused) as info:
        peer.client.set_mode(Role.MISSION, "switch to AUTO", lambda: peer.rover.mode)
    assert info.value.reason == Refusal.OTHER
    assert any("No Mission" in t for t in info.value.texts)


def test_an_unknown_command_is_unsupported() -> None:
    peer = Peer(_rover())
    with pytest.raises(CommandRefused) as info:
        peer.client.command(mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1.0, what="terminate")
    assert info.value.reason == Refusal.UNSUPPORTED


def test_set_mode_hold_sends_the_rover_mode_number() -> None:
    peer = Peer(_rover())
    peer.rover.mode = Mode.MANUAL
    peer.client.set_mode(Role.HOLD, "switch to HOLD", lambda: peer.rover.mode)
    assert peer.rover.mode == Mode.HOLD == RoverMode.HOLD
    (msg,) = peer.sent
    assert (msg.param1, msg.param2) == (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Mode.HOLD)


def test_a_lost_command_is_sent_again_with_the_confirmation_counting() -> None:
    peer = Peer(_rover(), drop=2)
    t0 = peer.rover.clock.now()
    peer.client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, what="arm", timeout_s=0.5)
    assert [m.confirmation for m in peer.sent] == [0, 1, 2] and peer.rover.armed
    assert peer.rover.clock.now() - t0 == pytest.approx(1.0, abs=3 * STEP_S)  # vehicle clock


def test_a_lost_ack_is_not_resent_when_the_effect_shows() -> None:
    peer = Peer(_rover(), mute=1)
    peer.client.command(
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
        1.0,
        what="arm",
        done=lambda: peer.rover.armed,
        timeout_s=0.2,
    )
    assert peer.rover.armed and len(peer.sent) == 1  # the ack was lost, the arm was not


def test_no_answer_at_all_ends_after_the_tries() -> None:
    peer = Peer(_rover(), deaf=True)
    with pytest.raises(CommandUnanswered) as info:
        peer.client.command(mavlink.MAV_CMD_MISSION_START, what="start", tries=3, timeout_s=0.2)
    assert len(peer.sent) == 3 and isinstance(info.value, LinkError)
    assert str(info.value) == "no answer from the vehicle to 'start' after 3 tries"


@pytest.mark.parametrize(
    "texts, result, reason",
    [
        (["PreArm: GPS 1: Bad fix"], mavlink.MAV_RESULT_FAILED, Refusal.GNSS),
        (["PreArm: Need 3D Fix"], mavlink.MAV_RESULT_FAILED, Refusal.GNSS),
        (["Arming denied: GPS fix too low"], mavlink.MAV_RESULT_DENIED, Refusal.GNSS),
        (["PreArm: Throttle (RC3) is not neutral"], mavlink.MAV_RESULT_FAILED, Refusal.OTHER),
        ([], mavlink.MAV_RESULT_TEMPORARILY_REJECTED, Refusal.OTHER),
        (["PreArm: GPS 1: Bad fix"], mavlink.MAV_RESULT_UNSUPPORTED, Refusal.UNSUPPORTED),
    ],
)
def test_the_refusal_reason_comes_from_the_result_and_the_vehicles_text(texts, result, reason):
    assert refusal_reason(result, texts) == reason


def test_mode_tables_are_pymavlinks() -> None:
    ap, px4 = Autopilot.ARDUPILOTMEGA, Autopilot.PX4
    assert (RoverMode.MANUAL, RoverMode.HOLD, RoverMode.AUTO) == (0, 4, 10)
    assert mavutil.mode_mapping_rover[RoverMode.AUTO] == "AUTO"
    assert (Mode.MANUAL, Mode.HOLD, Mode.AUTO) == tuple(RoverMode)
    assert set_mode_params(ap, Role.HOLD) == (1.0, 4.0, 0.0)
    # PX4: main mode AUTO (4) with sub mode LOITER (3) / MISSION (4)
    assert set_mode_params(px4, Role.HOLD) == (1.0, 4.0, 3.0)
    assert custom_mode(px4, Role.MISSION) == px4_custom_mode(PX4_MAIN_AUTO, 4) == 4 << 16 | 4 << 24
    assert in_role(px4, 4 << 16 | 4 << 24, Role.MISSION) and not in_role(ap, 4, Role.MISSION)
    assert is_auto(px4, 4 << 16 | 3 << 24) and is_auto(ap, 10) and not is_auto(ap, 4)
    assert mode_name(ap, 4) == "HOLD" and mode_name(px4, 4 << 16 | 3 << 24) == "LOITER"
    assert mode_name(ap, 99) == "99"
    assert Target(1, 1, ap, 10, custom_mode=10).in_auto
    assert Target(1, 1, px4, 10, custom_mode=4 << 16 | 4 << 24).in_auto
