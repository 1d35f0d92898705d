"""MAVLink failures: the link could not be opened or the vehicle stopped answering
(:class:`LinkError`, the root of every link/ error, :mod:`link.errors`), or a mission
transfer failed (:class:`TransferError`). ``mission/`` turns them into MissionError with an
exit code (:func:`mission.errors.from_link_error`).
"""

from __future__ import annotations

from link.errors import LinkError
from link.mavlink.items import describe_result

__all__ = ["LinkError", "TransferError"]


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
