"""The vehicle-side MissionServer driven directly with a fake clock (no sockets)."""

from __future__ import annotations

import pytest

from link.mavlink import mavutil
from link.mavlink.items import MissionItem, MissionResult, MissionType
from link.mavlink.mission_server import MissionServer, ServerConfig

mavlink = mavutil.mavlink


def wire(msg, src=(255, 190)):
    """``msg`` as the server would receive it: packed by ``src`` and parsed again."""
    mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    parser = mavlink.MAVLink(None)
    out = parser.parse_buffer(msg.pack(mav))
    assert out and len(out) == 1
    return out[0]


def count(n, mtype=0):
    return mavlink.MAVLink_mission_count_message(1, 1, n, mtype)


def item(seq, mtype=0, lat=450000000):
    return MissionItem(seq, 16, x=lat + seq, y=70000000, mission_type=mtype).to_message(1, 1)


def types(msgs):
    return [m.get_type() for m in msgs]


def ack_code(msgs):
    acks = [m for m in msgs if m.get_type() == "MISSION_ACK"]
    assert acks, types(msgs)
    return acks[-1].type


def upload(srv, n, src=(255, 190), t=0.0, mtype=0):
    out = srv.handle(wire(count(n, mtype), src), t)
    for seq in range(n):
        out = srv.handle(wire(item(seq, mtype), src), t)
    return out


@pytest.mark.parametrize(
    "flavour, request_type", [("px4", "MISSION_REQUEST_INT"), ("ardupilot", "MISSION_REQUEST")]
)
def test_upload_requests_each_item_in_the_flavours_style(flavour, request_type):
    srv = MissionServer(ServerConfig(flavour=flavour))
    out = srv.handle(wire(count(3)), 0.0)
    assert types(out) == [request_type] and out[0].seq == 0
    out = upload(srv, 3)
    assert ack_code(out) == MissionResult.ACCEPTED
    got = srv.items()
    if flavour == "ardupilot":
        assert got[0].x == 0  # download shows the current home, not the uploaded item
        assert [i.x for i in got[1:]] == [450000001, 450000002]
    else:
        assert [i.x for i in got] == [450000000, 450000001, 450000002]


def test_no_space_reports_capacity_like_ardupilot():
    srv = MissionServer(ServerConfig(flavour="ardupilot", capacity=5))
    out = srv.handle(wire(count(6)), 0.0)
    assert ack_code(out) == MissionResult.NO_SPACE
    assert types(out) == ["MISSION_ACK", "STATUSTEXT"]  # ArduPilot's order
    assert out[1].text == "Only 5 items are supported"


def test_second_uploader_is_denied_until_the_first_finishes():
    srv = MissionServer(ServerConfig())
    srv.handle(wire(count(2), src=(250, 1)), 0.0)
    assert ack_code(srv.handle(wire(count(2)), 0.1)) == MissionResult.DENIED
    out = srv.handle(wire(item(0), src=(250, 1)), 0.2)
    out = srv.handle(wire(item(1), src=(250, 1)), 0.3)
    assert ack_code(out) == MissionResult.ACCEPTED
    assert ack_code(upload(srv, 1, t=0.4)) == MissionResult.ACCEPTED


def test_stalled_uploader_times_out_and_no_longer_blocks():
    srv = MissionServer(ServerConfig(transfer_timeout_s=1.0))
    srv.handle(wire(count(2), src=(250, 1)), 0.0)
    out = srv.tick(2.0)
    assert ack_code(out) == MissionResult.OPERATION_CANCELLED
    assert not srv.upload_in_progress
    assert ack_code(upload(srv, 1, t=2.1)) == MissionResult.ACCEPTED


def test_ardupilot_answers_an_unrequested_item_with_invalid_sequence_and_goes_on():
    srv = MissionServer(ServerConfig(flavour="ardupilot"))
    srv.handle(wire(count(3)), 0.0)
    assert ack_code(srv.handle(wire(item(2)), 0.1)) == MissionResult.INVALID_SEQUENCE
    assert srv.upload_in_progress
    srv.handle(wire(item(0)), 0.2)
    assert ack_code(srv.handle(wire(item(0)), 0.3)) == MissionResult.INVALID_SEQUENCE  # a repeat
    out = srv.handle(wire(item(1)), 0.4)
    assert types(out) == ["MISSION_REQUEST"] and out[0].seq == 2
    assert ack_code(srv.handle(wire(item(2)), 0.5)) == MissionResult.ACCEPTED


