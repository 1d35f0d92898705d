"""--can parsing, and the SLCAN adapter emulator: its ASCII protocol and python-can against it."""

from __future__ import annotations

import socket
import time
import uuid

import can
import pytest

from link.can.bus import BusUnavailableError, CanSpec, FrameReader, open_bus, parse_can_spec
from link.can.slcan_server import SlcanServerBus, format_frame, parse_frame


@pytest.mark.parametrize(
    "text, spec",
    [
        ("socketcan:vcan0", CanSpec("socketcan", "vcan0")),
        ("socketcan:can0", CanSpec("socketcan", "can0")),
        ("virtual:tool", CanSpec("virtual", "tool")),
        ("slcan:socket://127.0.0.1:5000", CanSpec("slcan", "socket://127.0.0.1:5000")),
        ("slcan:/dev/ttyACM0@115200", CanSpec("slcan", "/dev/ttyACM0@115200")),
        ("slcan-server:127.0.0.1:0", CanSpec("slcan-server", "127.0.0.1:0")),
    ],
)
def test_parse_can_spec(text, spec):
    assert parse_can_spec(text) == spec
    assert str(spec) == text


@pytest.mark.parametrize(
    "text, words",
    [
        ("vcan0", "INTERFACE:CHANNEL"),
        ("socketcan:", "INTERFACE:CHANNEL"),
        ("pcan:PCAN_USBBUS1", "unknown interface 'pcan'"),
        ("socketcan:not a name", "not a network interface name"),
        ("slcan:socket://127.0.0.1", "HOST:PORT"),
        ("slcan-server:127.0.0.1:99999", "HOST:PORT"),
    ],
)
def test_parse_can_spec_errors_say_what_is_wrong(text, words):
    with pytest.raises(ValueError) as err:
        parse_can_spec(text)
    assert words in str(err.value)


def test_missing_socketcan_interface_is_unavailable_not_a_crash():
    with pytest.raises(BusUnavailableError, match="no SocketCAN interface"):
        open_bus("socketcan:nosuchcan9")


def test_virtual_buses_with_one_name_hear_each_other():
    name = f"virtual:{uuid.uuid4().hex}"
    with open_bus(name) as a, open_bus(name) as b:
        reader = FrameReader(b)
        a.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
        frames = reader.drain()
        assert [(f.arbitration_id, bytes(f.data)) for f in frames] == [(0x123, b"\x01\x02")]
        assert reader.drain() == []


@pytest.mark.parametrize(
    "msg",
    [
        can.Message(arbitration_id=0x100, data=bytes(range(8)), is_extended_id=False),
        can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF0, data=b"\xff", is_extended_id=True),
        can.Message(arbitration_id=0x12, is_remote_frame=True, dlc=3, is_extended_id=False),
    ],
)
def test_slcan_frame_text_round_trip(msg):
    line = format_frame(msg)
    assert line.endswith(b"\r")
    back = parse_frame(line[:-1].decode())
    assert back.equals(msg, timestamp_delta=None, check_direction=False)


def test_slcan_frame_text_is_the_lawicel_format():
    msg = can.Message(arbitration_id=0x101, data=b"\xde\xad", is_extended_id=False)
    assert format_frame(msg) == b"t1012DEAD\r"


@pytest.mark.parametrize("line", ["t1008", "t80000", "t1009" + "00" * 9, "t1002ZZZZ", "x", "t10"])
def test_slcan_malformed_frames_are_refused(line):
    with pytest.raises(ValueError):
        parse_frame(line)


def _exchange(sock: socket.socket, command: bytes) -> bytes:
    sock.sendall(command)
    end = time.monotonic() + 2.0
    data = b""
    while time.monotonic() < end and not data.endswith((b"\r", b"\a")):
        data += sock.recv(64)
    return data


def test_emulator_speaks_slcan_and_rings_the_bell_on_errors():
    with (
        SlcanServerBus("127.0.0.1:0") as server,
        socket.create_connection((server.host, server.port), timeout=2.0) as sock,
    ):
        assert _exchange(sock, b"t1232AABB\r") == b"\a"  # channel still closed
        assert _exchange(sock, b"S6\r") == b"\r"
        assert _exchange(sock, b"V\r").startswith(b"V")
        assert _exchange(sock, b"O\r") == b"\r"
        assert _exchange(sock, b"S6\r") == b"\a"  # no bit-rate change while open
        assert _exchange(sock, b"O\r") == b"\a"  # already open
        assert _exchange(sock, b"t1232AABB\r") == b"z\r"
        assert _exchange(sock, b"t1239AABB\r") == b"\a"  # DLC 9
        assert _exchange(sock, b"Q\r") == b"\a"  # unknown command
        got = server.recv(timeout=1.0)
        assert got is not None and (got.arbitration_id, bytes(got.data)) == (0x123, b"\xaa\xbb")
        server.send(can.Message(arbitration_id=0x101, data=b"\x01", is_extended_id=False))
        sock.settimeout(2.0)
        assert _exchange(sock, b"") == b"t101101\r"  # pushed to the client unasked
        assert _exchange(sock, b"C\r") == b"\r"
        assert server.bells == 5


