"""MAVLink 2 signing keys: 64 hex digits, or a passphrase hashed with SHA-256 (as QGC does).

The key is wrapped in :class:`SigningKey` whose repr never shows it, so a stray log line or
traceback cannot leak it.
"""

from __future__ import annotations

import hashlib
import string

RADIO_STATUS_ID = 109  # injected by SiK radios, which cannot sign


class SigningKey:
    """A 32-byte MAVLink 2 secret key that does not print itself."""

    __slots__ = ("_secret",)

    def __init__(self, secret: bytes) -> None:
        if len(secret) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        self._secret = bytes(secret)

    @classmethod
    def parse(cls, text: str) -> SigningKey:
        """64 hex digits are the key itself; anything else is a passphrase (SHA-256 of UTF-8)."""
        text = text.strip()
        if not text:
            raise ValueError("the signing key is empty")
        if len(text) == 64 and all(c in string.hexdigits for c in text):
            return cls(bytes.fromhex(text))
        return cls(hashlib.sha256(text.encode("utf-8")).digest())

    @property
    def secret(self) -> bytes:
        return self._secret

    def __repr__(self) -> str:
        return "SigningKey(<hidden>)"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SigningKey) and other._secret == self._secret

    def __hash__(self) -> int:
        return hash(self._secret)


def allow_unsigned(mav, msg_id: int) -> bool:
    """pymavlink callback: of unsigned messages, accept only RADIO_STATUS from the radio."""
    return msg_id == RADIO_STATUS_ID


MAX_STREAMS = 16  # MAVLINK_MAX_SIGNING_STREAMS in the C library
_NEW_STREAM_SLACK = 6000 * 1000  # a new stream may be up to 60 s (10 us units) behind us


def check_signature(mav, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """Signature first, then timestamp, as the C library's mavlink_signature_check does.

    pymavlink's own check stores the stream's timestamp before it compares the signature, so
    one frame signed with a wrong key and a later timestamp made every later frame of the real
    sender on that (link_id, sysid, compid) "old" and rejected; and any number of forged
    streams grew its table. Here only a frame with a valid signature touches the table, and
    the table holds at most :data:`MAX_STREAMS` streams (a new one beyond that is refused).
    """
    signing = mav.signing
    h = hashlib.new("sha256")
    h.update(signing.secret_key)
    h.update(msgbuf[:-6])
    if h.digest()[:6] != bytes(msgbuf[-6:]):
        return False
    tlow, thigh = mav.mav_sign_unpacker.unpack(msgbuf[-12:-6])
    timestamp = tlow + (thigh << 32)
    key = (msgbuf[-13], src_system, src_component)
    streams = signing.stream_timestamps
    last = streams.get(key)
    if last is not None:
        if timestamp <= last:
            return False  # a replay, or an old frame
    else:
        if len(streams) >= MAX_STREAMS:
            return False
        if timestamp + _NEW_STREAM_SLACK < signing.timestamp:
            return False
    streams[key] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


def setup_signing(conn, key: bytes, *, allow_unsigned_callback=None) -> None:
    """``conn.setup_signing`` (sign everything sent) with :func:`check_signature` installed.

    ``conn`` is a pymavlink connection; its MAVLink object calls ``self.check_signature``, so
    an instance attribute replaces pymavlink's method for that connection only.
    """
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=allow_unsigned_callback)
    install_signature_check(conn.mav)


def install_signature_check(mav) -> None:
    """Make the pymavlink MAVLink object ``mav`` check signatures with :func:`check_signature`."""
    mav.check_signature = lambda buf, sysid, compid: check_signature(mav, buf, sysid, compid)