def test_px4_ignores_an_item_out_of_sequence():
    srv = MissionServer(ServerConfig(flavour="px4"))
    srv.handle(wire(count(3)), 0.0)
    assert srv.handle(wire(item(2)), 0.1) == []
    assert srv.upload_in_progress
    assert ack_code(upload(srv, 3, t=0.2)) == MissionResult.ACCEPTED


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_item_after_the_upload_ended(flavour):
    srv = MissionServer(ServerConfig(flavour=flavour))
    upload(srv, 3)
    last = ack_code(srv.handle(wire(item(2)), 1.0))  # the client missed the final ACK
    other = ack_code(srv.handle(wire(item(1)), 1.0))
    assert other == MissionResult.ERROR
    # PX4 acknowledges a repeat of the last item again; ArduPilot has no upload: ERROR.
    assert last == (MissionResult.ERROR if flavour == "ardupilot" else MissionResult.ACCEPTED)


def test_ardupilot_rerequests_after_one_second():
    srv = MissionServer(ServerConfig(flavour="ardupilot"))
    srv.handle(wire(count(2)), 0.0)
    assert "MISSION_REQUEST" not in types(srv.tick(0.9))
    again = srv.tick(1.05)
    assert "MISSION_REQUEST" in types(again)


def test_repeated_count():
    ap = MissionServer(ServerConfig(flavour="ardupilot"))
    ap.handle(wire(count(3)), 0.0)
    ap.handle(wire(item(0)), 0.1)
    out = ap.handle(wire(count(3)), 0.2)  # ArduPilot restarts the upload
    assert types(out) == ["MISSION_REQUEST"] and out[0].seq == 0
    px4 = MissionServer(ServerConfig(flavour="px4"))
    assert px4.handle(wire(count(3)), 0.0)[0].seq == 0
    assert px4.handle(wire(count(3)), 0.1)[0].seq == 0  # before item 0: asks again
    px4.handle(wire(item(0)), 0.2)
    assert ack_code(px4.handle(wire(count(3)), 0.3)) == MissionResult.ERROR  # and goes on
    assert px4.upload_in_progress
    out = px4.handle(wire(item(1)), 0.4)
    assert types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 2


def test_lost_item_is_requested_again_and_duplicates_do_not_advance():
    srv = MissionServer(ServerConfig(request_timeout_s=0.2))
    srv.handle(wire(count(2)), 0.0)
    assert types(srv.tick(0.1)) == ["MISSION_CURRENT"]  # not yet due; the stream runs
    again = srv.tick(0.3)
    assert types(again) == ["MISSION_REQUEST_INT"] and again[0].seq == 0
    srv.handle(wire(item(0)), 0.35)
    assert srv.handle(wire(item(0)), 0.4) == []
    assert srv.upload_in_progress and len(srv.items()) == 0


def test_ardupilot_truncates_at_count_and_writes_items_as_they_arrive():
    srv = MissionServer(ServerConfig(flavour="ardupilot"))
    upload(srv, 6)
    assert len(srv.items()) == 6
    srv.handle(wire(count(4)), 1.0)
    assert len(srv.items()) == 4  # truncated at MISSION_COUNT
    srv.handle(wire(item(0)), 1.1)
    srv.handle(wire(item(1, lat=460000000)), 1.2)
    cancel = mavlink.MAVLink_mission_ack_message(1, 1, MissionResult.OPERATION_CANCELLED, 0)
    srv.handle(wire(cancel), 1.3)
    got = srv.items()
    assert not srv.upload_in_progress and len(got) == 4
    assert got[1].x == 460000001  # new
    assert got[2].x == 450000002 and got[3].x == 450000003  # old: a partial mission


def test_ardupilot_denies_a_download_while_it_receives():
    srv = MissionServer(ServerConfig(flavour="ardupilot"))
    srv.handle(wire(count(3)), 0.0)
    out = srv.handle(wire(mavlink.MAVLink_mission_request_list_message(1, 1, 0)), 0.1)
    assert ack_code(out) == MissionResult.DENIED


