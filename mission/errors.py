"""Errors that end a command with a clear message and a known exit code."""

from __future__ import annotations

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
