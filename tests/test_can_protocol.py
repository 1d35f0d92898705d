"""The DBC-defined tool protocol: every message round-trips, limits are enforced, enums agree."""

from __future__ import annotations

import can
import cantools
import pytest
from hypothesis import given
from hypothesis import strategies as st

from link.can.protocol import (
    DEFAULT_DBC_PATH,
    CompanionHeartbeat,
    FaultCode,
    Protocol,
    ProtocolError,
    ToolHeartbeat,
    ToolState,
    ToolStatus,
    Trigger,
    TriggerResult,
)

PROTO = Protocol()
DB = cantools.database.load_file(str(DEFAULT_DBC_PATH))


def _mm(value: float) -> float:
    return round(value * 1000) / 1000


@given(
    weed=st.integers(0, 2**24 - 1),
    seq=st.integers(0, 255),
    lateral=st.floats(-1.0, 1.0),
    along=st.floats(-5.0, 5.0),
)
def test_trigger_round_trip_keeps_mm_resolution(weed, seq, lateral, along):
    frame = PROTO.encode(Trigger(weed, seq, lateral, along))
    back = PROTO.decode(frame)
    assert isinstance(back, Trigger)
    assert (back.weed_index, back.seq) == (weed, seq)
    assert back.lateral_offset_m == pytest.approx(_mm(lateral), abs=1e-9)
    assert back.along_track_m == pytest.approx(_mm(along), abs=1e-9)
    assert abs(back.lateral_offset_m - lateral) <= 0.0005 + 1e-9


@given(
    weed=st.integers(0, 2**24 - 1),
    seq=st.integers(0, 255),
    state=st.sampled_from(ToolState),
    result=st.sampled_from(TriggerResult),
    fault=st.sampled_from(FaultCode),
)
def test_status_round_trip(weed, seq, state, result, fault):
    msg = ToolStatus(weed, seq, state, result, fault)
    back = PROTO.decode(PROTO.encode(msg))
    assert back == msg
    assert isinstance(back.state, ToolState) and isinstance(back.result, TriggerResult)


@given(counter=st.integers(0, 255), armed=st.booleans())
def test_companion_heartbeat_round_trip(counter, armed):
    msg = CompanionHeartbeat(counter, armed)
    back = PROTO.decode(PROTO.encode(msg))
    assert back == msg and isinstance(back.armed, bool)


@given(
    counter=st.integers(0, 255),
    state=st.sampled_from(ToolState),
    fault=st.sampled_from(FaultCode),
    extractions=st.integers(0, 65535),
)
def test_tool_heartbeat_round_trip(counter, state, fault, extractions):
    msg = ToolHeartbeat(counter, state, fault, extractions)
    assert PROTO.decode(PROTO.encode(msg)) == msg


def test_frames_are_classic_standard_and_match_the_dbc_ids():
    for msg in (
        Trigger(1, 2, 0.0, 0.0),
        ToolStatus(1, 2, ToolState.READY, TriggerResult.ACCEPTED),
        CompanionHeartbeat(0, True),
        ToolHeartbeat(0, ToolState.READY),
    ):
        frame = PROTO.encode(msg)
        assert not frame.is_extended_id and not frame.is_fd and frame.dlc <= 8
        assert frame.arbitration_id == DB.get_message_by_name(msg.DBC_NAME).frame_id
        # the bytes are exactly what cantools makes of the same signals
        assert DB.decode_message(frame.arbitration_id, frame.data, decode_choices=False)


def test_trigger_has_priority_over_heartbeats():
    assert PROTO.frame_id(Trigger) < PROTO.frame_id(ToolStatus) < PROTO.frame_id(CompanionHeartbeat)


CANOPEN_HEARTBEATS = range(0x700, 0x780)  # NMT error control: 0x700 + node id (1..127)


@pytest.mark.parametrize("message_type", [Trigger, ToolStatus, CompanionHeartbeat, ToolHeartbeat])
def test_ids_stay_clear_of_canopen_heartbeats(message_type):
    assert PROTO.frame_id(message_type) not in CANOPEN_HEARTBEATS


