"""Bounding what garbage on a MAVLink input can cost a vehicle-side receive loop.

pymavlink's parser appends every received datagram to one buffer and returns at most one
message (or one BAD_DATA) per ``recv_msg``. A flood of bytes that are not MAVLink yields
several BAD_DATA pieces per datagram, so the buffer grows with every read: 8 s of UDP garbage
left ``mission sim`` at 1 GB and, once the flood stopped, busy for 12 s parsing the backlog
before it saw the next MISSION_COUNT. :func:`trim_backlog` caps the unparsed bytes a
connection keeps: beyond ``max_bytes`` (far more than a burst of real frames, a MAVLink 2
frame being at most 280 bytes) the backlog is dropped, counted, and parsing starts afresh
with the next datagram. A real frame caught in a dropped backlog is a lost frame, which the
protocols repeat.
"""

from __future__ import annotations

MAX_BACKLOG_BYTES = 16 * 1024


def trim_backlog(conn, max_bytes: int = MAX_BACKLOG_BYTES) -> int:
    """Drop the unparsed input of pymavlink connection ``conn`` above ``max_bytes``.

    Returns the bytes dropped (0 almost always). Also frees the parsed prefix of the buffer,
    which pymavlink only releases once the buffer is empty.
    """
    mav = getattr(conn, "mav", None)
    buf = getattr(mav, "buf", None)
    if not isinstance(buf, bytearray):
        return 0
    index = int(getattr(mav, "buf_index", 0))
    pending = len(buf) - index
    if pending > max_bytes:
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = 8  # HEADER_LEN_V1 + 2: look for a new frame start
        mav.total_receive_errors = getattr(mav, "total_receive_errors", 0) + 1
        return pending
    if index > max_bytes:  # compact: the parsed part is dead weight
        del buf[:index]
        mav.buf_index = 0
    return 0
