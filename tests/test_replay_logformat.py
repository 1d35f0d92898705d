"""The run-log format: round trip, Foxglove schemas, crash safety, truncation, foreign files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.GeoJSON_pb2 import GeoJSON
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_protobuf.decoder import DecoderFactory

from replay import logformat as lf
from replay.logformat import RunLogError, RunLogExistsError, RunLogWriter, read_run_log

ROOT = Path(__file__).resolve().parent.parent


def tiny_plan() -> dict:
    return {
        "format": "weed-mission-plan",
        "version": 1,
        "origin": {"lat": 45.0, "lon": 7.0, "alt": 0.0},
        "robot": {},
        "field": {
            "enu": [[0, 0], [10, 0], [10, 10], [0, 0]],
            "wgs84": [[7.0, 45.0], [7.0001, 45.0], [7.0001, 45.0001], [7.0, 45.0]],
        },
        "obstacles": [],
        "start": {"x": 0, "y": 0, "yaw": 0},
        "weeds": [{"id": "w1", "lat": 45.00001, "lon": 7.00001, "x": 1.0, "y": 1.0}],
        "path": {"poses": [[0, 0, 0], [10, 0, 0]]},
        "waypoints": [{"seq": 0, "lat": 45.0, "lon": 7.0}, {"seq": 1, "lat": 45.0, "lon": 7.0001}],
    }


class FakeClock:
    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def unchunked_copy(src: Path, dst: Path) -> Path:
    """The same log rewritten as plain, unchunked MCAP records (as other writers produce)."""
    with open(src, "rb") as fin, open(dst, "wb") as fout:
        reader = make_reader(fin)
        w = Writer(fout, use_chunking=False)
        w.start(profile="", library="test")
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                if schema.id not in schemas:
                    schemas[schema.id] = w.register_schema(
                        schema.name, schema.encoding, schema.data
                    )
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id]
                )
            w.add_message(
                channels[channel.id], msg.log_time, msg.data, msg.publish_time, msg.sequence
            )
        w.finish()
    return dst


def write_full_log(path: Path, n: int = 50) -> None:
    clock = FakeClock(100.0)
    with RunLogWriter(path, plan=tiny_plan(), clock=clock) as log:
        for i in range(n):
            clock.t = 100.0 + 0.1 * i
            log.fix(45.0 + 1e-6 * i, 7.0, 1.5, horizontal_accuracy_m=0.02, vertical_accuracy_m=0.05)
            log.telemetry(
                lat=45.0,
                lon=7.0,
                alt=1.5,
                x=0.1 * i,
                y=-0.2,
                yaw=np.float64(0.5),
                heading_deg=61.35,
                ground_speed_mps=float("nan"),
                mission_seq=i // 10,
                mode="AUTO",
                armed=True,
                gps_fix_type=np.int64(6),
                satellites=17,
            )
            log.estimate(0.1 * i, -0.2, 0.5, np.diag([0.01, 0.02, 0.003]))
        log.trigger(
            weed_index=0,
            weed_id="w1",
            can_seq=7,
            attempt=2,
            lateral_mm=-12.0,
            along_mm=3.0,
            x=1.0,
            y=1.01,
            yaw=0.5,
            t=101.0,
        )
        log.tool_status(weed_index=0, weed_id="w1", can_seq=7, state="busy", result="accepted")
        log.tool_status(weed_index=0, weed_id="w1", can_seq=7, state="ready", result="extracted")
        log.can_frame("tx", 0x100, b"\x00\x01\xff", t=101.0)
        log.event("warning", "fix lost", name="gnss")
        log.mission_current(3)
        log.mission_reached(2)
        log.mission_pass(1, "resume", ["w1"], 12, ["run-1.mcap"])
        log.detection(
            weed_index=0,
            weed_id="w1",
            along_mm=712.0,
            lateral_mm=-250.0,
            confidence=0.9,
            x=1.0,
            y=2.0,
            est_x=1.01,
            est_y=2.02,
            est_sigma_m=0.03,
        )


@pytest.mark.parametrize("chunked", [True, False])
def test_round_trip(tmp_path: Path, chunked: bool) -> None:
    path = tmp_path / "run.mcap"
    write_full_log(path)
    if not chunked:
        path = unchunked_copy(path, tmp_path / "plain.mcap")
    log = read_run_log(path)
    assert log.complete and log.warnings == []
    assert log.plan == tiny_plan()
    assert len(log.fixes) == 50 and len(log.telemetry) == 50 and len(log.estimates) == 50
    np.testing.assert_allclose(log.fixes.t, 100.0 + 0.1 * np.arange(50), atol=1e-9)
    np.testing.assert_allclose(log.fixes["lat"], 45.0 + 1e-6 * np.arange(50))
    np.testing.assert_allclose(log.fixes["h_var"], 0.02**2)
    np.testing.assert_allclose(log.fixes["v_var"], 0.05**2)
    tel = log.telemetry
    np.testing.assert_allclose(tel["x"], 0.1 * np.arange(50))
    np.testing.assert_allclose(tel.t, log.fixes.t)
    assert np.isnan(tel["ground_speed_mps"]).all()  # NaN travels as null
    assert tel["satellites"].dtype == np.int64 and tel["armed"].all()
    assert list(tel["mode"][:2]) == ["AUTO", "AUTO"]
    np.testing.assert_allclose(
        log.estimates["covariance"][0].reshape(3, 3), np.diag([0.01, 0.02, 0.003])
    )
    trig = log.triggers
    assert len(trig) == 1 and trig["weed_id"][0] == "w1" and trig["attempt"][0] == 2
    assert trig.t[0] == pytest.approx(101.0) and trig["lateral_mm"][0] == -12.0
    assert list(log.tool_status["result"]) == ["accepted", "extracted"]
    assert log.can_frames["data"][0] == "0001ff" and log.can_frames["arbitration_id"][0] == 0x100
    assert log.events[0].level == "warning" and log.events[0].text == "fix lost"
    assert log.mission_current["seq"][0] == 3 and log.mission_reached["seq"][0] == 2
    assert log.passes["kind"][0] == "resume" and log.passes["weeds"][0] == ("w1",)
    assert log.passes["continues"][0] == ("run-1.mcap",) and log.passes["pass"][0] == 1
    assert log.metadata["format"] == lf.LOG_FORMAT and log.metadata["version"] == "1"
    kinds = {f["properties"]["kind"] for f in json.loads(log.geojson)["features"]}
    assert kinds == {"field", "path", "weed"}


def test_foxglove_topics_decode_with_their_protobuf_classes(tmp_path: Path) -> None:
    """Decoded by the generic mcap-protobuf decoder from the schemas in the file, as Foxglove
    does, and equal to the foxglove-schemas-protobuf classes' own parse."""
    path = tmp_path / "run.mcap"
    write_full_log(path, n=5)
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        seen = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            topics=[lf.TOPIC_FIX, lf.TOPIC_PLAN_GEOJSON, lf.TOPIC_EVENTS]
        ):
            cls = {
                "foxglove.LocationFix": LocationFix,
                "foxglove.GeoJSON": GeoJSON,
                "foxglove.Log": Log,
            }[schema.name]
            ref = cls.FromString(message.data)
            assert decoded.SerializeToString() == ref.SerializeToString()
            seen.setdefault(channel.topic, []).append(ref)
    fix = seen[lf.TOPIC_FIX][0]
    assert fix.latitude == 45.0 and fix.position_covariance_type == LocationFix.DIAGONAL_KNOWN
    assert fix.timestamp.seconds == 100 and fix.timestamp.nanos == 0
    assert seen[lf.TOPIC_EVENTS][0].level == Log.WARNING
    assert json.loads(seen[lf.TOPIC_PLAN_GEOJSON][0].geojson)["type"] == "FeatureCollection"


