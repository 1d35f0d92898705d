"""read_run_log: a run log decoded into numpy columns, also one cut short by a crash.

The records come from :func:`replay.logformat.chunks.scan` (bounded, damage-tolerant); each
JSON topic is decoded by its spec in :mod:`replay.logformat.topics`, the Foxglove topics by
their protobuf classes. Bad messages are skipped with a warning; what makes the log unusable
raises :class:`RunLogError` (``mission analyze`` exits 2).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.GeoJSON_pb2 import GeoJSON
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.message import DecodeError
from mcap.records import Channel, Schema

from replay.jsonsafe import loads
from replay.logformat.chunks import scan
from replay.logformat.topics import (
    ENCODINGS,
    JSON_TOPICS,
    LEVEL_NAMES,
    LOG_FORMAT,
    LOG_VERSION,
    MCAP_MAGIC,
    PLAN_FORMAT,
    PROTOBUF_TOPICS,
    TOPIC_CAN,
    TOPIC_DETECTION,
    TOPIC_ESTIMATE,
    TOPIC_EVENTS,
    TOPIC_FIX,
    TOPIC_MISSION_CURRENT,
    TOPIC_MISSION_PASS,
    TOPIC_MISSION_REACHED,
    TOPIC_PLAN_GEOJSON,
    TOPIC_PLAN_JSON,
    TOPIC_TELEMETRY,
    TOPIC_TOOL_STATUS,
    TOPIC_TRIGGER,
    JsonTopic,
    Table,
)


class RunLogError(Exception):
    """A file that is not a readable run log: not MCAP, another version, or missing topics."""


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
    passes: Table  # /mission/pass: where each pass over the field starts (may be empty)
    detections: Table  # /camera/detection (empty without a camera)
    events: list[Event]
    geojson: str | None
    metadata: dict[str, str]
    counts: dict[str, int]  # messages per topic
    complete: bool  # the footer was reached: the writer closed the log
    warnings: list[str] = field(default_factory=list)
    damage: str | None = None  # where and why reading stopped early (truncated or damaged)


FIX_COLUMNS = ("t", "lat", "lon", "alt", "h_var", "v_var")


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
        s = scan(fh, p, warnings)
    _check_encodings(s.channels, s.schemas, warnings)
    by_topic: dict[str, list[bytes]] = {}
    t_topic: dict[str, list[int]] = {}
    for cid, ch in s.channels.items():
        by_topic.setdefault(ch.topic, []).extend(s.datas.get(cid, []))
        t_topic.setdefault(ch.topic, []).extend(s.times.get(cid, []))

    metadata, damage = s.metadata, s.damage
    if metadata.get("format") == LOG_FORMAT and metadata.get("version") != str(LOG_VERSION):
        raise RunLogError(
            f"{p}: run-log version {metadata.get('version')} is not supported "
            f"(this tool reads version {LOG_VERSION})"
        )
    plan, plan_problem = _plan(by_topic.get(TOPIC_PLAN_JSON, []), warnings)
    geojson = None
    if by_topic.get(TOPIC_PLAN_GEOJSON):
        try:
            geojson = GeoJSON.FromString(by_topic[TOPIC_PLAN_GEOJSON][0]).geojson
        except DecodeError:
            warnings.append(f"{TOPIC_PLAN_GEOJSON}: not a foxglove.GeoJSON message; ignored")
    events = _events(by_topic.get(TOPIC_EVENTS, []), t_topic.get(TOPIC_EVENTS, []), warnings)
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
        passes=tables[TOPIC_MISSION_PASS],
        detections=tables[TOPIC_DETECTION],
        events=sorted(events, key=lambda e: e.t),
        geojson=geojson,
        metadata=metadata,
        counts={k: len(v) for k, v in by_topic.items()},
        complete=s.complete,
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


def _plan(datas: list[bytes], warnings: list[str]) -> tuple[dict[str, Any] | None, str | None]:
    """The logged plan, or None and why a /plan/json message that is there cannot be used."""
    if not datas:
        return None, None
    plan, problem = None, None
    try:
        plan = loads(datas[0])
    except (ValueError, RecursionError):  # RecursionError: nested too deeply
        problem = "is not valid JSON"
    if plan is not None and (not isinstance(plan, dict) or plan.get("format") != PLAN_FORMAT):
        problem = "is not a weed-mission plan"
        plan = None
    if problem:
        warnings.append(f"{TOPIC_PLAN_JSON}: {problem}; ignored")
    return plan, problem


def _events(datas: list[bytes], times: list[int], warnings: list[str]) -> list[Event]:
    events = []
    lg = Log()
    for d, ns in zip(datas, times, strict=True):
        try:
            lg.ParseFromString(d)
        except DecodeError:
            warnings.append(f"{TOPIC_EVENTS}: a message is not a foxglove.Log; skipped")
            continue
        events.append(Event(ns / 1e9, LEVEL_NAMES.get(lg.level, "unknown"), lg.message, lg.name))
    return events


def _sorted(datas: list[bytes], times: list[int]) -> list[bytes]:
    """Messages in log-time order (chunks are written in order; this guards merged files)."""
    if all(times[i] <= times[i + 1] for i in range(len(times) - 1)):
        return datas
    return [datas[i] for i in np.argsort(np.asarray(times, dtype=np.int64), kind="stable")]


def _json_table(spec: JsonTopic, datas: list[bytes], warnings: list[str]) -> Table:
    if not datas:
        return spec.empty()
    try:  # one parse for all messages: much faster than one json.loads each
        rows = loads(b"[" + b",".join(datas) + b"]")
    except (ValueError, RecursionError):
        rows = []
        for i, d in enumerate(datas):
            try:
                rows.append(loads(d))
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
        return spec.empty()
    try:
        return spec.table(good)
    except (TypeError, ValueError, OverflowError):
        pass  # some message has a field of the wrong type: sort them out one by one
    typed = [r for r in good if spec.accepts(r)]
    warnings.append(
        f"{spec.topic}: {len(good) - len(typed)} message(s) have fields of the wrong type; skipped"
    )
    return spec.table(typed) if typed else spec.empty()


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
    out = np.full((n, len(FIX_COLUMNS)), np.nan)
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
    return Table(TOPIC_FIX, {c: out[:, j].copy() for j, c in enumerate(FIX_COLUMNS)})


def _check_encodings(
    channels: dict[int, Channel], schemas: dict[int, Schema], warnings: list[str]
) -> None:
    """Drop channels whose encoding is not the one this format writes for their topic."""
    for cid in list(channels):
        ch = channels[cid]
        want = ENCODINGS.get(ch.topic)
        if want is None:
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
