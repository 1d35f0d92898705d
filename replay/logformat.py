"""The run log: one MCAP file per run, written and read by this one module.

Like the mcap library's own reader/writer pair, the format lives in one place: the topic
names, the schemas and the encode/decode of every message are defined here once, and
:class:`RunLogWriter` and :func:`read_run_log` are built from those definitions. The topics
are documented in ``docs/mcap-topics.md``.

Usage (``mission run``)::

    with RunLogWriter("run.mcap", plan=plan, clock=sim.now) as log:
        log.event("info", "mission started")
        log.fix(lat, lon, alt, horizontal_accuracy_m=0.02)
        log.telemetry(lat=..., lon=..., alt=..., x=..., y=..., yaw=..., heading_deg=...,
                      ground_speed_mps=..., mission_seq=..., mode="AUTO", armed=True,
                      gps_fix_type=6, satellites=17)
        ...

Crash safety. Messages go into small zstd chunks; a background thread closes the open chunk
and writes it out every ``flush_interval_s`` (0.5 s by default, then ``fsync``), so a
``kill -9`` or a power loss costs at most that much data, and the file on disk is always a
readable MCAP prefix (header + whole chunks). Only ``close()`` writes the summary and footer;
:func:`read_run_log` reads a file without them up to the last intact record, with a warning.
The log is written under its final name as it goes (it must survive a crash), so the writer
never overwrites: it refuses an existing file with :class:`RunLogExistsError`.

Time. Every message's MCAP log time is the run's single clock (``clock()``, seconds; real or
simulated, possibly sped up) in integer nanoseconds; the JSON topics repeat it as ``t`` in
seconds, the Foxglove ones as ``timestamp``.
"""

from __future__ import annotations

import json
import math
import os
import struct
import threading
import zlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from io import BytesIO
from pathlib import Path
from typing import IO, Any

import numpy as np
import zstandard
from foxglove_schemas_protobuf.GeoJSON_pb2 import GeoJSON
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.message import DecodeError
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

LOG_FORMAT = "weed-mission-run-log"
LOG_VERSION = 1
METADATA_NAME = "weed-mission"  # MCAP metadata record: format, version, generator, created
MCAP_MAGIC = b"\x89MCAP0\r\n"
PLAN_FORMAT = "weed-mission-plan"
#: A fix with a horizontal accuracy but no vertical one gets this many times the horizontal
#: sigma as its vertical sigma, and the covariance type APPROXIMATED (GNSS heights are
#: typically 1.5-2x worse than positions; 0 would claim a perfect vertical fix).
VERTICAL_FROM_HORIZONTAL = 2.0

# Topics ----------------------------------------------------------------------------------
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

LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
LEVEL_NAMES = {v: k for k, v in LEVELS.items()} | {0: "unknown"}

TOOL_STATES = ("disarmed", "ready", "busy", "fault")
TOOL_RESULTS = ("accepted", "extracted", "missed", "fault", "rejected", "no_ack")
TOOL_FAULTS = ("none", "actuator_stall", "overcurrent", "unspecified")


#: Decompression budget. A chunk may inflate to at most MAX_CHUNK_BYTES, and to at most
#: MAX_CHUNK_RATIO times its compressed size once past CHUNK_RATIO_FLOOR. The writer's chunks
#: hold 256 KiB (or one larger message: the plan, a few MB even for big fields) and real log
#: data inflates 3-30x; a decompression bomb (a 32 KB chunk claiming 1 GiB) is refused before
#: anything is inflated, and a chunk that inflates past its declared size is cut off there.
MAX_CHUNK_BYTES = 256 * 1024 * 1024
MAX_CHUNK_RATIO = 200
CHUNK_RATIO_FLOOR = 16 * 1024 * 1024
#: All chunks of one file together inflate to at most MAX_CHUNK_BYTES + MAX_LOG_RATIO x the
#: file's size, so many small bombs cannot add up to unbounded work either.
MAX_LOG_RATIO = 50


class RunLogError(Exception):
    """A file that is not a readable run log: not MCAP, another version, or missing topics."""


class _HostileChunk(McapError):
    """A chunk over the decompression budget: damaged, or built to exhaust memory."""


class RunLogExistsError(FileExistsError):
    """The writer never overwrites a log: the target file already exists."""


# JSON topic definitions: the one source for schema, writer casting and reader columns ------


@dataclass(frozen=True)
class Field:
    name: str
    kind: str  # "number" (null allowed -> NaN) | "integer" | "boolean" | "string" | "number[9]"
    unit: str
    doc: str
    enum: tuple[str, ...] = ()


@dataclass(frozen=True)
class JsonTopic:
    topic: str
    schema_name: str
    doc: str
    fields: tuple[Field, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def json_schema(self) -> dict[str, Any]:
        """JSON Schema (draft 2020-12) of one message, written into the MCAP Schema record."""
        props: dict[str, Any] = {}
        for f in self.fields:
            if f.kind == "number":
                p: dict[str, Any] = {"type": ["number", "null"]}
            elif f.kind == "number[9]":
                p = {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9}
            else:
                p = {"type": f.kind}
            if f.enum:
                p["enum"] = list(f.enum)
            p["description"] = f"{f.doc} [{f.unit}]" if f.unit else f.doc
            props[f.name] = p
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": self.schema_name,
            "description": self.doc,
            "type": "object",
            "properties": props,
            "required": list(self.names),
        }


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
        Field("direction", "string", "", "tx: sent by the companion, rx: received", ("tx", "rx")),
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
    )
}

