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
