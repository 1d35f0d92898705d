"""Enumerations that two formats spell each: the DBC, link/can/protocol.py and the run log.

Each layer keeps its own home (replay/ may not import link/, tests/test_layering.py), so
this test, which may import both, is what keeps them one: every tool state, trigger result
and fault code has the same name and number in the DBC (link/can/extraction_tool.dbc) and
in protocol.py's enums, the log's /tool/status schema spells exactly those names, lower-case,
in the order of their numbers, and the companion's own outcomes (ToolClient's Outcome, the
analysis' final results) are names the log can hold. Also the other numbers the log's
schemas and docs name: foxglove.Log levels and MAVLink GPS fix types.
"""

from __future__ import annotations

import re
from enum import IntEnum
from pathlib import Path

import cantools
import pytest
from foxglove_schemas_protobuf.Log_pb2 import Log
from pymavlink.dialects.v20 import common as mavlink

from link.can.protocol import DEFAULT_DBC_PATH, FaultCode, ToolState, TriggerResult
from link.can.tool_client import Outcome
from replay.logformat import JSON_TOPICS, TOPIC_TELEMETRY, TOPIC_TOOL_STATUS
from replay.logformat.topics import LEVELS
from replay.weeds import FINAL_RESULTS

ROOT = Path(__file__).resolve().parent.parent
DB = cantools.database.load_file(str(DEFAULT_DBC_PATH))
STATUS = {f.name: f for f in JSON_TOPICS[TOPIC_TOOL_STATUS].fields}
STATUS_SCHEMA = JSON_TOPICS[TOPIC_TOOL_STATUS].json_schema()["properties"]
NO_ACK = "no_ack"  # the companion's outcome when the tool never answered: not on the bus


def dbc_choices(message: str, signal: str) -> dict[int, str]:
    choices = DB.get_message_by_name(message).get_signal_by_name(signal).choices
    assert choices, f"{message}.{signal} has no value table in the DBC"
    return {int(k): str(v) for k, v in choices.items()}


def log_names(enum_type: type[IntEnum]) -> tuple[str, ...]:
    """The names as the log writes them: lower-case, in the order of their numbers."""
    return tuple(m.name.lower() for m in sorted(enum_type, key=lambda m: m.value))


# (protocol enum, the DBC signals carrying it, the /tool/status field holding its name)
ENUMS = [
    (ToolState, [("ToolStatus", "State"), ("ToolHeartbeat", "State")], "state"),
    (TriggerResult, [("ToolStatus", "Result")], "result"),
    (FaultCode, [("ToolStatus", "FaultCode"), ("ToolHeartbeat", "FaultCode")], "fault"),
]


@pytest.mark.parametrize(
    "enum_type, signals, field", ENUMS, ids=lambda v: getattr(v, "__name__", v)
)
def test_dbc_and_protocol_agree_on_every_name_and_number(enum_type, signals, field):
    for message, signal in signals:
        assert dbc_choices(message, signal) == {m.value: m.name for m in enum_type}, (
            message,
            signal,
        )


@pytest.mark.parametrize(
    "enum_type, signals, field", ENUMS, ids=lambda v: getattr(v, "__name__", v)
)
def test_the_log_schema_spells_the_protocol_names(enum_type, signals, field):
    expected = log_names(enum_type) + ((NO_ACK,) if enum_type is TriggerResult else ())
    assert STATUS[field].enum == expected
    assert STATUS_SCHEMA[field]["enum"] == list(expected)  # what the file's Schema record says
    # and the numbers the DBC gives them, read back through the log's order
    (message, signal), *_ = signals
    wire = dbc_choices(message, signal)
    assert [wire[n].lower() for n in sorted(wire)] == [n for n in expected if n != NO_ACK]


def test_the_companions_outcomes_are_log_results():
    """ToolClient's outcomes: the final TriggerResults by name, plus no_ack; each is a result
    the log can hold, and the analysis' final results are exactly these."""
    outcomes = {o.value for o in Outcome}
    finals = {r.name.lower() for r in TriggerResult if r != TriggerResult.ACCEPTED}
    assert outcomes == finals | {NO_ACK}
    assert outcomes <= set(STATUS["result"].enum)
    assert set(FINAL_RESULTS) == outcomes and len(FINAL_RESULTS) == len(outcomes)
    assert Outcome.NO_ACK.value == NO_ACK


def test_companion_arming_is_a_boolean_on_the_wire():
    """CompanionHeartbeat.Armed: 0 DISARMED, 1 ARMED; protocol.py carries it as a bool."""
    assert dbc_choices("CompanionHeartbeat", "Armed") == {0: "DISARMED", 1: "ARMED"}


def test_the_can_protocol_doc_tables_carry_the_dbc_values():
    doc = (ROOT / "docs" / "can-protocol.md").read_text(encoding="utf-8")
    states = dict(re.findall(r"^\| (\d+) \| `([A-Z_]+)` \|", doc, flags=re.M))
    assert {int(k): v for k, v in states.items()} == dbc_choices("ToolStatus", "State")
    for signal in ("Result", "FaultCode"):
        row = re.search(rf"^\| [\d-]+ \| `{signal}` \|.*$", doc, flags=re.M)
        assert row, signal
        listed = {int(n): name for n, name in re.findall(r"(\d+) `([A-Z_]+)`", row.group(0))}
        assert listed == dbc_choices("ToolStatus", signal), signal


def test_event_levels_are_foxglove_log_levels():
    assert LEVELS == {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
    assert all(Log.Level.Value(name.upper()) == num for name, num in LEVELS.items())
    doc = (ROOT / "docs" / "mcap-topics.md").read_text(encoding="utf-8")
    listed = re.search(r"`level` \(([^)]*)\)", doc)
    assert listed, "docs/mcap-topics.md no longer lists the /events levels"
    pairs = re.findall(r"([A-Z]+) (\d)", listed.group(1))
    assert {name.lower(): int(num) for name, num in pairs} == LEVELS


def test_telemetry_fix_types_are_mavlinks():
    (fix,) = (f for f in JSON_TOPICS[TOPIC_TELEMETRY].fields if f.name == "gps_fix_type")
    named = dict(re.findall(r"(\d) = ([^,)]+)", fix.doc))
    assert named == {"3": "3D", "5": "RTK float", "6": "RTK fixed"}
    assert mavlink.GPS_FIX_TYPE_3D_FIX == 3
    assert mavlink.GPS_FIX_TYPE_RTK_FLOAT == 5
    assert mavlink.GPS_FIX_TYPE_RTK_FIXED == 6