PLAN_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "weed_mission.Plan",
    "description": "The complete plan.json the run followed (docs/plan-format.md); one message.",
    "type": "object",
    "properties": {"format": {"const": PLAN_FORMAT}, "version": {"type": "integer"}},
    "required": ["format", "version", "origin", "robot", "weeds", "path", "waypoints"],
}

PROTOBUF_TOPICS: dict[str, type] = {
    TOPIC_FIX: LocationFix,
    TOPIC_PLAN_GEOJSON: GeoJSON,
    TOPIC_EVENTS: Log,
}


def _cast(f: Field, value: Any) -> Any:
    """Plain JSON values: numpy scalars become Python ones, non-finite numbers null."""
    if f.kind == "number":
        if value is None:
            return None
        v = float(value)
        return v if math.isfinite(v) else None
    if f.kind == "integer":
        return int(value)
    if f.kind == "boolean":
        return bool(value)
    if f.kind == "number[9]":
        v9 = [float(v) for v in np.asarray(value, dtype=float).ravel()]
        if len(v9) != 9:
            raise ValueError(f"{f.name} needs 9 numbers (3x3), got {len(v9)}")
        return v9
    s = str(value)
    if f.enum and s not in f.enum:
        raise ValueError(f"{f.name} must be one of {', '.join(f.enum)}, got {s!r}")
    return s


def encode_json(spec: JsonTopic, values: dict[str, Any]) -> bytes:
    """One JSON message of ``spec`` from exactly its fields (a missing or extra key raises)."""
    if set(values) != set(spec.names):
        missing = set(spec.names) - set(values)
        extra = set(values) - set(spec.names)
        raise ValueError(f"{spec.topic}: missing {sorted(missing)}, unknown {sorted(extra)}")
    out = {f.name: _cast(f, values[f.name]) for f in spec.fields}
    return json.dumps(out, separators=(",", ":"), allow_nan=False).encode()


def plan_geojson(plan: dict[str, Any]) -> str:
    """The plan for Foxglove's Map panel: field, obstacles, path (via waypoints), weeds.

    The path is drawn through the plan's waypoints, which stay within 0.05 m of the sampled
    path (docs/plan-format.md), so no geodetic conversion is needed here.
    """
    features: list[dict[str, Any]] = []

    def add(kind: str, geometry: dict[str, Any], **props: Any) -> None:
        features.append(
            {"type": "Feature", "geometry": geometry, "properties": {"kind": kind, **props}}
        )

    fld = plan.get("field", {}).get("wgs84")
    if fld:
        add("field", {"type": "Polygon", "coordinates": [fld]}, name="field")
    for ob in plan.get("obstacles", []):
        if ob.get("wgs84"):
            add(
                "obstacle",
                {"type": "Polygon", "coordinates": [ob["wgs84"]]},
                name=ob.get("name", ""),
            )
    wps = plan.get("waypoints", [])
    if len(wps) >= 2:
        add(
            "path",
            {"type": "LineString", "coordinates": [[w["lon"], w["lat"]] for w in wps]},
            name="planned path",
        )
    for w in plan.get("weeds", []):
        add("weed", {"type": "Point", "coordinates": [w["lon"], w["lat"]]}, name=str(w["id"]))
    return json.dumps({"type": "FeatureCollection", "features": features}, separators=(",", ":"))


def _timestamp(msg: Any, log_time_ns: int) -> None:
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(log_time_ns, 1_000_000_000)


# Writer ------------------------------------------------------------------------------------


