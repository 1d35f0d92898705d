"""Errors that end a command with a clear message and a known exit code.

A failure of ``link/`` (any :class:`link.errors.LinkError`) becomes a MissionError here, in
:func:`from_link_error`, and nowhere else: commands wrap their link calls in
:func:`link_errors`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from link.errors import LinkError, LinkInputError

EXIT_FAILURE = 1  # the work ran but its result is not acceptable (e.g. weeds left uncovered)
EXIT_USAGE = 2  # bad usage or bad input: nothing was written


class MissionError(Exception):
    """A failure the user can act on; printed without a traceback."""

    exit_code = EXIT_FAILURE


class InputError(MissionError):
    """Bad input. Names the file, line and field where it can."""

    exit_code = EXIT_USAGE

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        line: int | None = None,
        column: str | None = None,
    ) -> None:
        self.file = file
        self.line = line
        self.column = column
        self.message = message
        super().__init__(self.__str__())

    def __str__(self) -> str:
        where = []
        if self.file:
            where.append(str(self.file))
        if self.line is not None:
            where.append(f"line {self.line}")
        if self.column:
            where.append(f"column '{self.column}'")
        prefix = ", ".join(where)
        return f"{prefix}: {self.message}" if prefix else self.message


def from_link_error(exc: LinkError) -> MissionError:
    """The MissionError for a link failure: bad input (exit 2) when the link says the input
    was wrong (a user's file, a value the CAN protocol cannot carry: the LinkErrors that are
    ValueErrors), else a failure (exit 1: no answer, a refusal, a bus that is not there)."""
    if isinstance(exc, LinkInputError):
        return InputError(exc.message, file=exc.file, line=exc.line, column=exc.field)
    if isinstance(exc, ValueError):
        return InputError(str(exc))
    return MissionError(str(exc))


@contextlib.contextmanager
def link_errors() -> Iterator[None]:
    """Within this block a LinkError leaves as :func:`from_link_error`'s MissionError."""
    try:
        yield
    except LinkError as exc:
        raise from_link_error(exc) from None
