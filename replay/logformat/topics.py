"""The run log's topics: one spec per topic, the single source of the writer, reader and docs.

As the mcap library's ``records.py`` defines each record's fields once with its ``write`` and
``read``, each JSON topic here is one :class:`JsonTopic` of typed :class:`Field` s. From that
spec come the JSON Schema in the file's Schema record (:meth:`JsonTopic.json_schema`), the
casting of every value written (:meth:`JsonTopic.encode`), the type check and numpy columns
of every value read (:meth:`JsonTopic.accepts`, :meth:`JsonTopic.table`) and the field tables
of docs/mcap-topics.md (:func:`replay.logformat.docs.topics_markdown`). The Foxglove topics
take their spec from the foxglove-schemas-protobuf classes (:data:`PROTOBUF_TOPICS`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.GeoJSON_pb2 import GeoJSON
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log

LOG_FORMAT = "weed-mission-run-log"
LOG_VERSION = 1
METADATA_NAME = "weed-mission"  # MCAP metadata record: format, version, generator, created
MCAP_MAGIC = b"\x89MCAP0\r\n"
PLAN_FORMAT = "weed-mission-plan"

TOPIC_FIX = "/vehicle/fix"
TOPIC_TELEMETRY = "/vehicle/telemetry"
TOPIC_PLAN_JSON = "/plan/json"
TOPIC_PLAN_GEOJSON = "/plan/geojson"
TOPIC_EVENTS = "/events"
TOPIC_ESTIMATE = "/tool/estimate"
TOPIC_TRIGGER = "/tool/trigger"
TOPIC_TOOL_STATUS = "/tool/status"
TOPIC_CAN = "/can/frames"
TOPIC_MISSION_CURRENT = "/mission/current"
TOPIC_MISSION_REACHED = "/mission/reached"
TOPIC_MISSION_PASS = "/mission/pass"
TOPIC_DETECTION = "/camera/detection"

#: /events levels, by name: foxglove.Log's own Level enum (DEBUG 1 .. FATAL 5), lower-cased.
LEVELS = {name.lower(): num for name, num in Log.Level.items() if num}
LEVEL_NAMES = {v: k for k, v in LEVELS.items()} | {0: "unknown"}

# The tool's enumerations as the log spells them: the lower-case names of the DBC's value
# tables (link/can/extraction_tool.dbc; link/can/protocol.py), in the order of their numbers;
# no_ack is the companion's own outcome, never on the bus. replay/ may not import link/, so
# tests/test_formats_agree.py checks that the three agree.
TOOL_STATES = ("disarmed", "ready", "busy", "fault")
TOOL_RESULTS = ("accepted", "extracted", "missed", "fault", "rejected", "no_ack")
TOOL_FAULTS = ("none", "actuator_stall", "overcurrent", "unspecified")
CAN_DIRECTIONS = ("tx", "rx")

_DTYPES = {
    "number": float,
    "integer": np.int64,
    "boolean": bool,
    "string": object,
    "string[]": object,
}


@dataclass(frozen=True)
class Table:
    """One topic's messages as columns: ``table["x"]`` is an (N,) numpy array, ``t`` seconds."""

    topic: str
    columns: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.columns["t"]) if "t" in self.columns else 0

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]