class RunLogWriter:
    """Writes one run's log incrementally; thread-safe; use as a context manager.

    ``plan`` is the plan dict the run follows (as loaded from plan.json): it is logged whole
    on /plan/json and drawn on /plan/geojson when the writer opens. ``clock`` is the run's
    clock in seconds; every method stamps its message with ``clock()`` unless given ``t``.
    Data reaches the disk at least every ``flush_interval_s`` of wall time (fsync'ed when
    ``fsync``), so a crash loses no more than that. Raises :class:`RunLogExistsError` if
    ``path`` exists.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        plan: dict[str, Any],
        clock: Callable[[], float],
        flush_interval_s: float = 0.5,
        fsync: bool = True,
        generator: str = "weed-mission",
    ) -> None:
        if not (flush_interval_s > 0):
            raise ValueError("flush_interval_s must be > 0")
        self.path = Path(path)
        self._clock = clock
        self._fsync = fsync
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._file: IO[bytes] = open(self.path, "xb")
        except FileExistsError:
            raise RunLogExistsError(
                f"{self.path}: a log already exists there; it is never overwritten "
                "(choose another name or move it away)"
            ) from None
        try:
            self._open(plan, generator, flush_interval_s)
        except BaseException:
            self._file.close()
            self.path.unlink(missing_ok=True)  # we created it a moment ago: nothing was logged
            raise

    def _open(self, plan: dict[str, Any], generator: str, flush_interval_s: float) -> None:
        self._sync_dir()
        self._lock = threading.Lock()
        self._closed = False
        self._dirty = False
        self._seq: dict[int, int] = {}
        # No per-message index: chunks hold <= flush_interval_s of data, so the chunk index
        # alone seeks finely, and the reader need not parse one index record per message.
        self._mcap = Writer(
            self._file,
            chunk_size=256 * 1024,
            compression=CompressionType.ZSTD,
            index_types=IndexType.CHUNK | IndexType.METADATA,
        )
        self._mcap.start(profile="", library=generator)
        self._mcap.add_metadata(
            METADATA_NAME,
            {
                "format": LOG_FORMAT,
                "version": str(LOG_VERSION),
                "generator": generator,
                "created": datetime.now(UTC).isoformat(timespec="seconds"),
            },
        )
        self._channels: dict[str, int] = {}
        for spec in JSON_TOPICS.values():
            self._channels[spec.topic] = self._json_channel(
                spec.topic, spec.schema_name, spec.json_schema()
            )
        self._channels[TOPIC_PLAN_JSON] = self._json_channel(
            TOPIC_PLAN_JSON, "weed_mission.Plan", PLAN_SCHEMA
        )
        for topic, cls in PROTOBUF_TOPICS.items():
            sid = self._mcap.register_schema(
                name=cls.DESCRIPTOR.full_name,
                encoding="protobuf",
                data=build_file_descriptor_set(cls).SerializeToString(),
            )
            self._channels[topic] = self._mcap.register_channel(topic, "protobuf", sid)
        t0 = self._ns(None)
        self._add(
            TOPIC_PLAN_JSON, t0, json.dumps(plan, separators=(",", ":"), allow_nan=False).encode()
        )
        self._add(TOPIC_PLAN_GEOJSON, t0, GeoJSON(geojson=plan_geojson(plan)).SerializeToString())
        self.flush()
        self._stop = threading.Event()
        self._flusher = threading.Thread(
            target=self._flush_loop,
            args=(flush_interval_s,),
            name=f"runlog-flush {self.path.name}",
            daemon=True,
        )
        self._flusher.start()

    # -- plumbing
    def _json_channel(self, topic: str, name: str, schema: dict[str, Any]) -> int:
        sid = self._mcap.register_schema(
            name=name, encoding="jsonschema", data=json.dumps(schema).encode()
        )
        return self._mcap.register_channel(topic, "json", sid)

    def _sync_dir(self) -> None:
        """Make the new directory entry durable, so a power loss cannot lose the whole file."""
        try:
            fd = os.open(self.path.parent, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)

    def _ns(self, t: float | None) -> int:
        t = self._clock() if t is None else t
        ns = round(float(t) * 1e9)
        if ns < 0:
            raise ValueError(f"log time must be >= 0 s, got {t}")
        return ns

    def _add(self, topic: str, ns: int, data: bytes) -> None:
        cid = self._channels[topic]
        with self._lock:
            if self._closed:
                raise ValueError(f"{self.path}: log is closed")
            seq = self._seq.get(cid, 0)
            self._seq[cid] = seq + 1
            self._mcap.add_message(
                channel_id=cid, log_time=ns, data=data, publish_time=ns, sequence=seq
            )
            self._dirty = True

    def _json(self, spec: JsonTopic, t: float | None, values: dict[str, Any]) -> None:
        ns = self._ns(t)
        values["t"] = ns / 1e9
        self._add(spec.topic, ns, encode_json(spec, values))

    def _flush_loop(self, interval: float) -> None:
        while not self._stop.wait(interval):
            self.flush()

    def flush(self) -> None:
        """Write the open chunk out now (and fsync). Called every flush interval anyway."""
        with self._lock:
            if self._closed or not self._dirty:
                return
            self._mcap.flush()  # closes the open chunk and flushes the file object (mcap >= 1.6)
            self._dirty = False
            fd = self._file.fileno()
        if self._fsync:
            try:  # outside the lock: a slow card must not stall the control loop
                os.fsync(fd)
            except OSError:
                pass

    # -- topics
    def fix(
        self,
        lat: float,
        lon: float,
        alt: float,
        *,
        horizontal_accuracy_m: float | None = None,
        vertical_accuracy_m: float | None = None,
        t: float | None = None,
    ) -> None:
        """A GNSS fix (/vehicle/fix, foxglove.LocationFix). Accuracies are 1-sigma, metres
        (MAVLink GPS_RAW_INT h_acc, v_acc); given, they become a diagonal ENU covariance
        (DIAGONAL_KNOWN). With only the horizontal one, the vertical sigma is
        VERTICAL_FROM_HORIZONTAL times it and the type APPROXIMATED; with none, UNKNOWN."""
        ns = self._ns(t)
        msg = LocationFix(
            frame_id="gnss", latitude=float(lat), longitude=float(lon), altitude=float(alt)
        )
        _timestamp(msg, ns)
        if horizontal_accuracy_m is not None and math.isfinite(horizontal_accuracy_m):
            h = float(horizontal_accuracy_m)
            v = vertical_accuracy_m
            if v is not None and math.isfinite(v):
                msg.position_covariance_type = LocationFix.DIAGONAL_KNOWN
            else:
                v = VERTICAL_FROM_HORIZONTAL * h
                msg.position_covariance_type = LocationFix.APPROXIMATED
            h2, v2 = h * h, float(v) ** 2
            msg.position_covariance.extend([h2, 0, 0, 0, h2, 0, 0, 0, v2])
        self._add(TOPIC_FIX, ns, msg.SerializeToString())

    def telemetry(
        self,
        *,
        lat: float,
        lon: float,
        alt: float,
        x: float,
        y: float,
        yaw: float,
        heading_deg: float,
        ground_speed_mps: float,
        mission_seq: int,
        mode: str,
        armed: bool,
        gps_fix_type: int,
        satellites: int,
        t: float | None = None,
    ) -> None:
        """Autopilot state (/vehicle/telemetry). x, y: ENU in the plan's origin."""
        self._json(
            TELEMETRY,
            t,
            dict(
                lat=lat,
                lon=lon,
                alt=alt,
                x=x,
                y=y,
                yaw=yaw,
                heading_deg=heading_deg,
                ground_speed_mps=ground_speed_mps,
                mission_seq=mission_seq,
                mode=mode,
                armed=armed,
                gps_fix_type=gps_fix_type,
                satellites=satellites,
            ),
        )

    def estimate(
        self,
        x: float,
        y: float,
        yaw: float,
        covariance: Sequence[float] | np.ndarray,
        *,
        t: float | None = None,
    ) -> None:
        """Kalman-filter tool-centre pose and its 3x3 (x, y, yaw) covariance (/tool/estimate)."""
        self._json(ESTIMATE, t, dict(x=x, y=y, yaw=yaw, covariance=covariance))

    def trigger(
        self,
        *,
        weed_index: int,
        weed_id: str,
        can_seq: int,
        attempt: int,
        lateral_mm: float,
        along_mm: float,
        x: float,
        y: float,
        yaw: float,
        t: float | None = None,
    ) -> None:
        """A ToolTrigger frame sent (/tool/trigger); (x, y, yaw) the estimated tool-centre pose."""
        self._json(
            TRIGGER,
            t,
            dict(
                weed_index=weed_index,
                weed_id=weed_id,
                can_seq=can_seq,
                attempt=attempt,
                lateral_mm=lateral_mm,
                along_mm=along_mm,
                x=x,
                y=y,
                yaw=yaw,
            ),
        )

    def tool_status(
        self,
        *,
        weed_index: int,
        weed_id: str,
        can_seq: int,
        state: str,
        result: str,
        fault: str = "none",
        t: float | None = None,
    ) -> None:
        """A ToolStatus answer, or result="no_ack" when the companion gave up (/tool/status).

        ``state``, ``result``, ``fault`` take the lower-case names of link.can.protocol's
        ToolState / TriggerResult / FaultCode (e.g. ``ToolState.READY.name.lower()``).
        """
        self._json(
            TOOL_STATUS,
            t,
            dict(
                weed_index=weed_index,
                weed_id=weed_id,
                can_seq=can_seq,
                state=state,
                result=result,
                fault=fault,
            ),
        )

    def can_frame(
        self,
        direction: str,
        arbitration_id: int,
        data: bytes,
        *,
        extended: bool = False,
        t: float | None = None,
    ) -> None:
        """A raw CAN frame, ``direction`` "tx" (sent by us) or "rx" (/can/frames)."""
        self._json(
            CAN_FRAME,
            t,
            dict(
                direction=direction,
                arbitration_id=arbitration_id,
                extended=extended,
                data=bytes(data).hex(),
            ),
        )

    def event(
        self, level: str, text: str, *, name: str = "mission", t: float | None = None
    ) -> None:
        """A human-readable event (/events, foxglove.Log); level debug|info|warning|error|fatal."""
        if level not in LEVELS:
            raise ValueError(f"level must be one of {', '.join(LEVELS)}, got {level!r}")
        ns = self._ns(t)
        msg = Log(level=LEVELS[level], message=str(text), name=name)
        _timestamp(msg, ns)
        self._add(TOPIC_EVENTS, ns, msg.SerializeToString())

    def mission_current(self, seq: int, *, t: float | None = None) -> None:
        """The autopilot's current mission item changed (/mission/current)."""
        self._json(MISSION_CURRENT, t, dict(seq=seq))

    def mission_reached(self, seq: int, *, t: float | None = None) -> None:
        """The autopilot reached a mission item (/mission/reached)."""
        self._json(MISSION_REACHED, t, dict(seq=seq))

    def close(self) -> None:
        """Write the summary and footer (indexes for fast seeking) and close. Idempotent."""
        if getattr(self, "_closed", True):
            return
        self._stop.set()
        self._flusher.join(timeout=5.0)
        with self._lock:
            self._closed = True
            try:
                self._mcap.finish()
                self._file.flush()
                if self._fsync:
                    os.fsync(self._file.fileno())
            finally:
                self._file.close()

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# Reader ------------------------------------------------------------------------------------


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
class Event:
    t: float
    level: str
    text: str
    name: str


