"""RunLogWriter: one run's log, written incrementally and crash-safe (docs/mcap-topics.md).

Every JSON topic is written from its spec in :mod:`replay.logformat.topics`: a method takes
the topic's fields by name and the spec casts and checks them (a missing, unknown or
ill-typed field raises ValueError and writes nothing), so no field is listed here.
"""

from __future__ import annotations

import json
import math
import os
import threading
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import numpy as np
from foxglove_schemas_protobuf.GeoJSON_pb2 import GeoJSON
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.writer import CompressionType, IndexType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from replay.geojson import plan_geojson
from replay.logformat.topics import (
    CAN_FRAME,
    DETECTION,
    ESTIMATE,
    JSON_TOPICS,
    LEVELS,
    LOG_FORMAT,
    LOG_VERSION,
    METADATA_NAME,
    MISSION_CURRENT,
    MISSION_PASS,
    MISSION_REACHED,
    PLAN_SCHEMA,
    PLAN_SCHEMA_NAME,
    PROTOBUF_TOPICS,
    TELEMETRY,
    TOOL_STATUS,
    TOPIC_EVENTS,
    TOPIC_FIX,
    TOPIC_PLAN_GEOJSON,
    TOPIC_PLAN_JSON,
    TRIGGER,
    JsonTopic,
)

#: A fix with a horizontal accuracy but no vertical one gets this many times the horizontal
#: sigma as its vertical sigma, and the covariance type APPROXIMATED (GNSS heights are
#: typically 1.5-2x worse than positions; 0 would claim a perfect vertical fix).
VERTICAL_FROM_HORIZONTAL = 2.0


class RunLogExistsError(FileExistsError):
    """The writer never overwrites a log: the target file already exists."""


def _timestamp(msg: Any, log_time_ns: int) -> None:
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(log_time_ns, 1_000_000_000)


class RunLogWriter:
    """Writes one run's log incrementally; thread-safe; use as a context manager.

    ``plan`` is the plan dict the run follows (as loaded from plan.json): it is logged whole
    on /plan/json and drawn on /plan/geojson when the writer opens. ``clock`` is the run's
    clock in seconds; every method stamps its message with ``clock()`` unless given ``t``.
    Data reaches the disk at least every ``flush_interval_s`` of wall time (fsync'ed when
    ``fsync``), so a crash loses no more than that. ``continues``: the logs of the earlier
    runs a resumed run continues (metadata ``continues``, a JSON list). Raises
    :class:`RunLogExistsError` if ``path`` exists.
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
        continues: Sequence[str] = (),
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
            self._open(plan, generator, flush_interval_s, continues)
        except BaseException:
            self._file.close()
            self.path.unlink(missing_ok=True)  # we created it a moment ago: nothing was logged
            raise

    def _open(
        self,
        plan: dict[str, Any],
        generator: str,
        flush_interval_s: float,
        continues: Sequence[str] = (),
    ) -> None:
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
                # the logs of the earlier runs this one continues (mission run --resume)
                **({"continues": json.dumps(list(continues))} if continues else {}),
            },
        )
        self._channels: dict[str, int] = {}
        for spec in JSON_TOPICS.values():
            self._channels[spec.topic] = self._json_channel(
                spec.topic, spec.schema_name, spec.json_schema()
            )
        self._channels[TOPIC_PLAN_JSON] = self._json_channel(
            TOPIC_PLAN_JSON, PLAN_SCHEMA_NAME, PLAN_SCHEMA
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

    def write(self, spec: JsonTopic, t: float | None = None, **fields: Any) -> None:
        """One message of the JSON topic ``spec``: exactly its fields but ``t`` (the log time,
        ``clock()`` when None, which the message repeats as ``t`` in seconds)."""
        ns = self._ns(t)
        self._add(spec.topic, ns, spec.encode({**fields, "t": ns / 1e9}))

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

    # -- the Foxglove topics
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

    # -- the JSON topics: fields by name, as topics.py declares them
    def telemetry(self, *, t: float | None = None, **fields: Any) -> None:
        """Autopilot state (/vehicle/telemetry, fields of topics.TELEMETRY); x, y: ENU in the
        plan's origin."""
        self.write(TELEMETRY, t, **fields)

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
        self.write(ESTIMATE, t, x=x, y=y, yaw=yaw, covariance=covariance)

    def trigger(self, *, t: float | None = None, **fields: Any) -> None:
        """A ToolTrigger frame sent (/tool/trigger, fields of topics.TRIGGER); (x, y, yaw) the
        estimated tool-centre pose."""
        self.write(TRIGGER, t, **fields)

    def tool_status(self, *, fault: str = "none", t: float | None = None, **fields: Any) -> None:
        """A ToolStatus answer, or result="no_ack" when the companion gave up (/tool/status,
        fields of topics.TOOL_STATUS).

        ``state``, ``result``, ``fault`` take the lower-case names of link.can.protocol's
        ToolState / TriggerResult / FaultCode (e.g. ``ToolState.READY.name.lower()``).
        """
        self.write(TOOL_STATUS, t, fault=fault, **fields)

    def detection(self, *, t: float | None = None, **fields: Any) -> None:
        """A camera detection as the companion placed and associated it (/camera/detection,
        fields of topics.DETECTION)."""
        self.write(DETECTION, t, **fields)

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
        self.write(
            CAN_FRAME,
            t,
            direction=direction,
            arbitration_id=arbitration_id,
            extended=extended,
            data=bytes(data).hex(),
        )

    def mission_current(self, seq: int, *, t: float | None = None) -> None:
        """The autopilot's current mission item changed (/mission/current)."""
        self.write(MISSION_CURRENT, t, seq=seq)

    def mission_pass(
        self,
        number: int,
        kind: str,
        weeds: Sequence[str],
        waypoints: int,
        continues: Sequence[str] = (),
        *,
        t: float | None = None,
    ) -> None:
        """A pass over the field starts (/mission/pass; ``number`` is its field ``pass``)."""
        fields = {"pass": number, "kind": kind, "weeds": list(weeds), "waypoints": waypoints}
        self.write(MISSION_PASS, t, continues=list(continues), **fields)

    def mission_reached(self, seq: int, *, t: float | None = None) -> None:
        """The autopilot reached a mission item (/mission/reached)."""
        self.write(MISSION_REACHED, t, seq=seq)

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