@dataclass(frozen=True)
class Field:
    """One JSON field: how it is declared, written, checked on reading and held in a column."""

    name: str
    # "number" (null allowed -> NaN) | "integer" | "boolean" | "string" | "number[9]"
    # | "string[]" (a list of strings, held as a tuple per message)
    kind: str
    unit: str
    doc: str
    enum: tuple[str, ...] = ()

    def schema(self) -> dict[str, Any]:
        """This field's JSON Schema property."""
        if self.kind == "number":
            p: dict[str, Any] = {"type": ["number", "null"]}
        elif self.kind == "number[9]":
            p = {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9}
        elif self.kind == "string[]":
            p = {"type": "array", "items": {"type": "string"}}
        else:
            p = {"type": self.kind}
        if self.enum:
            p["enum"] = list(self.enum)
        p["description"] = f"{self.doc} [{self.unit}]" if self.unit else self.doc
        return p

    def encode(self, value: Any) -> Any:
        """Plain JSON values: numpy scalars become Python ones, non-finite numbers null."""
        if self.kind == "number":
            if value is None:
                return None
            v = float(value)
            return v if math.isfinite(v) else None
        if self.kind == "integer":
            return int(value)
        if self.kind == "boolean":
            return bool(value)
        if self.kind == "number[9]":
            v9 = [float(v) for v in np.asarray(value, dtype=float).ravel()]
            if len(v9) != 9:
                raise ValueError(f"{self.name} needs 9 numbers (3x3), got {len(v9)}")
            return v9
        if self.kind == "string[]":
            if isinstance(value, str):
                raise ValueError(f"{self.name} needs a list of strings, got a string")
            return [str(v) for v in value]
        s = str(value)
        if self.enum and s not in self.enum:
            raise ValueError(f"{self.name} must be one of {', '.join(self.enum)}, got {s!r}")
        return s

    def accepts(self, v: Any) -> bool:
        """``v`` is a JSON value of this field's kind (what :meth:`column` can hold)."""
        if self.kind == "number":
            return v is None or (isinstance(v, int | float) and not isinstance(v, bool))
        if self.kind == "integer":
            return isinstance(v, int) and not isinstance(v, bool) and -(2**63) <= v < 2**63
        if self.kind == "boolean":
            return isinstance(v, bool)
        if self.kind == "number[9]":
            return (
                isinstance(v, list)
                and len(v) == 9
                and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
            )
        if self.kind == "string[]":
            return isinstance(v, list) and all(isinstance(x, str) for x in v)
        return isinstance(v, str)

    def column(self, vals: list[Any]) -> np.ndarray:
        """The decoded values as one numpy column (null numbers become NaN)."""
        if self.kind == "number":
            return np.array([np.nan if v is None else v for v in vals], dtype=float)
        if self.kind == "number[9]":
            return np.array(vals, dtype=float).reshape(-1, 9)
        if self.kind == "string[]":
            col = np.empty(len(vals), dtype=object)
            col[:] = [tuple(v) for v in vals]
            return col
        return np.array(vals, dtype=_DTYPES[self.kind])


@dataclass(frozen=True)
class JsonTopic:
    """A JSON topic: its name, schema name, doc and fields, all of them required."""

    topic: str
    schema_name: str
    doc: str
    fields: tuple[Field, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def json_schema(self) -> dict[str, Any]:
        """JSON Schema (draft 2020-12) of one message, written into the MCAP Schema record."""
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": self.schema_name,
            "description": self.doc,
            "type": "object",
            "properties": {f.name: f.schema() for f in self.fields},
            "required": list(self.names),
        }

    def encode(self, values: dict[str, Any]) -> bytes:
        """One compact JSON message from exactly its fields (a missing or extra key raises)."""
        if set(values) != set(self.names):
            missing = set(self.names) - set(values)
            extra = set(values) - set(self.names)
            raise ValueError(f"{self.topic}: missing {sorted(missing)}, unknown {sorted(extra)}")
        out = {f.name: f.encode(values[f.name]) for f in self.fields}
        return json.dumps(out, separators=(",", ":"), allow_nan=False).encode()

    def accepts(self, row: dict[str, Any]) -> bool:
        """Every field of this topic in ``row`` has a value of its kind."""
        return all(f.accepts(row[f.name]) for f in self.fields)

    def table(self, rows: list[dict[str, Any]]) -> Table:
        """Decoded messages (dicts holding at least these fields) as columns; a value of the
        wrong kind raises TypeError, ValueError or OverflowError."""
        return Table(self.topic, {f.name: f.column([r[f.name] for r in rows]) for f in self.fields})

    def empty(self) -> Table:
        """The table of a topic without messages: every column, length 0."""
        return Table(
            self.topic,
            {
                f.name: np.zeros((0, 9)) if f.kind == "number[9]" else np.zeros(0, _DTYPES[f.kind])
                for f in self.fields
            },
        )


_T = Field("t", "number", "s", "run clock time (= MCAP log time)")

