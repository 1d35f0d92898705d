"""A python-can bus that reports every frame it carries, both ways, to a callback.

The tool client reads and writes its bus itself; wrapping the bus is how the run log gets
the raw frames (and every trigger re-send) without reaching into the client.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can

FrameHook = Callable[[str, can.Message], None]  # ("tx" | "rx", frame)


class RecordingBus(can.BusABC):
    """Delegates to ``inner``; calls ``hook("tx", frame)`` after each send and
    ``hook("rx", frame)`` for each frame received."""

    def __init__(self, inner: can.BusABC, hook: FrameHook) -> None:
        self._inner = inner
        self._hook = hook
        self.error: can.CanError | None = None  # why receiving stopped, if it did
        self.tx_count = 0  # frames sent (the lockstep report counts them)
        self.rx_count = 0  # frames received
        super().__init__(channel=getattr(inner, "channel_info", "recording"))
        self.channel_info = f"recording {getattr(inner, 'channel_info', type(inner).__name__)}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._inner.send(msg, timeout)
        self.tx_count += 1
        self._hook("tx", msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.error is not None:  # the adapter went away: report it once, stay quiet
            time.sleep(min(timeout or 0.05, 0.05))
            return None, True
        try:
            msg = self._inner.recv(timeout)
        except can.CanError as exc:
            self.error = exc
            return None, True
        if msg is not None:
            self._hook("rx", msg)
            self.rx_count += 1  # after the hook: a frame counted here is in the log
        return msg, True

    def shutdown(self) -> None:
        """Stops this wrapper only: whoever opened ``inner`` shuts it down."""
        super().shutdown()