def test_ardupilot_sends_back_what_it_stores():
    srv = MissionServer(ServerConfig(flavour="ardupilot"))
    speed = MissionItem(1, 178, frame=2, param1=1.0, param2=0.4, param3=-1.0)
    srv.handle(wire(count(2)), 0.0)
    srv.handle(wire(item(0)), 0.0)
    srv.handle(wire(speed.to_message(1, 1)), 0.0)
    assert srv.items()[1].frame == 0 and srv.items()[1].param2 == pytest.approx(0.4)
    vertex = MissionItem(
        0,
        5001,
        frame=0,
        param1=3.0,
        param2=0.0,
        x=1,
        y=2,
        z=5.0,
        autocontinue=1,
        mission_type=MissionType.FENCE,
    )
    srv.handle(wire(count(1, MissionType.FENCE)), 1.0)
    srv.handle(wire(vertex.to_message(1, 1)), 1.0)
    back = srv.items(MissionType.FENCE)[0]
    assert (back.autocontinue, back.z, back.param1, back.x, back.y) == (0, 0.0, 3.0, 1, 2)


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_clear_all(flavour):
    srv = MissionServer(ServerConfig(flavour=flavour))
    upload(srv, 3)
    out = srv.handle(wire(mavlink.MAVLink_mission_clear_all_message(1, 1, MissionType.ALL)), 1.0)
    if flavour == "ardupilot":
        assert ack_code(out) == MissionResult.UNSUPPORTED and len(srv.items()) == 3
    else:
        assert ack_code(out) == MissionResult.ACCEPTED and srv.items() == []


def test_px4_cancel_keeps_the_previous_mission():
    srv = MissionServer(ServerConfig(flavour="px4"))
    upload(srv, 2)
    srv.handle(wire(count(5)), 1.0)
    srv.handle(wire(item(0)), 1.1)
    cancel = mavlink.MAVLink_mission_ack_message(1, 1, MissionResult.OPERATION_CANCELLED, 0)
    srv.handle(wire(cancel), 1.2)
    assert not srv.upload_in_progress and len(srv.items()) == 2


def test_fence_and_mission_are_stored_apart():
    srv = MissionServer(ServerConfig(flavour="ardupilot"))
    upload(srv, 4, mtype=MissionType.FENCE)
    assert len(srv.items(MissionType.FENCE)) == 4 and len(srv.items()) == 1  # home only


def test_download_answers_int_and_legacy_requests():
    srv = MissionServer(ServerConfig())
    upload(srv, 2)
    out = srv.handle(wire(mavlink.MAVLink_mission_request_list_message(1, 1, 0)), 1.0)
    assert types(out) == ["MISSION_COUNT"] and out[0].count == 2
    out = srv.handle(wire(mavlink.MAVLink_mission_request_int_message(1, 1, 1, 0)), 1.0)
    assert types(out) == ["MISSION_ITEM_INT"] and out[0].x == 450000001
    out = srv.handle(wire(mavlink.MAVLink_mission_request_message(1, 1, 1, 0)), 1.0)
    assert types(out) == ["MISSION_ITEM"] and out[0].x == pytest.approx(45.0000001)


def test_mission_current_stream_and_set_current():
    srv = MissionServer(ServerConfig(current_interval_s=0.5))
    upload(srv, 3)
    out = srv.handle(wire(mavlink.MAVLink_mission_set_current_message(1, 1, 2)), 1.0)
    assert types(out) == ["MISSION_CURRENT"] and out[0].seq == 2 and out[0].total == 3
    assert types(srv.tick(1.2)) == []
    streamed = srv.tick(1.6)
    assert types(streamed) == ["MISSION_CURRENT"] and streamed[0].seq == 2


def test_messages_for_other_systems_are_ignored():
    srv = MissionServer(ServerConfig())
    other = mavlink.MAVLink_mission_count_message(7, 1, 2, 0)
    assert srv.handle(wire(other), 0.0) == []


def test_do_set_reverse_is_a_supported_mission_command():
    """Reverse spurs need DO_SET_REVERSE (194) in the mission; an unknown command is refused."""
    from link.mavlink.items import Cmd, Frame

    srv = MissionServer(ServerConfig(flavour="ardupilot"))
    reverse = MissionItem(2, Cmd.DO_SET_REVERSE, frame=Frame.MISSION, param1=1.0)
    srv.handle(wire(count(3)), 0.0)
    srv.handle(wire(item(0)), 0.0)
    srv.handle(wire(item(1)), 0.0)
    out = srv.handle(wire(reverse.to_message(1, 1)), 0.0)
    assert ack_code(out) == MissionResult.ACCEPTED
    stored = srv.items(MissionType.MISSION)
    assert stored[2].command == Cmd.DO_SET_REVERSE and stored[2].param1 == 1.0

    srv = MissionServer(ServerConfig(flavour="ardupilot"))
    srv.handle(wire(count(1)), 0.0)
    bogus = MissionItem(0, 193, frame=Frame.MISSION).to_message(1, 1)
    assert ack_code(srv.handle(wire(bogus), 0.0)) == MissionResult.UNSUPPORTED