def _check_against_schema(schema: dict, msg: dict) -> None:
    """Enough of JSON Schema for ours: required keys, types, enums, array sizes."""
    assert set(msg) == set(schema["required"]) == set(schema["properties"])
    types = {
        "number": (int, float),
        "integer": int,
        "boolean": bool,
        "string": str,
        "array": list,
        "null": type(None),
    }
    for key, prop in schema["properties"].items():
        allowed = prop["type"] if isinstance(prop["type"], list) else [prop["type"]]
        value = msg[key]
        ok = any(
            isinstance(value, types[a])
            and not (a in ("number", "integer") and isinstance(value, bool))
            for a in allowed
        )
        assert ok, (key, value, allowed)
        if "enum" in prop:
            assert value in prop["enum"]
        if prop["type"] == "array":
            assert prop.get("minItems", 0) <= len(value) <= prop.get("maxItems", len(value))


def _fixes_as_logged(path: Path) -> list[LocationFix]:
    with open(path, "rb") as fh:
        return [
            LocationFix.FromString(m.data)
            for _, _, m in make_reader(fh).iter_messages(topics=[lf.TOPIC_FIX])
        ]


def test_fix_covariance_never_claims_an_unmeasured_vertical(tmp_path: Path) -> None:
    """Both accuracies: DIAGONAL_KNOWN. Horizontal only: APPROXIMATED with a vertical sigma
    worse than the horizontal one (never 0). None: UNKNOWN, no covariance."""
    path = tmp_path / "run.mcap"
    with RunLogWriter(path, plan=tiny_plan(), clock=FakeClock(1.0)) as log:
        log.fix(45.0, 7.0, 1.0, horizontal_accuracy_m=0.02, vertical_accuracy_m=0.03)
        log.fix(45.0, 7.0, 1.0, horizontal_accuracy_m=0.02)
        log.fix(45.0, 7.0, 1.0, horizontal_accuracy_m=0.02, vertical_accuracy_m=float("nan"))
        log.fix(45.0, 7.0, 1.0)
    known, h_only, h_nan, none = _fixes_as_logged(path)
    assert known.position_covariance_type == LocationFix.DIAGONAL_KNOWN
    assert list(known.position_covariance) == pytest.approx(
        [0.02**2, 0, 0, 0, 0.02**2, 0, 0, 0, 0.03**2]
    )
    for fix in (h_only, h_nan):
        assert fix.position_covariance_type == LocationFix.APPROXIMATED
        cov = list(fix.position_covariance)
        assert cov[0] == cov[4] == pytest.approx(0.02**2)
        assert cov[8] == pytest.approx((lf.VERTICAL_FROM_HORIZONTAL * 0.02) ** 2)
        assert cov[8] > cov[0]
    assert none.position_covariance_type == LocationFix.UNKNOWN
    assert len(none.position_covariance) == 0
    fixes = read_run_log(path).fixes
    np.testing.assert_allclose(fixes["h_var"][:3], 0.02**2)
    assert fixes["v_var"][1] > fixes["h_var"][1] and np.isnan(fixes["v_var"][3])


