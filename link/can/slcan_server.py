"""An SLCAN (Lawicel ASCII) adapter emulated on a loopback TCP socket, as a python-can bus.

The tool simulator owns this bus: it *serves* TCP and behaves like a USB-serial CAN adapter
with the tool on its far side. The companion connects with python-can's own ``slcan``
interface and the pyserial URL ``socket://HOST:PORT``, so the companion side runs exactly the
code it would run against a real adapter, and frames really cross a process boundary.

Emulated commands (each terminated by ``\\r``; errors answered with a bell, ``\\a``):
``O`` open, ``L`` open listen-only, ``C`` close, ``S0``..``S8`` bit rate, ``sXXYY`` BTR,
``Z0``/``Z1`` timestamps off/on, ``V``/``v``/``N`` version and serial number, ``F`` status
flags, and the frames ``tIIIL<data>``, ``TIIIIIIIIL<data>``, ``rIIIL``, ``RIIIIIIIIL``.
Classic CAN only: CAN FD frames are refused. One TCP client at a time.
"""

from __future__ import annotations

import ipaddress
import queue
import socket
import threading
import time
from typing import Any

import can

OK = b"\r"
BELL = b"\a"
_MAX_LINE = 64  # longest valid command is an extended frame with 8 data bytes (27 chars)
_POLL_S = 0.05  # socket timeout: how quickly the server thread notices shutdown


def format_frame(msg: can.Message, timestamp_ms: int | None = None) -> bytes:
    """The SLCAN line (with ``\\r``) that carries ``msg``."""
    if msg.is_fd or msg.is_error_frame:
        raise ValueError("SLCAN emulator carries classic CAN data and remote frames only")
    if msg.dlc > 8:
        raise ValueError(f"DLC {msg.dlc} > 8")
    if msg.is_extended_id:
        head = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}{msg.dlc:d}"
    else:
        head = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}{msg.dlc:d}"
    body = "" if msg.is_remote_frame else bytes(msg.data[: msg.dlc]).hex().upper()
    stamp = "" if timestamp_ms is None else f"{timestamp_ms % 60000:04X}"
    return (head + body + stamp).encode("ascii") + OK


def parse_frame(line: str) -> can.Message:
    """The frame of one SLCAN frame command (without ``\\r``); ValueError if malformed."""
    if not line or line[0] not in "tTrR":
        raise ValueError(f"not an SLCAN frame: {line!r}")
    extended = line[0] in "TR"
    remote = line[0] in "rR"
    id_len = 8 if extended else 3
    if len(line) < 1 + id_len + 1:
        raise ValueError(f"SLCAN frame too short: {line!r}")
    arb_id = int(line[1 : 1 + id_len], 16)
    if arb_id > (0x1FFFFFFF if extended else 0x7FF):
        raise ValueError(f"identifier 0x{arb_id:X} out of range")
    dlc_char = line[1 + id_len]
    if not dlc_char.isdigit() or int(dlc_char) > 8:
        raise ValueError(f"bad DLC {dlc_char!r}")
    dlc = int(dlc_char)
    data_hex = line[2 + id_len :]
    if remote:
        if data_hex:
            raise ValueError("remote frame with data")
        data = b""
    else:
        if len(data_hex) != 2 * dlc:
            raise ValueError(f"DLC {dlc} but {len(data_hex)} hex digits of data")
        data = bytes.fromhex(data_hex)
    return can.Message(
        timestamp=time.time(),
        arbitration_id=arb_id,
        is_extended_id=extended,
        is_remote_frame=remote,
        dlc=dlc,
        data=data,
        is_rx=True,
    )