@dataclass
class RunLog:
    """Everything in one run log, decoded. Tables are empty (len 0) for absent topics."""

    path: str
    plan: dict[str, Any] | None
    fixes: Table  # t, lat, lon, alt, h_var, v_var (NaN when unknown)
    telemetry: Table
    estimates: Table
    triggers: Table
    tool_status: Table
    can_frames: Table
    mission_current: Table
    mission_reached: Table
    events: list[Event]
    geojson: str | None
    metadata: dict[str, str]
    counts: dict[str, int]  # messages per topic
    complete: bool  # the footer was reached: the writer closed the log
    warnings: list[str] = field(default_factory=list)
    damage: str | None = None  # where and why reading stopped early (truncated or damaged)


_FIX_COLUMNS = ("t", "lat", "lon", "alt", "h_var", "v_var")


def _empty(spec: JsonTopic) -> Table:
    cols: dict[str, np.ndarray] = {}
    for f in spec.fields:
        if f.kind == "number[9]":
            cols[f.name] = np.zeros((0, 9))
        else:
            cols[f.name] = np.zeros(0, dtype=_DTYPES[f.kind])
    return Table(spec.topic, cols)


def _json_int(text: str) -> int | float:
    """An integer literal as ``int``, or as ``float`` (possibly ``inf``) beyond 300 digits, so
    a logged value cannot overflow later in ``float()`` (as in mission/jsonio.py)."""
    return int(text) if len(text) <= 300 else float(text)