def test_emulator_serves_the_next_client_after_a_disconnect():
    with SlcanServerBus("127.0.0.1:0") as server:
        for _ in range(2):
            with socket.create_connection((server.host, server.port), timeout=2.0) as sock:
                assert _exchange(sock, b"O\r") == b"\r"
                assert _exchange(sock, b"t7000\r") == b"z\r"
                got = server.recv(timeout=1.0)
                assert got is not None and got.arbitration_id == 0x700
            end = time.monotonic() + 2.0
            while server.channel_open and time.monotonic() < end:
                time.sleep(0.01)
            assert not server.channel_open  # the disconnect closed the channel
        server.send(can.Message(arbitration_id=0x1, data=b"", is_extended_id=False))
        assert server.dropped == 1  # nobody on the bus


def test_emulator_binds_loopback_only():
    with pytest.raises(ValueError, match="loopback"):
        SlcanServerBus("0.0.0.0:0")


def test_python_can_slcan_talks_to_the_emulator_over_tcp():
    with (
        SlcanServerBus("127.0.0.1:0") as server,
        open_bus(f"slcan:socket://127.0.0.1:{server.port}") as client,
    ):
        reader = FrameReader(client)  # python-can's slcan gets a Notifier thread
        try:
            client.send(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False))
            got = server.recv(timeout=2.0)
            assert got is not None and got.arbitration_id == 0x100 and got.dlc == 8
            assert server.channel_open
            server.send(can.Message(arbitration_id=0x701, data=b"\x05\x01", is_extended_id=False))
            frames: list[can.Message] = []
            end = time.monotonic() + 2.0
            while not frames and time.monotonic() < end:
                frames = reader.drain()
                time.sleep(0.005)
            assert [(f.arbitration_id, bytes(f.data)) for f in frames] == [(0x701, b"\x05\x01")]
        finally:
            reader.stop()


def test_slcan_to_a_closed_port_is_unavailable():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # bound, never listening: connection refused
        with pytest.raises(BusUnavailableError, match="cannot open"):
            open_bus(f"slcan:socket://127.0.0.1:{port}")


class _TaggedVirtualBus(can.interfaces.virtual.VirtualBus):
    """A VirtualBus by inheritance under another class name (e.g. a test double)."""


def test_frame_reader_reads_cheap_buses_directly_whatever_their_class_name():
    name = uuid.uuid4().hex
    with (
        _TaggedVirtualBus(channel=name) as a,
        _TaggedVirtualBus(channel=name) as b,
        SlcanServerBus("127.0.0.1:0") as server,
    ):
        for bus in (b, server):
            reader = FrameReader(bus)
            try:
                assert not reader.threaded
            finally:
                reader.stop()
        reader = FrameReader(b)
        a.send(can.Message(arbitration_id=0x123, data=b"\x07", is_extended_id=False))
        assert [bytes(f.data) for f in reader.drain()] == [b"\x07"]  # at once: no thread


def test_python_can_slcan_is_read_through_a_notifier_thread():
    with (
        SlcanServerBus("127.0.0.1:0") as server,
        open_bus(f"slcan:socket://127.0.0.1:{server.port}") as client,
    ):
        reader = FrameReader(client)
        try:
            assert reader.threaded
        finally:
            reader.stop()


class _ResetConn:
    """A client socket whose peer sent an over-long line and reset the connection."""

    def __init__(self) -> None:
        self.chunks = [b"t123" + b"A" * 100]  # no \r: longer than any valid command

    def recv(self, _n: int) -> bytes:
        if self.chunks:
            return self.chunks.pop()
        raise ConnectionResetError("reset by peer")

    def sendall(self, _data: bytes) -> None:
        raise ConnectionResetError("reset by peer")

    def settimeout(self, _t: float) -> None:
        pass

    def setsockopt(self, *_args: object) -> None:
        pass

    def close(self) -> None:
        pass


class _ListenerFirst:
    """Hands out ``conn`` on the first accept(), then is the real listening socket."""

    def __init__(self, real: socket.socket, conn: _ResetConn) -> None:
        self.real, self.conn = real, conn

    def accept(self):
        if self.conn is not None:
            conn, self.conn = self.conn, None
            return conn, ("127.0.0.1", 1)
        return self.real.accept()

    def close(self) -> None:
        self.real.close()


def test_emulator_survives_a_client_reset_while_answering_an_overlong_line():
    """The bell for a too-long line goes to a reset socket: the server thread must live on and
    serve the next client."""
    with SlcanServerBus("127.0.0.1:0") as server:
        listener = server._listener
        fake = _ResetConn()
        # swap in a listener whose first client is the resetting one (the thread re-reads it)
        server._listener = _ListenerFirst(listener, fake)
        end = time.monotonic() + 2.0
        while server.bells == 0 and time.monotonic() < end:
            time.sleep(0.01)
        assert server.bells == 1 and server._thread.is_alive()
        with socket.create_connection((server.host, server.port), timeout=2.0) as sock:
            assert _exchange(sock, b"O\r") == b"\r"
            assert _exchange(sock, b"t1230\r") == b"z\r"
        got = server.recv(timeout=1.0)
        assert got is not None and got.arbitration_id == 0x123
