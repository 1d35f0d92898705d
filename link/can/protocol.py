"""The extraction-tool CAN protocol as typed values, encoded and decoded only through the DBC.

``configs/extraction_tool.dbc`` is the single source of truth for frame ids, bit layout,
scaling, ranges and enum values; this module only maps its messages onto frozen dataclasses
so that callers never handle signal dictionaries or raw bytes. See docs/can-protocol.md.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Any, ClassVar

import can
import cantools
from cantools.database.can import Database
from cantools.database.errors import DecodeError, EncodeError

from link.errors import LinkError

# a link to configs/extraction_tool.dbc, so the wheel ships the file inside the package
DEFAULT_DBC_PATH = Path(__file__).resolve().parent / "extraction_tool.dbc"

#: A peer is lost when no heartbeat arrived for this many heartbeat cycle times.
HEARTBEAT_TIMEOUT_CYCLES = 5


class ProtocolError(LinkError, ValueError):
    """A value that the DBC cannot carry, or a frame that does not decode (a ValueError too)."""


class ToolState(IntEnum):
    DISARMED = 0  # no fresh ARMED companion heartbeat: triggers are rejected
    READY = 1
    BUSY = 2  # extracting a weed
    FAULT = 3  # latched until power cycle


class TriggerResult(IntEnum):
    ACCEPTED = 0  # trigger received, actuation started: the ack
    EXTRACTED = 1
    MISSED = 2  # actuated, but the weed was not in the tool footprint
    FAULT = 3
    REJECTED = 4  # not acted on: busy with another weed or disarmed


class FaultCode(IntEnum):
    NONE = 0
    ACTUATOR_STALL = 1
    OVERCURRENT = 2
    UNSPECIFIED = 255


@dataclass(frozen=True)
class Trigger:
    """Companion -> tool: extract the weed under the tool now (one per weed)."""

    weed_index: int
    seq: int
    lateral_offset_m: float  # weed relative to tool centre, + left of heading
    along_track_m: float  # weed relative to tool centre, + ahead

    DBC_NAME: ClassVar[str] = "ToolTrigger"
    SIGNALS: ClassVar[dict[str, str]] = {
        "weed_index": "WeedIndex",
        "seq": "Seq",
        "lateral_offset_m": "LateralOffset",
        "along_track_m": "AlongTrack",
    }


@dataclass(frozen=True)
class ToolStatus:
    """Tool -> companion: the answer to one trigger (ack or final result)."""

    weed_index: int
    seq: int
    state: ToolState
    result: TriggerResult
    fault: FaultCode = FaultCode.NONE

    DBC_NAME: ClassVar[str] = "ToolStatus"
    SIGNALS: ClassVar[dict[str, str]] = {
        "weed_index": "WeedIndex",
        "seq": "Seq",
        "state": "State",
        "result": "Result",
        "fault": "FaultCode",
    }


@dataclass(frozen=True)
class CompanionHeartbeat:
    """Companion -> tool, cyclic: alive, and whether the tool may actuate."""

    counter: int
    armed: bool

    DBC_NAME: ClassVar[str] = "CompanionHeartbeat"
    SIGNALS: ClassVar[dict[str, str]] = {"counter": "Counter", "armed": "Armed"}


@dataclass(frozen=True)
class ToolHeartbeat:
    """Tool -> companion, cyclic: alive, state, and finished extraction attempts."""

    counter: int
    state: ToolState
    fault: FaultCode = FaultCode.NONE
    extractions: int = 0

    DBC_NAME: ClassVar[str] = "ToolHeartbeat"
    SIGNALS: ClassVar[dict[str, str]] = {
        "counter": "Counter",
        "state": "State",
        "fault": "FaultCode",
        "extractions": "Extractions",
    }


@dataclass(frozen=True)
class CameraDetection:
    """Camera -> companion: a weed seen in the camera footprint, relative to the tool."""

    frame: int
    along_m: float  # + ahead of the tool centre
    lateral_m: float  # + left of the heading
    confidence: float  # 0..1
    sigma_m: float  # 1-sigma error of each offset

    DBC_NAME: ClassVar[str] = "CameraDetection"
    SIGNALS: ClassVar[dict[str, str]] = {
        "frame": "Frame",
        "along_m": "AlongOffset",
        "lateral_m": "LateralOffset",
        "confidence": "Confidence",
        "sigma_m": "PositionSigma",
    }


ToolMessage = Trigger | ToolStatus | CompanionHeartbeat | ToolHeartbeat | CameraDetection
_TYPES: tuple[type, ...] = (
    Trigger,
    ToolStatus,
    CompanionHeartbeat,
    ToolHeartbeat,
    CameraDetection,
)


class Protocol:
    """The DBC loaded once; encodes dataclasses to frames and decodes frames to dataclasses."""

    def __init__(self, dbc_path: str | Path = DEFAULT_DBC_PATH) -> None:
        db = cantools.database.load_file(str(dbc_path))
        if not isinstance(db, Database):
            raise ProtocolError(f"{dbc_path}: not a CAN database")
        self._db = db
        self._by_type = {t: db.get_message_by_name(t.DBC_NAME) for t in _TYPES}
        self._by_id = {m.frame_id: (t, m) for t, m in self._by_type.items()}
        for t, m in self._by_type.items():
            missing = set(t.SIGNALS.values()) - {s.name for s in m.signals}
            if missing or m.length > 8 or m.is_extended_frame:
                raise ProtocolError(f"{dbc_path}: {m.name} does not match {t.__name__}")

    def frame_id(self, message_type: type) -> int:
        return self._by_type[message_type].frame_id

    def cycle_time_s(self, message_type: type) -> float:
        """The DBC's GenMsgCycleTime of a cyclic message, in seconds."""
        ms = self._by_type[message_type].cycle_time
        if not ms:
            raise ProtocolError(f"{message_type.DBC_NAME} has no cycle time in the DBC")
        return ms / 1000.0

    def signal_range(self, message_type: type, field: str) -> tuple[float, float]:
        """Physical [min, max] of a dataclass field, as the DBC limits it."""
        sig = self._by_type[message_type].get_signal_by_name(message_type.SIGNALS[field])
        return float(sig.minimum), float(sig.maximum)

    def encode(self, msg: ToolMessage) -> can.Message:
        """A classic CAN frame for ``msg``; ProtocolError names the field out of range."""
        dbc_msg = self._by_type[type(msg)]
        values = {sig: _raw_value(f, getattr(msg, f)) for f, sig in msg.SIGNALS.items()}
        for field, sig_name in msg.SIGNALS.items():
            sig = dbc_msg.get_signal_by_name(sig_name)
            value = values[sig_name]
            if not sig.minimum <= value <= sig.maximum:
                unit = f" {sig.unit}" if sig.unit else ""
                raise ProtocolError(
                    f"{type(msg).__name__}.{field} = {value:g}{unit} is outside the range "
                    f"[{sig.minimum:g}, {sig.maximum:g}]{unit} of {dbc_msg.name}.{sig_name}"
                )
        try:
            data = dbc_msg.encode(values, scaling=True, strict=True)
        except EncodeError as exc:  # e.g. a non-integer where the DBC wants one
            raise ProtocolError(f"{type(msg).__name__}: {exc}") from exc
        return can.Message(arbitration_id=dbc_msg.frame_id, data=data, is_extended_id=False)

    def decode(self, frame: can.Message) -> ToolMessage | None:
        """The typed message of a frame; None for frames that are not this protocol's."""
        if frame.is_extended_id or frame.is_remote_frame or frame.is_error_frame:
            return None
        entry = self._by_id.get(frame.arbitration_id)
        if entry is None:
            return None
        msg_type, dbc_msg = entry
        try:
            values = dbc_msg.decode(bytes(frame.data), decode_choices=False, scaling=True)
        except DecodeError as exc:
            raise ProtocolError(f"frame 0x{frame.arbitration_id:03X}: {exc}") from exc
        kwargs = {}
        for field, sig_name in msg_type.SIGNALS.items():
            value = values[sig_name]
            sig = dbc_msg.get_signal_by_name(sig_name)
            if not sig.minimum <= value <= sig.maximum:
                raise ProtocolError(
                    f"{dbc_msg.name}.{sig_name} = {value:g} is outside "
                    f"[{sig.minimum:g}, {sig.maximum:g}]"
                )
            try:
                kwargs[field] = _CONVERT.get(field, float)(value)
            except ValueError as exc:  # an enum value the DBC range allows but no member names
                raise ProtocolError(f"{dbc_msg.name}.{sig_name}: {exc}") from exc
        return msg_type(**kwargs)


_INT_FIELDS = frozenset({"weed_index", "seq", "counter", "extractions", "frame"})
# Decoded numbers become these field types; any other field is a float.
_CONVERT: dict[str, Callable[[Any], Any]] = {
    "state": ToolState,
    "result": TriggerResult,
    "fault": FaultCode,
    "armed": bool,
    **{f: int for f in _INT_FIELDS},
}


def _raw_value(field: str, value: object) -> int | float:
    if isinstance(value, bool | IntEnum):
        return int(value)
    if field in _INT_FIELDS:
        if isinstance(value, numbers.Integral):
            return int(value)
        raise ProtocolError(f"{field} must be an integer, got {value!r}")
    if isinstance(value, numbers.Real):  # numpy scalars included
        return float(value)
    raise ProtocolError(f"{field}: cannot put {value!r} on the bus")
