"""CAN in the run log: a bus that reports every frame it carries, and the logger of them.

The tool client reads and writes its bus itself; wrapping the bus (:class:`RecordingBus`) is
how the run log gets the raw frames (and every trigger re-send) without reaching into the
client. :class:`CanLogger` writes each frame and, decoded through the DBC, each trigger (with
the pose it was sent from) and each answer of the tool.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import can

from link.can.protocol import Protocol, ProtocolError, ToolStatus, Trigger
from link.can.tool_client import TriggerOutcome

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


class CanLogger:
    """Frames and the tool's exchanges into the run log (``log``: a RunLogWriter)."""

    def __init__(
        self,
        log: Any,
        protocol: Protocol,
        weed_id: Callable[[int], str],
        pose: Callable[[], tuple[float, float, float] | None],
        clock: Callable[[], float],
    ) -> None:
        self.log, self._proto, self._wid, self._pose, self._clock = (
            log,
            protocol,
            weed_id,
            pose,
            clock,
        )
        self.attempts: Counter = Counter()  # sends per (weed index, Seq)

    def on_frame(self, direction: str, frame: can.Message) -> None:
        """The RecordingBus hook."""
        log = self.log
        t = self._clock()
        log.can_frame(
            direction, frame.arbitration_id, bytes(frame.data), extended=frame.is_extended_id, t=t
        )
        try:
            msg = self._proto.decode(frame)
        except ProtocolError:
            return
        if isinstance(msg, Trigger) and direction == "tx":
            key = (msg.weed_index, msg.seq)
            self.attempts[key] += 1
            pose = self._pose()
            x, y, yaw = pose if pose is not None else (math.nan,) * 3
            log.trigger(
                weed_index=msg.weed_index,
                weed_id=self._wid(msg.weed_index),
                can_seq=msg.seq,
                attempt=self.attempts[key],
                lateral_mm=msg.lateral_offset_m * 1000.0,
                along_mm=msg.along_track_m * 1000.0,
                x=x,
                y=y,
                yaw=yaw,
                t=t,
            )
        elif isinstance(msg, ToolStatus) and direction == "rx":
            log.tool_status(
                weed_index=msg.weed_index,
                weed_id=self._wid(msg.weed_index),
                can_seq=msg.seq,
                state=msg.state.name.lower(),
                result=msg.result.name.lower(),
                fault=msg.fault.name.lower(),
                t=t,
            )

    def no_ack(self, o: TriggerOutcome, tool_state: str) -> None:
        """A trigger the client gave up on (no ack): logged as the tool's answer ``no_ack``."""
        self.log.tool_status(
            weed_index=o.weed_index,
            weed_id=o.weed_id,
            can_seq=o.seq,
            state=tool_state,
            result="no_ack",
            fault="none",
            t=self._clock(),
        )