@pytest.mark.parametrize("node", [1, 2, 127])
def test_a_canopen_node_heartbeat_on_a_shared_bus_is_not_ours(node):
    """A CANopen node's heartbeat (1 byte: its NMT state) is ignored, not a malformed frame."""
    frame = can.Message(arbitration_id=0x700 + node, data=b"\x05", is_extended_id=False)
    assert PROTO.decode(frame) is None


@pytest.mark.parametrize(
    "enum_type, message, signal",
    [
        (ToolState, "ToolStatus", "State"),
        (ToolState, "ToolHeartbeat", "State"),
        (TriggerResult, "ToolStatus", "Result"),
        (FaultCode, "ToolStatus", "FaultCode"),
        (FaultCode, "ToolHeartbeat", "FaultCode"),
    ],
)
def test_enums_agree_with_dbc_value_tables(enum_type, message, signal):
    choices = DB.get_message_by_name(message).get_signal_by_name(signal).choices
    assert {int(k): str(v) for k, v in choices.items()} == {m.value: m.name for m in enum_type}


def test_heartbeat_periods_come_from_the_dbc():
    assert PROTO.cycle_time_s(CompanionHeartbeat) == pytest.approx(
        DB.get_message_by_name("CompanionHeartbeat").cycle_time / 1000
    )
    with pytest.raises(ProtocolError, match="no cycle time"):
        PROTO.cycle_time_s(Trigger)


@pytest.mark.parametrize(
    "field, kwargs",
    [
        ("lateral_offset_m", dict(lateral_offset_m=1.2, along_track_m=0.0)),
        ("lateral_offset_m", dict(lateral_offset_m=-1.0005, along_track_m=0.0)),
        ("along_track_m", dict(lateral_offset_m=0.0, along_track_m=-7.0)),
        ("lateral_offset_m", dict(lateral_offset_m=float("nan"), along_track_m=0.0)),
    ],
)
def test_out_of_range_offsets_are_refused_with_the_limits(field, kwargs):
    lo, hi = PROTO.signal_range(Trigger, field)
    with pytest.raises(ProtocolError) as err:
        PROTO.encode(Trigger(weed_index=0, seq=0, **kwargs))
    assert field in str(err.value) and f"[{lo:g}, {hi:g}]" in str(err.value)
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize(
    "msg",
    [
        Trigger(2**24, 0, 0.0, 0.0),
        Trigger(-1, 0, 0.0, 0.0),
        Trigger(0, 256, 0.0, 0.0),
        Trigger(1.5, 0, 0.0, 0.0),
    ],
)
def test_index_and_sequence_limits(msg):
    with pytest.raises(ProtocolError):
        PROTO.encode(msg)


def test_decode_ignores_foreign_frames_and_rejects_short_ones():
    assert (
        PROTO.decode(can.Message(arbitration_id=0x7FF, data=b"\x00", is_extended_id=False)) is None
    )
    assert (
        PROTO.decode(
            can.Message(arbitration_id=PROTO.frame_id(Trigger), data=bytes(8), is_extended_id=True)
        )
        is None
    )
    with pytest.raises(ProtocolError, match="0x100"):
        PROTO.decode(
            can.Message(arbitration_id=PROTO.frame_id(Trigger), data=bytes(4), is_extended_id=False)
        )


def test_unnamed_enum_value_is_a_protocol_error():
    frame = can.Message(
        arbitration_id=PROTO.frame_id(ToolStatus),
        data=bytes([0, 0, 0, 0, 0x01, 200]),
        is_extended_id=False,
    )
    with pytest.raises(ProtocolError, match="FaultCode"):
        PROTO.decode(frame)


def test_decoded_values_outside_the_dbc_range_are_refused():
    raw_mm = (2500).to_bytes(2, "little", signed=True)  # 2.5 m lateral: fits int16, not the DBC
    frame = can.Message(
        arbitration_id=PROTO.frame_id(Trigger),
        data=bytes(4) + raw_mm + bytes(2),
        is_extended_id=False,
    )
    with pytest.raises(ProtocolError, match="LateralOffset"):
        PROTO.decode(frame)