def _loads(data: bytes) -> Any:
    return json.loads(data, parse_int=_json_int)


_DTYPES = {"number": float, "integer": np.int64, "boolean": bool, "string": object}


def _json_table(spec: JsonTopic, datas: list[bytes], warnings: list[str]) -> Table:
    if not datas:
        return _empty(spec)
    try:  # one parse for all messages: much faster than one json.loads each
        rows = _loads(b"[" + b",".join(datas) + b"]")
    except (ValueError, RecursionError):
        rows = []
        for i, d in enumerate(datas):
            try:
                rows.append(_loads(d))
            except (ValueError, RecursionError):  # RecursionError: nested too deeply
                warnings.append(f"{spec.topic}: message {i} is not valid JSON; skipped")
    names = set(spec.names)
    good = [r for r in rows if isinstance(r, dict) and names <= r.keys()]
    if len(good) < len(rows):
        warnings.append(
            f"{spec.topic}: {len(rows) - len(good)} message(s) lack fields "
            f"{', '.join(spec.names)}; skipped"
        )
    if not good:
        return _empty(spec)
    try:
        return _columns(spec, good)
    except (TypeError, ValueError, OverflowError):
        pass  # some message has a field of the wrong type: sort them out one by one
    typed = [r for r in good if all(_typed(f, r[f.name]) for f in spec.fields)]
    warnings.append(
        f"{spec.topic}: {len(good) - len(typed)} message(s) have fields of the wrong type; skipped"
    )
    return _columns(spec, typed) if typed else _empty(spec)


def _typed(f: Field, v: Any) -> bool:
    """``v`` is a JSON value of the field's kind (what the columns below can hold)."""
    if f.kind == "number":
        return v is None or (isinstance(v, int | float) and not isinstance(v, bool))
    if f.kind == "integer":
        return isinstance(v, int) and not isinstance(v, bool) and -(2**63) <= v < 2**63
    if f.kind == "boolean":
        return isinstance(v, bool)
    if f.kind == "number[9]":
        return (
            isinstance(v, list)
            and len(v) == 9
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
        )
    return isinstance(v, str)


def _columns(spec: JsonTopic, good: list[dict[str, Any]]) -> Table:
    cols: dict[str, np.ndarray] = {}
    for f in spec.fields:
        vals = [r[f.name] for r in good]
        if f.kind == "number":
            cols[f.name] = np.array([np.nan if v is None else v for v in vals], dtype=float)
        elif f.kind == "number[9]":
            cols[f.name] = np.array(vals, dtype=float).reshape(-1, 9)
        elif f.kind == "string":
            cols[f.name] = np.array(vals, dtype=object)
        else:
            cols[f.name] = np.array(vals, dtype=_DTYPES[f.kind])
    return Table(spec.topic, cols)


def _fix_table(datas: list[bytes], times: list[int], warnings: list[str]) -> Table:
    good, bad = [], 0
    msg = LocationFix()
    for d, ns in zip(datas, times, strict=True):
        try:
            msg.ParseFromString(d)
        except DecodeError:
            bad += 1
        else:
            good.append((d, ns))
    if bad:
        warnings.append(f"{TOPIC_FIX}: {bad} message(s) are not a LocationFix; skipped")
        datas, times = [d for d, _ in good], [ns for _, ns in good]
    n = len(datas)
    out = np.full((n, len(_FIX_COLUMNS)), np.nan)
    for i, d in enumerate(datas):
        msg.ParseFromString(d)
        cov = msg.position_covariance
        known = msg.position_covariance_type != LocationFix.UNKNOWN and len(cov) == 9
        out[i, 1:] = (
            msg.latitude,
            msg.longitude,
            msg.altitude,
            cov[0] if known else np.nan,
            cov[8] if known else np.nan,
        )
    out[:, 0] = np.asarray(times, dtype=np.int64) / 1e9
    return Table(TOPIC_FIX, {c: out[:, j].copy() for j, c in enumerate(_FIX_COLUMNS)})