TELEMETRY = JsonTopic(
    TOPIC_TELEMETRY,
    "weed_mission.Telemetry",
    "Autopilot state, one message per telemetry cycle (10 Hz typical).",
    (
        _T,
        Field("lat", "number", "deg", "WGS84 latitude"),
        Field("lon", "number", "deg", "WGS84 longitude"),
        Field("alt", "number", "m", "ellipsoidal height"),
        Field("x", "number", "m", "ENU east in the plan's origin"),
        Field("y", "number", "m", "ENU north in the plan's origin"),
        Field("yaw", "number", "rad", "heading, plan convention: CCW from east"),
        Field("heading_deg", "number", "deg", "heading, MAVLink convention: CW from north"),
        Field("ground_speed_mps", "number", "m/s", "ground speed"),
        Field("mission_seq", "integer", "", "current mission item (MAVLink seq)"),
        Field("mode", "string", "", "autopilot flight mode name, e.g. AUTO, HOLD, MANUAL"),
        Field("armed", "boolean", "", "motors armed"),
        Field(
            "gps_fix_type",
            "integer",
            "",
            "MAVLink GPS_FIX_TYPE (3 = 3D, 5 = RTK float, 6 = RTK fixed)",
        ),
        Field("satellites", "integer", "", "satellites used"),
    ),
)

ESTIMATE = JsonTopic(
    TOPIC_ESTIMATE,
    "weed_mission.ToolEstimate",
    "Kalman-filter estimate of the tool-centre pose (antenna_to_tool_m ahead of the antenna).",
    (
        _T,
        Field("x", "number", "m", "ENU east of the tool centre"),
        Field("y", "number", "m", "ENU north of the tool centre"),
        Field("yaw", "number", "rad", "heading, CCW from east"),
        Field("covariance", "number[9]", "m, rad", "3x3 covariance of (x, y, yaw), row-major"),
    ),
)

TRIGGER = JsonTopic(
    TOPIC_TRIGGER,
    "weed_mission.ToolTrigger",
    "One ToolTrigger CAN frame sent (every re-send is logged, with attempt > 1).",
    (
        _T,
        Field("weed_index", "integer", "", "index of the weed in plan.weeds (the CAN WeedIndex)"),
        Field("weed_id", "string", "", "plan weed id"),
        Field("can_seq", "integer", "", "CAN trigger sequence number Seq (mod 256)"),
        Field("attempt", "integer", "", "1 for the first transmission, 2.. for re-sends"),
        Field("lateral_mm", "number", "mm", "weed across track from the tool centre, + left"),
        Field("along_mm", "number", "mm", "weed along track from the tool centre, + ahead"),
        Field("x", "number", "m", "estimated tool-centre east when sent"),
        Field("y", "number", "m", "estimated tool-centre north when sent"),
        Field("yaw", "number", "rad", "estimated heading when sent, CCW from east"),
    ),
)

TOOL_STATUS = JsonTopic(
    TOPIC_TOOL_STATUS,
    "weed_mission.ToolStatus",
    "A ToolStatus answer from the tool, or no_ack when the companion gave up waiting.",
    (
        _T,
        Field("weed_index", "integer", "", "WeedIndex answered"),
        Field("weed_id", "string", "", "plan weed id"),
        Field("can_seq", "integer", "", "Seq answered"),
        Field("state", "string", "", "tool state after handling it", TOOL_STATES),
        Field(
            "result",
            "string",
            "",
            "accepted is the ack; extracted/missed/fault/rejected are "
            "final; no_ack: no answer after all re-sends",
            TOOL_RESULTS,
        ),
        Field("fault", "string", "", "fault code", TOOL_FAULTS),
    ),
)

CAN_FRAME = JsonTopic(
    TOPIC_CAN,
    "weed_mission.CanFrame",
    "Every raw CAN frame, both ways.",
    (
        _T,
        Field("direction", "string", "", "tx: sent by the companion, rx: received", CAN_DIRECTIONS),
        Field("arbitration_id", "integer", "", "CAN identifier"),
        Field("extended", "boolean", "", "29-bit identifier"),
        Field("data", "string", "", "payload bytes, lower-case hex"),
    ),
)

