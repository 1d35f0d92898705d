"""Link-level failures. ``mission/`` turns them into MissionError with an exit code."""

from __future__ import annotations

from link.mavlink.items import describe_result


class LinkError(Exception):
    """The link could not be opened, or the vehicle stopped answering."""


class TransferError(LinkError):
    """A mission transfer failed; ``result`` is the MAV_MISSION_RESULT when the vehicle sent one."""

    def __init__(
        self, message: str, result: int | None = None, capacity: int | None = None
    ) -> None:
        self.result = result
        self.capacity = capacity
        if result is not None:
            message = f"{message}: {describe_result(result)}"
        if capacity is not None:
            message = f"{message} (the vehicle accepts at most {capacity} items)"
        super().__init__(message)


class TransferCancelled(LinkError):
    """The transfer was cancelled (Ctrl-C); the vehicle was told with OPERATION_CANCELLED."""