def test_json_channels_carry_their_json_schema(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_full_log(path, n=3)
    checked = set()
    with open(path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            if channel.message_encoding != "json":
                continue
            assert schema.encoding == "jsonschema"
            js = json.loads(schema.data)
            msg = json.loads(message.data)
            if channel.topic == lf.TOPIC_PLAN_JSON:
                assert msg["format"] == js["properties"]["format"]["const"]
            else:
                _check_against_schema(js, msg)
                assert msg["t"] == pytest.approx(message.log_time / 1e9)
            checked.add(channel.topic)
    assert checked == set(lf.JSON_TOPICS) | {lf.TOPIC_PLAN_JSON}


def test_writer_refuses_an_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(b"earlier run")
    with pytest.raises(RunLogExistsError):
        RunLogWriter(path, plan=tiny_plan(), clock=FakeClock())
    assert path.read_bytes() == b"earlier run"


@pytest.mark.parametrize(
    "call",
    [
        lambda w: w.tool_status(weed_index=0, weed_id="w", can_seq=0, state="busy", result="gone"),
        lambda w: w.estimate(0, 0, 0, [1.0, 2.0]),
        lambda w: w.event("loud", "x"),
        lambda w: w.fix(45, 7, 0, t=-1.0),
        lambda w: w.can_frame("sideways", 1, b""),
        lambda w: w.telemetry(lat=45.0, lon=7.0),  # fields missing
        lambda w: w.write(lf.JSON_TOPICS[lf.TOPIC_MISSION_REACHED]),  # no seq
        lambda w: w.trigger(
            weed_index=0,
            weed_id="w",
            can_seq=0,
            attempt=1,
            lateral_mm=0,
            along_mm=0,
            x=0,
            y=0,
            yaw=0,
            colour="red",  # a field the topic does not have
        ),
    ],
)
def test_bad_values_raise_and_write_nothing(tmp_path: Path, call) -> None:
    path = tmp_path / "run.mcap"
    with RunLogWriter(path, plan=tiny_plan(), clock=FakeClock(1.0)) as w:
        with pytest.raises(ValueError):
            call(w)
    log = read_run_log(path, require_trajectory=False)
    assert sum(log.counts.values()) == 2  # the plan and its GeoJSON only


def test_a_failed_open_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(ValueError):
        RunLogWriter(
            path, plan={"format": "weed-mission-plan", "x": float("nan")}, clock=FakeClock()
        )
    assert not path.exists()


# -------------------------------------------------------------------------- damaged files


@pytest.mark.parametrize("chunked", [True, False])
def test_truncated_logs_read_up_to_the_last_intact_record(tmp_path: Path, chunked: bool) -> None:
    """Cut anywhere: a prefix of the messages, in order, and a warning."""
    full = tmp_path / "full.mcap"
    clock = FakeClock()
    with RunLogWriter(full, plan=tiny_plan(), clock=clock) as log:
        for i in range(400):
            clock.t = 0.1 * i
            log.fix(45.0 + 1e-7 * i, 7.0, 0.0)
            if i % 20 == 19:
                log.flush()  # one chunk per 2 s of log, as the 0.5 s wall-time flush would
    if not chunked:
        full = unchunked_copy(full, tmp_path / "plain.mcap")
    data = full.read_bytes()
    ref = read_run_log(full)
    counts = []
    for cut in np.linspace(8, len(data) - 1, 40).astype(int):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        log = read_run_log(part, require_plan=False, require_trajectory=False)
        assert log.warnings  # even a cut in the closing magic is reported
        assert log.plan in (None, tiny_plan())
        n = len(log.fixes)
        np.testing.assert_array_equal(log.fixes["lat"], ref.fixes["lat"][:n])
        counts.append(n)
    assert counts == sorted(counts) and counts[-1] >= 380  # the summary is lost, data is not
    assert counts[0] == 0 and len(set(counts)) > 10


def test_corrupted_chunk_ends_the_read_with_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    clock = FakeClock()
    with RunLogWriter(path, plan=tiny_plan(), clock=clock) as log:
        for i in range(100):
            clock.t = 0.1 * i
            log.fix(45.0, 7.0, float(i))
            if i % 10 == 9:
                log.flush()
    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    assert len(chunks) >= 5
    victim = chunks[3]  # fixes 20..29 (chunk 0 holds the plan)
    data = bytearray(path.read_bytes())
    mid = victim.chunk_start_offset + victim.chunk_length - 40
    data[mid : mid + 8] = bytes(a ^ 0xFF for a in data[mid : mid + 8])
    path.write_bytes(bytes(data))
    log = read_run_log(path)
    assert log.warnings and "damaged" in log.warnings[0]
    np.testing.assert_array_equal(log.fixes["alt"], np.arange(20.0))


@pytest.mark.parametrize("content", [b"", b"not an mcap file at all\n", b"\x89MCAP0\r"])
def test_foreign_files_are_refused(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    with pytest.raises(RunLogError, match="not an MCAP"):
        read_run_log(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(RunLogError, match="cannot open"):
        read_run_log(tmp_path / "none.mcap")


def test_mcap_without_the_needed_topics_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/something/else", "json", sid)
        w.add_message(cid, log_time=1, publish_time=1, data=b"{}")
        w.finish()
    with pytest.raises(RunLogError, match="no plan"):
        read_run_log(path)
    with pytest.raises(RunLogError, match="nothing to analyse"):
        read_run_log(path, require_plan=False)


def test_plan_only_log_lacks_a_trajectory(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    RunLogWriter(path, plan=tiny_plan(), clock=FakeClock()).close()
    with pytest.raises(RunLogError, match="nothing to analyse"):
        read_run_log(path)


CHILD = textwrap.dedent("""
    import sys, time
    from replay.logformat import RunLogWriter
    plan = {plan!r}
    t0 = time.monotonic()
    with RunLogWriter(sys.argv[1], plan=plan, clock=lambda: time.monotonic() - t0) as log:
        for i in range(100000):
            log.fix(45.0, 7.0, float(i))
            print(i, flush=True)
            time.sleep(0.01)
""")


def test_kill_9_of_the_writer_leaves_a_readable_log(tmp_path: Path) -> None:
    """SIGKILL mid-run: everything written more than a flush interval (0.5 s) + slack before
    the kill is in the file, which reads with a truncation warning."""
    path = tmp_path / "run.mcap"
    script = tmp_path / "child.py"
    script.write_text(CHILD.format(plan=tiny_plan()))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, str(script), str(path)], stdout=subprocess.PIPE, text=True, env=env
    )
    stamps: list[tuple[int, float]] = []
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            stamps.append((int(line), time.monotonic()))
            if stamps[-1][1] - stamps[0][1] >= 3.0:
                break
        proc.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        proc.stdout.close()
    assert len(stamps) > 20, "child did not start writing"
    assert proc.returncode == -signal.SIGKILL
    log = read_run_log(path)
    assert not log.complete and log.warnings
    # 0.5 s flush interval + 1 s slack for a loaded machine; without the timed flush the whole
    # run (~20 kB, far below one 256 kB chunk) would still be in memory
    must_have = [i for i, t in stamps if t_kill - t > 1.5]
    assert must_have and len(log.fixes) >= must_have[-1] + 1
    np.testing.assert_array_equal(log.fixes["alt"], np.arange(len(log.fixes), dtype=float))


def test_docs_carry_the_generated_topic_tables() -> None:
    doc = (ROOT / "docs" / "mcap-topics.md").read_text(encoding="utf-8")
    assert lf.topics_markdown() in doc
    for topic in [*lf.JSON_TOPICS, *lf.PROTOBUF_TOPICS, lf.TOPIC_PLAN_JSON]:
        assert f"`{topic}`" in doc


def test_a_topic_with_the_wrong_encoding_is_ignored_with_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "odd.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("weed_mission.Plan", "jsonschema", b"{}")
        cid = w.register_channel(lf.TOPIC_PLAN_JSON, "json", sid)
        w.add_message(cid, log_time=1, publish_time=1, data=json.dumps(tiny_plan()).encode())
        sid = w.register_schema("fix", "jsonschema", b"{}")
        cid = w.register_channel(lf.TOPIC_FIX, "json", sid)  # should be foxglove.LocationFix
        w.add_message(cid, log_time=2, publish_time=2, data=b'{"lat": 45}')
        w.finish()
    log = read_run_log(path, require_trajectory=False)
    assert log.plan == tiny_plan() and len(log.fixes) == 0
    assert any(lf.TOPIC_FIX in m and "encoding" in m for m in log.warnings)
    with pytest.raises(RunLogError, match="nothing to analyse"):
        read_run_log(path)