# What a cut-off or damaged file raises while being walked (corrupt chunk payloads surface
# as decompressor errors).
_TRUNCATION_ERRORS: tuple[type[BaseException], ...] = (
    McapError,
    ValueError,
    struct.error,
    EOFError,
    MemoryError,
    zstandard.ZstdError,
    RuntimeError,
    IndexError,
    KeyError,
    TypeError,
    OverflowError,
)


def read_run_log(
    path: str | os.PathLike[str], *, require_plan: bool = True, require_trajectory: bool = True
) -> RunLog:
    """Read a run log, also one cut short by a crash (up to its last intact record, warned).

    Raises :class:`RunLogError` for a file that is missing, not MCAP, of another log version,
    without /plan/json (when ``require_plan``) or without any /vehicle/fix or
    /vehicle/telemetry message (when ``require_trajectory``). When such a lack comes from
    damage (a cut, a bad CRC, garbage, a chunk over the decompression budget), the error says
    the log is damaged and where, not merely that the topic is missing.
    """
    p = Path(path)
    try:
        fh = open(p, "rb")
    except OSError as exc:
        raise RunLogError(f"{p}: cannot open: {exc.strerror or exc}") from None
    warnings: list[str] = []
    with fh:
        if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise RunLogError(f"{p}: not an MCAP file (no MCAP magic at the start)")
        fh.seek(0)
        channels, datas, times, metadata, complete, damage = _scan(fh, p, warnings)
    by_topic: dict[str, list[bytes]] = {}
    t_topic: dict[str, list[int]] = {}
    for cid, ch in channels.items():
        by_topic.setdefault(ch.topic, []).extend(datas.get(cid, []))
        t_topic.setdefault(ch.topic, []).extend(times.get(cid, []))

    if metadata.get("format") == LOG_FORMAT and metadata.get("version") != str(LOG_VERSION):
        raise RunLogError(
            f"{p}: run-log version {metadata.get('version')} is not supported "
            f"(this tool reads version {LOG_VERSION})"
        )
    plan = None
    plan_problem = None  # why a /plan/json message that is there cannot be used
    plans = by_topic.get(TOPIC_PLAN_JSON, [])
    if plans:
        try:
            plan = _loads(plans[0])
        except (ValueError, RecursionError):  # RecursionError: nested too deeply
            plan_problem = "is not valid JSON"
        if plan is not None and (not isinstance(plan, dict) or plan.get("format") != PLAN_FORMAT):
            plan_problem = "is not a weed-mission plan"
            plan = None
        if plan_problem:
            warnings.append(f"{TOPIC_PLAN_JSON}: {plan_problem}; ignored")
    geojson = None
    if by_topic.get(TOPIC_PLAN_GEOJSON):
        try:
            geojson = GeoJSON.FromString(by_topic[TOPIC_PLAN_GEOJSON][0]).geojson
        except DecodeError:
            warnings.append(f"{TOPIC_PLAN_GEOJSON}: not a foxglove.GeoJSON message; ignored")
    events = []
    lg = Log()
    for d, ns in zip(by_topic.get(TOPIC_EVENTS, []), t_topic.get(TOPIC_EVENTS, []), strict=True):
        try:
            lg.ParseFromString(d)
        except DecodeError:
            warnings.append(f"{TOPIC_EVENTS}: a message is not a foxglove.Log; skipped")
            continue
        events.append(Event(ns / 1e9, LEVEL_NAMES.get(lg.level, "unknown"), lg.message, lg.name))

    tables = {
        topic: _json_table(spec, _sorted(by_topic.get(topic, []), t_topic.get(topic, [])), warnings)
        for topic, spec in JSON_TOPICS.items()
    }
    fx, ft = by_topic.get(TOPIC_FIX, []), t_topic.get(TOPIC_FIX, [])
    order = np.argsort(np.asarray(ft, dtype=np.int64), kind="stable")
    fixes = _fix_table([fx[i] for i in order], [ft[i] for i in order], warnings)

    log = RunLog(
        path=str(p),
        plan=plan,
        fixes=fixes,
        telemetry=tables[TOPIC_TELEMETRY],
        estimates=tables[TOPIC_ESTIMATE],
        triggers=tables[TOPIC_TRIGGER],
        tool_status=tables[TOPIC_TOOL_STATUS],
        can_frames=tables[TOPIC_CAN],
        mission_current=tables[TOPIC_MISSION_CURRENT],
        mission_reached=tables[TOPIC_MISSION_REACHED],
        events=sorted(events, key=lambda e: e.t),
        geojson=geojson,
        metadata=metadata,
        counts={k: len(v) for k, v in by_topic.items()},
        complete=complete,
        warnings=warnings,
        damage=damage,
    )
    if require_plan and plan is None:
        if plan_problem:
            raise RunLogError(
                f"{p}: the log's plan ({TOPIC_PLAN_JSON}) {plan_problem}; pass --plan"
            )
        if damage:
            raise RunLogError(
                f"{p}: {damage}; no plan ({TOPIC_PLAN_JSON}) could be read before it "
                "(pass --plan to analyse what was read)"
            )
        raise RunLogError(f"{p}: the log carries no plan ({TOPIC_PLAN_JSON}); pass --plan")
    if require_trajectory and len(fixes) == 0 and len(log.telemetry) == 0:
        if damage:
            raise RunLogError(
                f"{p}: {damage}; no {TOPIC_FIX} or {TOPIC_TELEMETRY} message could be read "
                "before it"
            )
        raise RunLogError(f"{p}: no {TOPIC_FIX} or {TOPIC_TELEMETRY} messages: nothing to analyse")
    return log


