"""Damaged and hostile run logs: bounded decompression, and "damaged" told apart from "no plan"."""

from __future__ import annotations

import json
import os
import resource
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import pytest
import zstandard
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from mission.cli import main as mission
from replay.logformat import MCAP_MAGIC, RunLogError, RunLogWriter, read_run_log

ROOT = Path(__file__).resolve().parent.parent
OP_HEADER, OP_CHUNK = 0x01, 0x06


def _plan() -> dict:
    from test_mavlink_items import make_plan

    return make_plan()


def _log(path: Path, fixes: int = 20, close: bool = True) -> Path:
    clock = iter(range(10_000))
    w = RunLogWriter(path, plan=_plan(), clock=lambda: float(next(clock)), fsync=False)
    for _ in range(fixes):
        w.fix(45.8, 15.9, 100.0, horizontal_accuracy_m=0.02)
    w.flush()
    if close:
        w.close()
    else:  # as after kill -9: the flusher thread is stopped, no summary or footer written
        w._stop.set()
        w._flusher.join()
        w._file.close()
        w._closed = True
    return path


def _records(buf: bytes):
    """(offset, opcode, length) of each top-level record after the magic."""
    off = len(MCAP_MAGIC)
    while off + 9 <= len(buf):
        op, length = struct.unpack_from("<BQ", buf, off)
        yield off, op, length
        off += 9 + length


