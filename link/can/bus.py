"""Open a python-can bus from ``--can INTERFACE:CHANNEL``, and read it without blocking.

Interfaces:

- ``socketcan:vcan0`` / ``socketcan:can0``: Linux SocketCAN (bit rate is set with ``ip link``).
- ``virtual:NAME``: python-can's in-process bus; every bus opened on NAME hears the others.
- ``slcan:URL``: an SLCAN adapter; URL is anything pyserial opens, e.g.
  ``slcan:socket://127.0.0.1:5000`` (the tool simulator's emulator) or ``slcan:/dev/ttyACM0``.
- ``slcan-server:HOST:PORT``: the *adapter* side, served by :mod:`link.can.slcan_server`
  (the tool simulator uses it; PORT 0 picks a free port).

Bad specs raise ValueError (the mission layer turns that into its InputError); a bus that
cannot be opened raises :class:`BusUnavailableError` with the reason.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import can
from can.interfaces.virtual import VirtualBus

from link.can.slcan_server import SlcanServerBus, parse_address
from link.errors import LinkError

try:  # Linux only; elsewhere no bus can be a SocketcanBus
    from can.interfaces.socketcan import SocketcanBus
except ImportError:  # pragma: no cover - non-Linux
    _DIRECT_BUSES: tuple[type[can.BusABC], ...] = (VirtualBus, SlcanServerBus)
else:
    _DIRECT_BUSES = (VirtualBus, SocketcanBus, SlcanServerBus)

INTERFACES = ("socketcan", "virtual", "slcan", "slcan-server")
SLCAN_BITRATE = 500_000  # sent to the adapter as S6; the emulator accepts any S0..S8
_IFNAME = re.compile(r"^[A-Za-z0-9_.-]{1,15}$")  # Linux IFNAMSIZ - 1
_EXAMPLES = "socketcan:vcan0, virtual:tool, slcan:socket://127.0.0.1:5000, slcan-server:127.0.0.1:0"


class BusUnavailableError(LinkError, OSError):
    """The spec is valid but the bus cannot be opened here (no such device, nobody listening);
    an OSError too."""


@dataclass(frozen=True)
class CanSpec:
    interface: str
    channel: str

    def __str__(self) -> str:
        return f"{self.interface}:{self.channel}"


def parse_can_spec(text: str) -> CanSpec:
    """``INTERFACE:CHANNEL`` -> CanSpec, or ValueError saying what is wrong and what is valid."""
    interface, sep, channel = text.partition(":")
    interface = interface.strip().lower()
    if not sep or not channel:
        raise ValueError(f"--can {text!r}: expected INTERFACE:CHANNEL, e.g. {_EXAMPLES}")
    if interface not in INTERFACES:
        raise ValueError(
            f"--can {text!r}: unknown interface {interface!r}; expected one of "
            f"{', '.join(INTERFACES)} (e.g. {_EXAMPLES})"
        )
    if interface == "socketcan" and not _IFNAME.match(channel):
        raise ValueError(f"--can {text!r}: {channel!r} is not a network interface name")
    if interface == "slcan" and channel.startswith("socket://"):
        try:
            parse_address(channel.removeprefix("socket://"))
        except ValueError as exc:
            raise ValueError(f"--can {text!r}: {exc}") from None
    if interface == "slcan-server":
        try:
            parse_address(channel)
        except ValueError as exc:
            raise ValueError(f"--can {text!r}: {exc}") from None
    return CanSpec(interface, channel)


def open_bus(spec: CanSpec | str, *, receive_own_messages: bool = False) -> can.BusABC:
    """A python-can bus for ``spec``; shut it down (or use it as a context manager) when done."""
    if isinstance(spec, str):
        spec = parse_can_spec(spec)
    try:
        if spec.interface == "slcan-server":
            return SlcanServerBus(spec.channel)
        if spec.interface == "slcan":
            # No post-open sleep on a TCP "port": the 2 s default is for USB adapters that reset.
            sleep = 0.0 if "://" in spec.channel else 2.0
            return can.Bus(
                interface="slcan",
                channel=spec.channel,
                bitrate=SLCAN_BITRATE,
                sleep_after_open=sleep,
            )
        if spec.interface == "socketcan" and not socketcan_available(spec.channel):
            raise BusUnavailableError(
                f"--can {spec}: no SocketCAN interface {spec.channel!r} is up here"
                + (
                    " (create one: sudo modprobe vcan && sudo ip link add dev vcan0 type vcan"
                    " && sudo ip link set up vcan0)"
                    if spec.channel.startswith("vcan")
                    else ""
                )
            )
        return can.Bus(
            interface=spec.interface,
            channel=spec.channel,
            receive_own_messages=receive_own_messages,
        )
    except BusUnavailableError:
        raise
    except (can.CanError, OSError, ImportError) as exc:
        raise BusUnavailableError(f"--can {spec}: cannot open the bus: {exc}") from exc


def socketcan_available(channel: str) -> bool:
    """True when the Linux network interface exists and is up (e.g. vcan0 after modprobe)."""
    if not _IFNAME.match(channel):
        return False
    net = Path("/sys/class/net") / channel
    if not net.is_dir():
        return False
    try:
        flags = int((net / "flags").read_text().strip(), 16)
    except (OSError, ValueError):
        return False
    return bool(flags & 0x1)  # IFF_UP


class FrameReader:
    """Non-blocking access to a bus's received frames, whatever the interface.

    Buses whose ``recv(0)`` is cheap (virtual, SocketCAN, the SLCAN emulator) are read
    directly, which keeps in-process exchanges deterministic. Others (python-can's slcan,
    which reads a serial line byte by byte) get a Notifier thread feeding a BufferedReader.
    """

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self._notifier: can.Notifier | None = None
        self._buffer: can.BufferedReader | None = None
        if not isinstance(bus, _DIRECT_BUSES):
            self._buffer = can.BufferedReader()
            self._notifier = can.Notifier(bus, [self._buffer], timeout=0.05)

    @property
    def threaded(self) -> bool:
        """True when a Notifier thread reads the bus (False: ``drain`` calls ``recv(0)``)."""
        return self._buffer is not None

    def drain(self, max_frames: int = 256) -> list[can.Message]:
        """Frames received so far, oldest first; at most ``max_frames``, never blocks."""
        frames: list[can.Message] = []
        while len(frames) < max_frames:
            if self._buffer is not None:
                msg = self._buffer.get_message(timeout=0.0)
            else:
                msg = self.bus.recv(timeout=0.0)
            if msg is None:
                break
            frames.append(msg)
        return frames

    @property
    def error(self) -> Exception | None:
        """What stopped the reader thread (e.g. the adapter went away), if anything."""
        return self._notifier.exception if self._notifier is not None else None

    def stop(self) -> None:
        if self._notifier is not None:
            self._notifier.stop(timeout=1.0)
            self._notifier = None