def _sorted(datas: list[bytes], times: list[int]) -> list[bytes]:
    """Messages in log-time order (chunks are written in order; this guards merged files)."""
    if all(times[i] <= times[i + 1] for i in range(len(times) - 1)):
        return datas
    return [datas[i] for i in np.argsort(np.asarray(times, dtype=np.int64), kind="stable")]


def _scan(fh: IO[bytes], p: Path, warnings: list[str]):
    """Walk the file's records with mcap's StreamReader; chunk payloads are parsed here.

    The library parses records one Python object at a time (~10 us a message); a one-hour
    log holds ~10^5 messages, so chunk contents are split with ``struct.unpack_from`` on the
    decompressed buffer instead, after the same CRC check the library does.
    """
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    datas: dict[int, list[bytes]] = {}
    times: dict[int, list[int]] = {}
    metadata: dict[str, str] = {}
    complete = False
    damage: str | None = None
    n = 0

    def on_channel(ch: Channel) -> None:
        channels[ch.id] = ch
        datas.setdefault(ch.id, [])
        times.setdefault(ch.id, [])

    size = os.fstat(fh.fileno()).st_size
    budget = MAX_CHUNK_BYTES + MAX_LOG_RATIO * size  # bytes all chunks may inflate to
    # No record is longer than the file: a garbage length fails at once, allocating nothing.
    reader = StreamReader(
        fh, validate_crcs=True, emit_chunks=True, record_size_limit=max(1, min(size, 1 << 31))
    )
    boundary = len(MCAP_MAGIC)  # where the last whole record ended: a clean cut ends there
    try:
        for rec in reader.records:
            boundary = fh.tell()  # the reader reads exactly each record, no further
            if isinstance(rec, Chunk):
                _check_declared(rec)  # the chunk's own limit first: the more telling message
                budget -= rec.uncompressed_size
                if budget < 0:
                    raise _HostileChunk(
                        f"the chunks inflate to more than {MAX_CHUNK_BYTES + MAX_LOG_RATIO * size} "
                        f"bytes in all, {MAX_LOG_RATIO} times the file's {size} bytes plus "
                        f"{MAX_CHUNK_BYTES}"
                    )
                n += _split_chunk(rec, datas, times, on_channel, schemas)
            elif isinstance(rec, Message):
                if rec.channel_id in datas:
                    datas[rec.channel_id].append(rec.data)
                    times[rec.channel_id].append(rec.log_time)
                    n += 1
            elif isinstance(rec, Channel):
                on_channel(rec)
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Metadata) and rec.name == METADATA_NAME:
                metadata = dict(rec.metadata)
            elif isinstance(rec, Footer):
                complete = True
    except _HostileChunk as exc:
        damage = f"damaged or hostile log: {exc} (chunk ending at byte {fh.tell()})"
    except EndOfFile:
        if complete or boundary != size:  # no closing magic, or the end is inside a record
            damage = f"log is truncated or damaged at byte {fh.tell()} (EndOfFile)"
    except _TRUNCATION_ERRORS as exc:
        damage = f"log is truncated or damaged at byte {fh.tell()} ({type(exc).__name__})"
    last = max((ts[-1] for ts in times.values() if ts), default=None)
    until = f" up to t = {last / 1e9:.3f} s" if last is not None else ""
    if damage:
        warnings.append(f"{p}: {damage}; read {n} messages{until}")
    elif not complete:  # every record whole, then nothing: killed between writes, or still open
        warnings.append(
            f"{p}: log ends without a footer (the writer stopped: killed, or still writing); "
            f"read {n} messages{until}"
        )
    _check_encodings(channels, schemas, warnings)
    return channels, datas, times, metadata, complete, damage


_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")


def _split_chunk(
    chunk: Chunk,
    datas: dict[int, list[bytes]],
    times: dict[int, list[int]],
    on_channel: Callable[[Channel], None],
    schemas: dict[int, Schema],
) -> int:
    buf = _inflate(chunk)
    if chunk.uncompressed_crc != 0 and zlib.crc32(buf) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    off, end, n = 0, len(buf), 0
    head, mhead = _RECORD_HEAD, _MESSAGE_HEAD
    while off < end:
        op, length = head.unpack_from(buf, off)
        off += 9
        if off + length > end:
            raise McapError("chunk record overruns its chunk")
        if op == 0:  # reserved, never written: zeros (a bomb's favourite filling) or garbage
            raise McapError(f"invalid record opcode 0 at offset {off - 9} of a chunk")
        if op == Opcode.MESSAGE:
            cid, _seq, log_time, _pub = mhead.unpack_from(buf, off)
            lst = datas.get(cid)
            if lst is not None:
                lst.append(buf[off + 22 : off + length])
                times[cid].append(log_time)
                n += 1
        elif op == Opcode.CHANNEL:
            on_channel(Channel.read(ReadDataStream(BytesIO(buf[off : off + length]))))
        elif op == Opcode.SCHEMA:
            sc = Schema.read(ReadDataStream(BytesIO(buf[off : off + length])))
            schemas[sc.id] = sc
        off += length
    return n