def parse_address(channel: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); port 0 lets the OS choose."""
    host, sep, port_text = channel.rpartition(":")
    if not sep or not host or not port_text.isdigit() or int(port_text) > 65535:
        raise ValueError(f"expected HOST:PORT (e.g. 127.0.0.1:0), got {channel!r}")
    return host.strip("[]"), int(port_text)


class SlcanServerBus(can.BusABC):
    """The adapter's CAN side as a python-can bus; its serial side is a TCP server.

    ``send`` writes frames to the connected client while it has the channel open (frames
    are dropped, and counted in ``dropped``, while nobody has it open: nobody is on the bus).
    ``recv`` yields the frames the client transmits. Binds loopback only unless
    ``allow_remote``: an open TCP port that fires an actuator must not face a network.
    """

    def __init__(
        self, channel: str = "127.0.0.1:0", *, allow_remote: bool = False, **kwargs: Any
    ) -> None:
        host, port = parse_address(channel)
        if not allow_remote and not _is_loopback(host):
            raise ValueError(f"SLCAN emulator binds loopback only, not {host!r}")
        self._listener = socket.create_server((host, port))
        self._listener.settimeout(_POLL_S)
        self.host, self.port = self._listener.getsockname()[:2]
        self._rx: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self._lock = threading.Lock()  # guards the connection and the channel flags
        self._conn: socket.socket | None = None
        self._open = False
        self._listen_only = False
        self._timestamps = False
        self._stop = threading.Event()
        self.dropped = 0
        self.bells = 0
        self._thread = threading.Thread(target=self._serve, name="slcan-server", daemon=True)
        self._thread.start()
        super().__init__(channel=f"{self.host}:{self.port}", **kwargs)
        self.channel_info = f"SLCAN emulator on tcp://{self.host}:{self.port}"

    @property
    def client_spec(self) -> str:
        """The ``--can`` spec with which the companion reaches this adapter."""
        return f"slcan:socket://{self.host}:{self.port}"

    @property
    def channel_open(self) -> bool:
        return self._open

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        with self._lock:
            stamp = int(time.monotonic() * 1000) if self._timestamps else None
            line = format_frame(msg, stamp)
            if self._conn is None or not self._open:
                self.dropped += 1
                return
            try:
                self._conn.sendall(line)
            except OSError:
                self.dropped += 1

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            if timeout is None:
                return self._rx.get(), False
            if timeout <= 0:
                return self._rx.get_nowait(), False
            return self._rx.get(timeout=timeout), False
        except queue.Empty:
            return None, False

    def shutdown(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None
        self._listener.close()
        super().shutdown()

    # -- server thread -------------------------------------------------------------------

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.settimeout(_POLL_S)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # frames are tiny
            with self._lock:
                self._conn = conn
            try:
                self._serve_client(conn)
            finally:
                with self._lock:
                    self._conn = None
                    self._open = False
                    self._listen_only = False
                    self._timestamps = False
                conn.close()

    def _serve_client(self, conn: socket.socket) -> None:
        buffer = bytearray()
        while not self._stop.is_set():
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            if not chunk:
                return  # client closed
            buffer.extend(chunk)
            while (end := buffer.find(OK)) >= 0:
                line = bytes(buffer[:end])
                del buffer[: end + 1]
                reply = self._handle(line)
                with self._lock:
                    if reply == BELL:
                        self.bells += 1
                    try:
                        conn.sendall(reply)
                    except OSError:
                        return  # the client went away: serve the next one
            if len(buffer) > _MAX_LINE:
                buffer.clear()
                with self._lock:
                    self.bells += 1
                    try:
                        conn.sendall(BELL)
                    except OSError:
                        return  # the client went away: serve the next one

    def _handle(self, raw: bytes) -> bytes:
        try:
            line = raw.decode("ascii")
        except UnicodeDecodeError:
            return BELL
        if line == "":
            return OK  # python-can sends an empty command after setting the bit rate
        cmd, arg = line[0], line[1:]
        with self._lock:
            if cmd in "OL" and not arg:
                if self._open:
                    return BELL
                self._open, self._listen_only = True, cmd == "L"
                return OK
            if cmd == "C" and not arg:
                self._open = self._listen_only = False
                return OK
            if cmd == "S" and len(arg) == 1 and arg in "012345678":
                return BELL if self._open else OK
            if cmd == "s" and len(arg) == 4 and _is_hex(arg):
                return BELL if self._open else OK
            if cmd == "Z" and arg in ("0", "1"):
                if self._open:
                    return BELL
                self._timestamps = arg == "1"
                return OK
            if cmd in "Vv" and not arg:
                return f"{cmd}1013".encode() + OK
            if cmd == "N" and not arg:
                return b"NSIM1" + OK
            if cmd == "F" and not arg:
                return (b"F00" + OK) if self._open else BELL
            if cmd in "tTrR":
                if not self._open or self._listen_only:
                    return BELL
                try:
                    msg = parse_frame(line)
                except ValueError:
                    return BELL
                self._rx.put(msg)
                return (b"Z" if msg.is_extended_id else b"z") + OK
        return BELL


def _is_hex(text: str) -> bool:
    try:
        int(text, 16)
    except ValueError:
        return False
    return True


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
