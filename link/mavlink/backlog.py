"""Bounding what garbage on a MAVLink input costs a vehicle-side receive loop.

pymavlink's ``recv_msg`` appends every datagram it reads to one parser buffer and returns at
most one message (or one BAD_DATA piece) per call. Noise yields several pieces per datagram,
so under a flood the buffer grows with every read: 8 s of UDP garbage left ``mission sim`` at
1 GB and, once the flood stopped, busy for 12 s with the backlog before it saw the next
MISSION_COUNT. And the tail of a noise datagram that looks like the start of a frame (0xFD and
a length) swallows the next real frames as its "payload".

:func:`recv_msg` is ``conn.recv_msg()`` with both bounded. It parses what is buffered before
it reads more, so on UDP the buffer never holds more than one datagram; and since a MAVLink
frame never spans UDP datagrams (every sender writes whole frames per datagram), a frame cut
off at the end of one is dropped before the next datagram is read, not completed with it. On a
byte stream (TCP, serial) frames may span reads, so there the unparsed input is only capped:
above ``max_bytes`` (a MAVLink 2 frame is at most 280 bytes) it is dropped and parsing resumes
with fresh input. A real frame lost that way is repeated by the protocols, as any loss.
"""

from __future__ import annotations

from link.mavlink import mavutil

MAX_BACKLOG_BYTES = 16 * 1024
_IDLE_EXPECTED = 8  # pymavlink's expected_length between frames (HEADER_LEN_V1 + 2)


def _drop(mav) -> int:
    pending = len(mav.buf) - mav.buf_index
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = _IDLE_EXPECTED
    return pending


def trim_backlog(conn, max_bytes: int = MAX_BACKLOG_BYTES) -> int:
    """Drop ``conn``'s unparsed input above ``max_bytes``; the bytes dropped (0 almost always).

    Also frees the parsed prefix of the buffer, which pymavlink releases only once empty.
    """
    mav = getattr(conn, "mav", None)
    buf = getattr(mav, "buf", None)
    if not isinstance(buf, bytearray):
        return 0
    index = int(mav.buf_index)
    if len(buf) - index > max_bytes:
        return _drop(mav)
    if index > max_bytes:
        del buf[:index]
        mav.buf_index = 0
    return 0


def recv_msg(conn, max_bytes: int = MAX_BACKLOG_BYTES) -> tuple[object | None, int]:
    """The next message (BAD_DATA included) of pymavlink connection ``conn``, or None, and the
    number of input bytes dropped to get it."""
    mav = conn.mav
    dropped = 0
    if len(mav.buf) - mav.buf_index > 0:
        msg = mav.parse_char(b"")  # what is buffered first
        if msg is not None:
            conn.post_message(msg)
            return msg, 0
        if isinstance(conn, mavutil.mavudp):
            dropped = _drop(mav)  # a frame cut off at the end of its datagram
    msg = conn.recv_msg()
    return msg, dropped + trim_backlog(conn, max_bytes)