def _check_declared(chunk: Chunk) -> int:
    """The chunk's declared uncompressed size, if within MAX_CHUNK_BYTES and MAX_CHUNK_RATIO."""
    declared, packed = chunk.uncompressed_size, len(chunk.data)
    limit = min(MAX_CHUNK_BYTES, max(CHUNK_RATIO_FLOOR, MAX_CHUNK_RATIO * packed))
    if declared > limit:
        raise _HostileChunk(
            f"a chunk of {packed} bytes declares {declared} bytes uncompressed, over the "
            f"decompression limit of {limit} bytes"
        )
    return declared


def _inflate(chunk: Chunk) -> bytes:
    """The chunk's records, within the decompression budget (MAX_CHUNK_BYTES, MAX_CHUNK_RATIO).

    The declared ``uncompressed_size`` is checked before anything is inflated, and no more
    than it (plus one byte, to notice a lie) is ever produced: zstandard's one-shot
    ``decompress`` would trust a frame's own content size, whatever it says.
    """
    declared = _check_declared(chunk)
    if chunk.compression == "zstd":
        reader = zstandard.ZstdDecompressor().stream_reader(chunk.data, read_across_frames=True)
        out = bytearray(declared + 1)
        view, got = memoryview(out), 0
        with reader:
            while got <= declared:
                k = reader.readinto(view[got:])
                if not k:
                    break
                got += k
        view.release()
        del out[got:]
        buf = bytes(out)
    elif chunk.compression == "lz4":
        import lz4.frame

        buf = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=declared + 1)
    elif chunk.compression == "":
        buf = chunk.data
    else:
        raise McapError(f"unsupported chunk compression {chunk.compression!r}")
    if len(buf) != declared:
        raise _HostileChunk(
            f"a chunk inflates to {'more than ' if len(buf) > declared else ''}"
            f"{min(len(buf), declared)} bytes, not the {declared} it declares"
        )
    return buf


def _check_encodings(
    channels: dict[int, Channel], schemas: dict[int, Schema], warnings: list[str]
) -> None:
    """Drop channels whose encoding is not the one this format writes for their topic."""
    for cid in list(channels):
        ch = channels[cid]
        want = "protobuf" if ch.topic in PROTOBUF_TOPICS else "json"
        if (
            ch.topic not in PROTOBUF_TOPICS
            and ch.topic not in JSON_TOPICS
            and ch.topic != TOPIC_PLAN_JSON
        ):
            continue  # a topic this format does not define: kept, never decoded
        schema = schemas.get(ch.schema_id)
        ok = ch.message_encoding == want
        if ok and want == "protobuf":
            ok = (
                schema is not None and schema.name == PROTOBUF_TOPICS[ch.topic].DESCRIPTOR.full_name
            )
        if not ok:
            warnings.append(
                f"{ch.topic}: unexpected encoding {ch.message_encoding!r} "
                f"(schema {schema.name if schema else None!r}); topic ignored"
            )
            del channels[cid]


def topics_markdown(specs: Iterable[JsonTopic] = JSON_TOPICS.values()) -> str:
    """The JSON topics' field tables, as docs/mcap-topics.md carries them verbatim (a test
    checks that), so the page cannot drift from the code."""
    blocks = []
    for spec in specs:
        lines = [
            f"### `{spec.topic}` (`{spec.schema_name}`)",
            "",
            spec.doc,
            "",
            "| field | type | unit | meaning |",
            "|---|---|---|---|",
        ]
        for f in spec.fields:
            kind = f.kind + (f" ({' / '.join(f.enum)})" if f.enum else "")
            lines.append(f"| `{f.name}` | {kind} | {f.unit} | {f.doc} |")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks) + "\n"


__all__ = [
    "LOG_FORMAT",
    "LOG_VERSION",
    "TOPIC_FIX",
    "TOPIC_TELEMETRY",
    "TOPIC_PLAN_JSON",
    "TOPIC_PLAN_GEOJSON",
    "TOPIC_EVENTS",
    "TOPIC_ESTIMATE",
    "TOPIC_TRIGGER",
    "TOPIC_TOOL_STATUS",
    "TOPIC_CAN",
    "TOPIC_MISSION_CURRENT",
    "TOPIC_MISSION_REACHED",
    "JSON_TOPICS",
    "PROTOBUF_TOPICS",
    "RunLogError",
    "RunLogExistsError",
    "RunLogWriter",
    "RunLog",
    "Table",
    "Event",
    "read_run_log",
    "encode_json",
    "plan_geojson",
    "topics_markdown",
]