def _string(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _chunk(declared: int, packed: bytes, compression: str = "zstd", crc: int = 0) -> bytes:
    body = (
        struct.pack("<QQQI", 0, 0, declared, crc)
        + _string(compression)
        + struct.pack("<Q", len(packed))
        + packed
    )
    return struct.pack("<BQ", OP_CHUNK, len(body)) + body


def _header() -> bytes:
    body = _string("") + _string("test")
    return MCAP_MAGIC + struct.pack("<BQ", OP_HEADER, len(body)) + body


def _zeros_zstd(total: int, content_size: bool) -> bytes:
    """zstd of ``total`` zero bytes, compressed piecewise (never held in memory)."""
    if content_size:
        cctx = zstandard.ZstdCompressor(write_content_size=True)
        piece = b"\0" * (1 << 20)
        out = bytearray()
        with cctx.stream_writer(_Sink(out), size=total, closefd=False) as w:
            for _ in range(total // len(piece)):
                w.write(piece)
        return bytes(out)
    cobj = zstandard.ZstdCompressor(write_content_size=False).compressobj()
    piece = b"\0" * (1 << 20)
    return b"".join(cobj.compress(piece) for _ in range(total // len(piece))) + cobj.flush()


class _Sink:
    def __init__(self, out: bytearray) -> None:
        self.out = out

    def write(self, b) -> int:
        self.out += b
        return len(b)

    def flush(self) -> None:
        pass


@pytest.fixture(scope="module")
def gib_bomb() -> bytes:
    return _zeros_zstd(1 << 30, content_size=True)


def _analyze(path: Path, capsys) -> tuple[int, str]:
    code = mission(["analyze", str(path)])
    return code, capsys.readouterr().err


def test_bomb_declaring_1_gib_fails_fast_as_hostile(tmp_path: Path, gib_bomb: bytes, capsys):
    assert len(gib_bomb) < 64 * 1024
    bomb = tmp_path / "bomb.mcap"
    bomb.write_bytes(_header() + _chunk(1 << 30, gib_bomb))
    t0 = time.process_time()
    code, err = _analyze(bomb, capsys)
    assert time.process_time() - t0 < 5.0
    assert code == 2 and "damaged or hostile log" in err and "carries no plan" not in err, err
    assert "decompression limit" in err


def test_bomb_lying_about_its_size_is_cut_off_at_the_declared_size(tmp_path: Path, gib_bomb):
    """A chunk claiming 1000 bytes whose frame inflates to 1 GiB: no more than 1001 inflated."""
    bomb = tmp_path / "liar.mcap"
    bomb.write_bytes(_header() + _chunk(1000, gib_bomb))
    t0 = time.process_time()
    with pytest.raises(RunLogError, match="damaged or hostile log: a chunk inflates to more than"):
        read_run_log(bomb)
    assert time.process_time() - t0 < 5.0


# The child's own peak memory: VmHWM belongs to the address space exec made, whereas
# wait4's ru_maxrss keeps the forked parent's size (a pytest process that has grown large).
_PEAK = (
    "import sys\n"
    "from mission.cli import main\n"
    "code = main(['analyze', sys.argv[1]])\n"
    "hwm = [ln for ln in open('/proc/self/status') if ln.startswith('VmHWM:')]\n"
    "print(hwm[0].split()[1] if hwm else -1)\n"
    "sys.exit(code)\n"
)


def test_bomb_in_a_subprocess_stays_small(tmp_path: Path, gib_bomb: bytes):
    """The issue's case end to end: bounded time and memory, exit 2."""
    bomb = tmp_path / "bomb.mcap"
    bomb.write_bytes(_header() + _chunk(1 << 30, gib_bomb))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(
        [sys.executable, "-c", _PEAK, str(bomb)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,  # a safety net; the bound is the child's CPU time below
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert proc.returncode == 2 and "damaged or hostile" in proc.stderr, proc.stderr
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert cpu_s < 60.0, cpu_s
    peak_kib = int(proc.stdout.split()[-1])
    if peak_kib < 0:
        pytest.skip("no /proc/self/status VmHWM here")
    assert peak_kib < 400 * 1024, peak_kib  # far below the bomb's 1 GiB


def test_chunk_over_the_size_limit_is_refused_even_at_a_plausible_ratio(tmp_path: Path):
    from replay import logformat

    declared = logformat.MAX_CHUNK_BYTES + 1
    packed = os.urandom(declared // logformat.MAX_CHUNK_RATIO + 1024)  # never inflated
    f = tmp_path / "big.mcap"
    f.write_bytes(_header() + _chunk(declared, packed))
    with pytest.raises(RunLogError, match="over the decompression limit"):
        read_run_log(f)


def test_many_plausible_chunks_are_bounded_in_all(tmp_path: Path):
    """Chunks each within the per-chunk limits still may not inflate without end together."""
    from replay import logformat

    payload = logformat.CHUNK_RATIO_FLOOR - 9 - 22
    records = (
        struct.pack("<BQ", 0x05, 22 + payload)
        + struct.pack("<HIQQ", 999, 0, 0, 0)  # a channel nobody declared: skipped
        + b"\0" * payload
    )
    one = _chunk(len(records), zstandard.ZstdCompressor().compress(records))
    f = tmp_path / "many.mcap"
    f.write_bytes(_header() + one * 40)
    t0 = time.process_time()
    with pytest.raises(RunLogError, match="damaged or hostile log: the chunks inflate to more"):
        read_run_log(f)
    assert time.process_time() - t0 < 20.0


def test_a_chunk_of_zeros_is_damage_at_once(tmp_path: Path):
    zeros = b"\0" * 4096
    f = tmp_path / "zeros.mcap"
    f.write_bytes(_header() + _chunk(len(zeros), zstandard.ZstdCompressor().compress(zeros)))
    with pytest.raises(RunLogError, match="damaged"):
        read_run_log(f)


def _message(channel: int, data: bytes, *, length: int | None = None) -> bytes:
    """A Message record in a chunk; ``length`` overrides the record length it declares."""
    body = struct.pack("<HIQQ", channel, 0, 0, 0) + data
    return struct.pack("<BQ", 0x05, len(body) if length is None else length) + body


def _chunk_damage(tmp_path: Path, records: bytes, crc: int = 0) -> str | None:
    f = tmp_path / "chunk.mcap"
    packed = zstandard.ZstdCompressor().compress(records)
    f.write_bytes(_header() + _chunk(len(records), packed, crc=crc))
    return read_run_log(f, require_plan=False, require_trajectory=False).damage


def test_each_chunk_guard_alone_finds_its_damage(tmp_path: Path):
    """Each guard of the chunk parser is needed on its own (the tests above may trip several):
    well-formed records of a channel nobody declared read as no damage at all, the same
    records with a wrong CRC, a record claiming more bytes than its chunk holds, and zeros
    that split evenly into records of opcode 0 are each damage."""
    records = _message(999, b"x" * 10) * 3
    assert _chunk_damage(tmp_path, records, crc=zlib.crc32(records)) is None
    bad_crc = _chunk_damage(tmp_path, records, crc=zlib.crc32(records) ^ 1)
    assert bad_crc is not None and "(ValueError)" in bad_crc  # chunk CRC mismatch
    overrun = _chunk_damage(tmp_path, records + _message(999, b"x" * 10, length=22 + 1000))
    assert overrun is not None and "(McapError)" in overrun
    zeros = _chunk_damage(tmp_path, b"\0" * (9 * 455))  # 455 whole (opcode 0, length 0) records
    assert zeros is not None and "(McapError)" in zeros


def test_real_logs_are_within_the_budget(tmp_path: Path):
    log = read_run_log(_log(tmp_path / "run.mcap"))
    assert log.damage is None and log.plan is not None and len(log.fixes) == 20


def _first_chunk(buf: bytes) -> tuple[int, int]:
    return next((off, length) for off, op, length in _records(buf) if op == OP_CHUNK)


@pytest.mark.parametrize("damage", ["cut in the plan chunk", "flipped byte", "garbage"])
def test_damaged_log_says_damaged_not_no_plan(tmp_path: Path, damage: str, capsys):
    good = _log(tmp_path / "good.mcap").read_bytes()
    off, length = _first_chunk(good)
    if damage == "cut in the plan chunk":
        bad = good[: off + 9 + length // 2]
    elif damage == "flipped byte":
        i = off + 9 + length - 100  # inside the compressed records
        bad = good[:i] + bytes([good[i] ^ 0xFF]) + good[i + 1 :]
    else:
        bad = MCAP_MAGIC + os.urandom(4096)
    f = tmp_path / "bad.mcap"
    f.write_bytes(bad)
    code, err = _analyze(f, capsys)
    assert code == 2 and "Traceback" not in err
    assert "damaged" in err and "carries no plan" not in err, err
    assert str(f) in err


def test_bad_crc_is_damage(tmp_path: Path):
    records = json.dumps({"a": 1}).encode()
    f = tmp_path / "crc.mcap"
    packed = zstandard.ZstdCompressor().compress(records)
    f.write_bytes(_header() + _chunk(len(records), packed, crc=zlib.crc32(records) ^ 1))
    with pytest.raises(RunLogError, match="damaged"):
        read_run_log(f)


def test_valid_log_without_plan_still_says_no_plan(tmp_path: Path, capsys):
    f = tmp_path / "foreign.mcap"
    with open(f, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/other", "json", sid)
        w.add_message(cid, log_time=1, data=b"{}", publish_time=1)
        w.finish()
    code, err = _analyze(f, capsys)
    assert code == 2 and "carries no plan" in err and "damaged" not in err, err


def test_deeply_nested_plan_in_a_log_is_exit_2(tmp_path: Path, capsys):
    f = tmp_path / "deep.mcap"
    with open(f, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("weed_mission.Plan", "jsonschema", b"{}")
        cid = w.register_channel("/plan/json", "json", sid)
        w.add_message(cid, log_time=1, data=b"[" * 100_000 + b"]" * 100_000, publish_time=1)
        w.finish()
    code, err = _analyze(f, capsys)
    assert code == 2 and "Traceback" not in err and "not valid JSON" in err, err


def test_hostile_plan_contents_in_a_log_are_exit_2(tmp_path: Path, capsys):
    """A /plan/json that is a "weed-mission-plan" in name only is checked like plan.json."""
    f = tmp_path / "junk.mcap"
    with open(f, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("weed_mission.Plan", "jsonschema", b"{}")
        cid = w.register_channel("/plan/json", "json", sid)
        plan = {"format": "weed-mission-plan", "version": 1, "waypoints": "x"}
        w.add_message(cid, log_time=1, data=json.dumps(plan).encode(), publish_time=1)
        _add_fix(w)
        w.finish()
    code, err = _analyze(f, capsys)
    assert code == 2 and "Traceback" not in err and "/plan/json" in err, err


def _add_fix(w: Writer) -> None:
    from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
    from mcap_protobuf.schema import build_file_descriptor_set

    sid = w.register_schema(
        "foxglove.LocationFix",
        "protobuf",
        build_file_descriptor_set(LocationFix).SerializeToString(),
    )
    cid = w.register_channel("/vehicle/fix", "protobuf", sid)
    msg = LocationFix(latitude=45.8, longitude=15.9, altitude=100.0)
    w.add_message(cid, log_time=2, data=msg.SerializeToString(), publish_time=2)


def test_wrongly_typed_messages_are_skipped_with_a_warning(tmp_path: Path):
    f = _log(tmp_path / "run.mcap", close=False)
    log = read_run_log(f)
    assert log.plan is not None and not log.complete and len(log.fixes) == 20
    # A telemetry message with a string where a number belongs, in a foreign log.
    g = tmp_path / "typed.mcap"
    with open(g, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("weed_mission.Plan", "jsonschema", b"{}")
        cid = w.register_channel("/plan/json", "json", sid)
        w.add_message(cid, log_time=1, data=json.dumps(_plan()).encode(), publish_time=1)
        sid = w.register_schema("weed_mission.MissionCurrent", "jsonschema", b"{}")
        cid = w.register_channel("/mission/current", "json", sid)
        w.add_message(cid, log_time=2, data=b'{"t": 1.0, "seq": 3}', publish_time=2)
        w.add_message(cid, log_time=3, data=b'{"t": 2.0, "seq": "three"}', publish_time=3)
        w.finish()
    log = read_run_log(g, require_trajectory=False)
    assert list(log.mission_current["seq"]) == [3]
    assert any("wrong type" in m for m in log.warnings)


def test_killed_log_opens_with_the_stream_reader(tmp_path: Path):
    """What docs/mcap-topics.md says about logs cut by kill -9: StreamReader reads them."""
    f = _log(tmp_path / "cut.mcap", close=False)
    n = 0
    with open(f, "rb") as fh:
        try:
            for rec in StreamReader(fh).records:
                n += type(rec).__name__ == "Message"
        except Exception as exc:  # the end of the cut file
            assert "EndOfFile" in type(exc).__name__ or isinstance(exc, EOFError | ValueError)
    assert n == 22  # plan, plan GeoJSON and 20 fixes
    from mcap.reader import make_reader

    with open(f, "rb") as fh, pytest.raises(Exception):  # noqa: B017  (no footer to seek from)
        list(make_reader(fh).iter_messages())


def test_log_cut_between_records_is_no_footer_not_damage(tmp_path: Path, capsys):
    """kill -9 between two writes leaves whole records and no footer: not "damaged"."""
    f = _log(tmp_path / "killed.mcap", close=False)
    log = read_run_log(f)
    assert log.damage is None and not log.complete and len(log.fixes) == 20
    (w,) = log.warnings
    assert "ends without a footer (the writer stopped" in w and "damaged" not in w, w
    assert "read 22 messages up to t = 20.000 s" in w
    assert _analyze(f, capsys)[0] == 0
    # One byte less ends inside a record: that is a cut mid-write (or damage) and says so.
    g = tmp_path / "cut.mcap"
    g.write_bytes(f.read_bytes()[:-1])
    log = read_run_log(g, require_plan=False, require_trajectory=False)
    assert log.damage is not None and "truncated or damaged" in log.damage
    assert len(log.fixes) < 20 and "truncated or damaged" in log.warnings[0]
    # A closed log missing its closing magic is still reported.
    h = tmp_path / "nomagic.mcap"
    h.write_bytes(_log(tmp_path / "closed.mcap").read_bytes()[: -len(MCAP_MAGIC)])
    log = read_run_log(h)
    assert log.complete and log.damage is not None
