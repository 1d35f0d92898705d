"""The one root of every failure ``link/`` raises, the way python-can has ``CanError``.

``except LinkError`` catches them all: the MAVLink link and transfers
(:mod:`link.mavlink.errors`), the CAN protocol (:class:`~link.can.protocol.ProtocolError`) and
bus (:class:`~link.can.bus.BusUnavailableError`), and bad input files of the link-side tools
(:class:`LinkInputError`). Subclasses keep the builtin base that says what kind of failure
it is (ValueError: a value or file that is wrong; OSError: a device that is not there), so
``except ValueError`` / ``except OSError`` still work. ``mission/`` turns a LinkError into its
MissionError in one place (:func:`mission.errors.from_link_error`).
"""

from __future__ import annotations


class LinkError(Exception):
    """Something on a link (MAVLink or CAN) or its input failed; the root of link/'s errors."""


class LinkInputError(LinkError, ValueError):
    """A user's input file is wrong; names the file, line and field where it can (exit 2)."""

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.message = message
        self.file = file
        self.line = line
        self.field = field
        where = [str(file)] if file else []
        if line is not None:
            where.append(f"line {line}")
        if field:
            where.append(f"field '{field}'")
        super().__init__(f"{', '.join(where)}: {message}" if where else message)
