"""The run log: one MCAP file per run, its format defined once in this package.

Laid out like the mcap library's own ``records`` / ``writer`` / ``reader``:

* :mod:`~replay.logformat.topics`: the format's constants and one spec per topic (fields,
  kinds, units, docs), from which everything below is built;
* :mod:`~replay.logformat.writer`: :class:`RunLogWriter`;
* :mod:`~replay.logformat.reader`: :func:`read_run_log` -> :class:`RunLog` of :class:`Table` s;
* :mod:`~replay.logformat.chunks`: walking the file's records and chunks within a
  decompression budget, also a file cut short;
* :mod:`~replay.logformat.docs`: the topic tables of ``docs/mcap-topics.md``.

The plan's ``/plan/geojson`` drawing is :func:`replay.geojson.plan_geojson`.

Usage (``mission run``)::

    with RunLogWriter("run.mcap", plan=plan, clock=sim.now) as log:
        log.event("info", "mission started")
        log.fix(lat, lon, alt, horizontal_accuracy_m=0.02)
        log.telemetry(**fields)  # exactly the fields of topics.TELEMETRY, by name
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

from replay.logformat.chunks import (
    CHUNK_RATIO_FLOOR,
    MAX_CHUNK_BYTES,
    MAX_CHUNK_RATIO,
    MAX_LOG_RATIO,
)
from replay.logformat.docs import topics_markdown
from replay.logformat.reader import Event, RunLog, RunLogError, read_run_log
from replay.logformat.topics import (
    JSON_TOPICS,
    LOG_FORMAT,
    LOG_VERSION,
    MCAP_MAGIC,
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
from replay.logformat.writer import VERTICAL_FROM_HORIZONTAL, RunLogExistsError, RunLogWriter


def _empty(spec: JsonTopic) -> Table:
    """The empty table of ``spec`` (kept for tests/test_replay_weeds.py; ``spec.empty()``)."""
    return spec.empty()


__all__ = [
    "LOG_FORMAT",
    "LOG_VERSION",
    "MCAP_MAGIC",
    "MAX_CHUNK_BYTES",
    "MAX_CHUNK_RATIO",
    "CHUNK_RATIO_FLOOR",
    "MAX_LOG_RATIO",
    "VERTICAL_FROM_HORIZONTAL",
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
    "TOPIC_MISSION_PASS",
    "TOPIC_MISSION_REACHED",
    "TOPIC_DETECTION",
    "JSON_TOPICS",
    "PROTOBUF_TOPICS",
    "JsonTopic",
    "RunLogError",
    "RunLogExistsError",
    "RunLogWriter",
    "RunLog",
    "Table",
    "Event",
    "read_run_log",
    "topics_markdown",
]