MISSION_CURRENT = JsonTopic(
    TOPIC_MISSION_CURRENT,
    "weed_mission.MissionCurrent",
    "MISSION_CURRENT changed: the autopilot now heads for this item.",
    (_T, Field("seq", "integer", "", "mission item seq")),
)

MISSION_REACHED = JsonTopic(
    TOPIC_MISSION_REACHED,
    "weed_mission.MissionReached",
    "MISSION_ITEM_REACHED: the autopilot passed this item.",
    (_T, Field("seq", "integer", "", "mission item seq")),
)

PASS_KINDS = ("plan", "resume", "revisit")

MISSION_PASS = JsonTopic(
    TOPIC_MISSION_PASS,
    "weed_mission.MissionPass",
    "A pass over the field starts: every trigger from then until the next pass belongs to it.",
    (
        _T,
        Field("pass", "integer", "", "1 for the run's plan, 2.. for each revisit pass"),
        Field(
            "kind",
            "string",
            "",
            "plan: the plan as given; resume: the rest of an interrupted mission, planned "
            "from the vehicle's pose (--resume); revisit: the weeds not extracted, planned "
            "from the end pose (--revisit)",
            PASS_KINDS,
        ),
        Field("weeds", "string[]", "", "ids of the weeds this pass plans to bring under the tool"),
        Field("waypoints", "integer", "", "waypoints of the pass's plan"),
        Field("continues", "string[]", "", "logs of earlier runs this one continues (pass 1)"),
    ),
)

DETECTION = JsonTopic(
    TOPIC_DETECTION,
    "weed_mission.CameraDetection",
    "A CameraDetection CAN frame from the weed camera, placed in the field from the estimated "
    "tool pose and associated with a planned weed (mission/run/detections.py).",
    (
        _T,
        Field("weed_index", "integer", "", "associated weed in plan.weeds; -1: none"),
        Field("weed_id", "string", "", "associated plan weed id; empty: none"),
        Field("along_mm", "number", "mm", "seen weed along track from the tool centre, + ahead"),
        Field("lateral_mm", "number", "mm", "seen weed across track from the tool centre, + left"),
        Field("confidence", "number", "", "the detector's confidence, 0..1"),
        Field("x", "number", "m", "the detection in the field, ENU east"),
        Field("y", "number", "m", "the detection in the field, ENU north"),
        Field("est_x", "number", "m", "the weed's position estimate after this detection, east"),
        Field("est_y", "number", "m", "... north"),
        Field("est_sigma_m", "number", "m", "1-sigma of that estimate per axis"),
    ),
)

JSON_TOPICS: dict[str, JsonTopic] = {
    t.topic: t
    for t in (
        TELEMETRY,
        ESTIMATE,
        TRIGGER,
        TOOL_STATUS,
        CAN_FRAME,
        MISSION_CURRENT,
        MISSION_REACHED,
        MISSION_PASS,
        DETECTION,
    )
}

#: /plan/json: the whole plan.json; its schema pins only the format and the top-level keys.
PLAN_SCHEMA_NAME = "weed_mission.Plan"
PLAN_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": PLAN_SCHEMA_NAME,
    "description": "The complete plan.json the run followed (docs/plan-format.md); one message.",
    "type": "object",
    "properties": {"format": {"const": PLAN_FORMAT}, "version": {"type": "integer"}},
    "required": ["format", "version", "origin", "robot", "weeds", "path", "waypoints"],
}

#: The Foxglove topics: protobuf, schema = the class's full name and file descriptor set.
PROTOBUF_TOPICS: dict[str, type] = {
    TOPIC_FIX: LocationFix,
    TOPIC_PLAN_GEOJSON: GeoJSON,
    TOPIC_EVENTS: Log,
}

#: The message encoding this format writes on each of its topics.
ENCODINGS: dict[str, str] = (
    dict.fromkeys(PROTOBUF_TOPICS, "protobuf")
    | dict.fromkeys(JSON_TOPICS, "json")
    | {TOPIC_PLAN_JSON: "json"}
)
