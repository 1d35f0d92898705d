"""Walking a run log's records within a decompression budget, also a log cut short.

The top-level records are read by the mcap library's :class:`~mcap.stream_reader.StreamReader`
(``emit_chunks=True``, CRCs checked, no record longer than the file). A chunk's records are
split here, by a small parser, for two reasons the library cannot serve:

* **Hostile input.** The library inflates a chunk with ``zstandard.decompress``, which trusts
  the frame's own content size whatever it says (a 32 KB chunk may claim 1 GiB), and walks the
  result without checking that a record fits in its chunk. :func:`inflate` checks the declared
  size against :data:`MAX_CHUNK_BYTES` / :data:`MAX_CHUNK_RATIO` first and never inflates past
  it; :func:`scan` bounds all chunks of a file together (:data:`MAX_LOG_RATIO`);
  :func:`split_chunk` refuses a record that overruns its chunk and the reserved opcode 0 (a
  bomb's zeros would otherwise be walked nine bytes at a time).
* **Speed.** The library builds one Python object per message through a stream (about 4 us
  a message against 1.5 us here); a one-hour log holds ~10^5 messages, so a Message record is
  split with ``struct.unpack_from`` on the inflated buffer at its fixed layout (MCAP spec:
  opcode u8, length u64; channel_id u16, sequence u32, log_time u64, publish_time u64, data).
  Schema and Channel records, rare, are parsed by the library's ``records`` classes.

Only zstd (what the writer writes) and uncompressed chunks are read; any other compression is
damage from here on, like a bad CRC.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from replay.logformat.topics import MCAP_MAGIC, METADATA_NAME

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


class HostileChunk(McapError):
    """A chunk over the decompression budget: damaged, or built to exhaust memory."""


@dataclass
class Scan:
    """What one walk through a file found, per channel id, in file order."""

    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    datas: dict[int, list[bytes]] = field(default_factory=dict)
    times: dict[int, list[int]] = field(default_factory=dict)  # log times, ns
    metadata: dict[str, str] = field(default_factory=dict)  # this format's metadata record
    complete: bool = False  # the footer was reached
    damage: str | None = None  # where and why the walk stopped early
    messages: int = 0

    def add_channel(self, ch: Channel) -> None:
        self.channels[ch.id] = ch
        self.datas.setdefault(ch.id, [])
        self.times.setdefault(ch.id, [])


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


def scan(fh: IO[bytes], p: Path, warnings: list[str]) -> Scan:
    """Walk the file from its start up to the footer or the first damage (warned, not raised).

    A file that ends exactly after a whole record (killed between two writes) is not damage:
    it only lacks its footer. The budget and the record size limit come from the file's size
    now, so a log still being written reads as what is on disk.
    """
    s = Scan()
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
                check_declared(rec)  # the chunk's own limit first: the more telling message
                budget -= rec.uncompressed_size
                if budget < 0:
                    raise HostileChunk(
                        f"the chunks inflate to more than {MAX_CHUNK_BYTES + MAX_LOG_RATIO * size} "
                        f"bytes in all, {MAX_LOG_RATIO} times the file's {size} bytes plus "
                        f"{MAX_CHUNK_BYTES}"
                    )
                s.messages += split_chunk(rec, s.datas, s.times, s.add_channel, s.schemas)
            elif isinstance(rec, Message):
                if rec.channel_id in s.datas:
                    s.datas[rec.channel_id].append(rec.data)
                    s.times[rec.channel_id].append(rec.log_time)
                    s.messages += 1
            elif isinstance(rec, Channel):
                s.add_channel(rec)
            elif isinstance(rec, Schema):
                s.schemas[rec.id] = rec
            elif isinstance(rec, Metadata) and rec.name == METADATA_NAME:
                s.metadata = dict(rec.metadata)
            elif isinstance(rec, Footer):
                s.complete = True
    except HostileChunk as exc:
        s.damage = f"damaged or hostile log: {exc} (chunk ending at byte {fh.tell()})"
    except EndOfFile:
        if s.complete or boundary != size:  # no closing magic, or the end is inside a record
            s.damage = f"log is truncated or damaged at byte {fh.tell()} (EndOfFile)"
    except _TRUNCATION_ERRORS as exc:
        s.damage = f"log is truncated or damaged at byte {fh.tell()} ({type(exc).__name__})"
    last = max((ts[-1] for ts in s.times.values() if ts), default=None)
    until = f" up to t = {last / 1e9:.3f} s" if last is not None else ""
    if s.damage:
        warnings.append(f"{p}: {s.damage}; read {s.messages} messages{until}")
    elif not s.complete:  # every record whole, then nothing: killed between writes, or open
        warnings.append(
            f"{p}: log ends without a footer (the writer stopped: killed, or still writing); "
            f"read {s.messages} messages{until}"
        )
    return s


_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MESSAGE_DATA = _MESSAGE_HEAD.size  # where a Message record's data begins (22 bytes)


def split_chunk(
    chunk: Chunk,
    datas: dict[int, list[bytes]],
    times: dict[int, list[int]],
    on_channel: Callable[[Channel], None],
    schemas: dict[int, Schema],
) -> int:
    """Append the chunk's messages of known channels to ``datas``/``times``; their count.

    Channels and schemas found in the chunk are declared through ``on_channel``/``schemas``
    as they come, so a message may follow its channel in the same chunk.
    """
    buf = inflate(chunk)
    if chunk.uncompressed_crc != 0 and zlib.crc32(buf) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    off, end, n = 0, len(buf), 0
    head, mhead = _RECORD_HEAD, _MESSAGE_HEAD
    while off < end:
        op, length = head.unpack_from(buf, off)
        off += head.size
        if off + length > end:
            raise McapError("chunk record overruns its chunk")
        if op == 0:  # reserved, never written: zeros (a bomb's favourite filling) or garbage
            raise McapError(f"invalid record opcode 0 at offset {off - head.size} of a chunk")
        if op == Opcode.MESSAGE:
            cid, _seq, log_time, _pub = mhead.unpack_from(buf, off)
            lst = datas.get(cid)
            if lst is not None:
                lst.append(buf[off + _MESSAGE_DATA : off + length])
                times[cid].append(log_time)
                n += 1
        elif op == Opcode.CHANNEL:
            on_channel(Channel.read(ReadDataStream(BytesIO(buf[off : off + length]))))
        elif op == Opcode.SCHEMA:
            sc = Schema.read(ReadDataStream(BytesIO(buf[off : off + length])))
            schemas[sc.id] = sc
        off += length
    return n


def check_declared(chunk: Chunk) -> int:
    """The chunk's declared uncompressed size, if within MAX_CHUNK_BYTES and MAX_CHUNK_RATIO."""
    declared, packed = chunk.uncompressed_size, len(chunk.data)
    limit = min(MAX_CHUNK_BYTES, max(CHUNK_RATIO_FLOOR, MAX_CHUNK_RATIO * packed))
    if declared > limit:
        raise HostileChunk(
            f"a chunk of {packed} bytes declares {declared} bytes uncompressed, over the "
            f"decompression limit of {limit} bytes"
        )
    return declared


def inflate(chunk: Chunk) -> bytes:
    """The chunk's records, within the decompression budget (MAX_CHUNK_BYTES, MAX_CHUNK_RATIO).

    The declared ``uncompressed_size`` is checked before anything is inflated, and no more
    than it (plus one byte, to notice a lie) is ever produced: zstandard's one-shot
    ``decompress`` would trust a frame's own content size, whatever it says.
    """
    declared = check_declared(chunk)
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
    elif chunk.compression == "":
        buf = chunk.data
    else:
        raise McapError(f"unsupported chunk compression {chunk.compression!r}")
    if len(buf) != declared:
        raise HostileChunk(
            f"a chunk inflates to {'more than ' if len(buf) > declared else ''}"
            f"{min(len(buf), declared)} bytes, not the {declared} it declares"
        )
    return buf
