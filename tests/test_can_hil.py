"""The tool simulator in its own process, real frames between processes.

Backends: ``slcan`` (the simulator emulates an SLCAN adapter on a loopback TCP port; the
companion uses python-can's slcan interface) always runs; ``vcan0`` (Linux SocketCAN) runs
where the interface exists and is skipped, saying how to create it, where it does not.
"""

from __future__ import annotations

import json
import select
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from link.can.bus import open_bus, socketcan_available
from link.can.protocol import FaultCode, ToolState
from link.can.tool_client import Outcome, ToolClient
from link.can.tool_sim import ToolSim

REPO = Path(__file__).resolve().parents[1]
VCAN_HINT = (
    "vcan0 is not available: sudo modprobe vcan && sudo ip link add dev vcan0 "
    "type vcan && sudo ip link set up vcan0"
)
BACKENDS = [
    pytest.param("slcan-server:127.0.0.1:0", id="slcan-tcp"),
    pytest.param(
        "socketcan:vcan0",
        id="vcan0",
        marks=pytest.mark.skipif(not socketcan_available("vcan0"), reason=VCAN_HINT),
    ),
]


class ToolProcess:
    """``python -m link.can.tool_sim`` as a child process; always stopped by stop()."""

    def __init__(self, can_spec: str, scenario: Path, *extra: str) -> None:
        cmd = [
            sys.executable,
            "-m",
            "link.can.tool_sim",
            "--can",
            can_spec,
            "--tool-width",
            "0.6",
            "--tool-length",
            "0.3",
            "--extraction-time",
            "0.05",
            "--scenario",
            str(scenario),
            "--max-runtime",
            "60",
            *extra,
        ]
        self.stdout = self.stderr = ""
        self.proc = subprocess.Popen(
            cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        ready, _, _ = select.select([self.proc.stdout], [], [], 20.0)
        line = self.proc.stdout.readline() if ready else ""
        if not line.startswith("READY "):
            self.stop()
            raise AssertionError(f"tool_sim did not start: {line!r} {self.stderr}")
        self.client_spec = line.split()[1]

    def stop(self) -> str:
        """Terminate (kill if it lingers) and return what it printed after READY."""
        if self.proc.returncode is None:
            if self.proc.poll() is None:
                self.proc.terminate()
            try:
                self.stdout, self.stderr = self.proc.communicate(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.stdout, self.stderr = self.proc.communicate(timeout=5.0)
        return self.stdout


@pytest.fixture
def scenario(tmp_path: Path) -> Path:
    path = tmp_path / "scenario.json"
    # true antenna pose at the origin heading east; weed 0 under the tool, weed 1 0.5 m left
    path.write_text(json.dumps({"pose": [0.0, 0.0, 0.0], "weeds": [[0.02, -0.1], [0.0, 0.5]]}))
    return path


@pytest.fixture
def tool_process(scenario: Path) -> Iterator:
    started: list[ToolProcess] = []

    def start(can_spec: str, *extra: str) -> ToolProcess:
        started.append(ToolProcess(can_spec, scenario, *extra))
        return started[-1]

    yield start
    for proc in started:
        proc.stop()


def _client(spec: str, **kwargs) -> tuple:
    bus = open_bus(spec)
    client = ToolClient(bus, ["w0", "w1"], **kwargs)
    end = time.monotonic() + 5.0
    while not client.tool_alive() and time.monotonic() < end:
        client.poll()
        time.sleep(0.005)
    return bus, client


def _close(bus, client) -> None:
    client.close()
    bus.shutdown()


@pytest.mark.parametrize("backend", BACKENDS)
def test_trigger_exchange_across_processes(tool_process, backend):
    tool = tool_process(backend)
    bus, client = _client(tool.client_spec)
    try:
        assert client.tool_alive()
        client.trigger("w0", lateral_offset_m=-0.1, along_track_m=0.02)
        assert client.wait(max_wall_s=5.0)
        client.trigger("w1", lateral_offset_m=0.5, along_track_m=0.0)
        assert client.wait(max_wall_s=5.0)
        outcomes = [client.outcomes.get_nowait() for _ in range(2)]
        assert [(o.weed_id, o.outcome) for o in outcomes] == [
            ("w0", Outcome.EXTRACTED),
            ("w1", Outcome.MISSED),
        ]
        assert all(o.t_acked is not None for o in outcomes)
    finally:
        _close(bus, client)
    report = tool.stop()
    assert "extractions=2" in report


@pytest.mark.parametrize("backend", BACKENDS)
def test_silent_tool_gives_no_ack_after_resends_across_processes(tool_process, backend):
    tool = tool_process(backend, "--drop-fraction", "1")
    bus, client = _client(tool.client_spec, ack_timeout_s=0.1, max_resends=2)
    try:
        client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
        assert client.wait(max_wall_s=5.0)
        out = client.outcomes.get_nowait()
        assert out.outcome == Outcome.NO_ACK and out.sends == 3
    finally:
        _close(bus, client)
    assert '"dropped": 3' in tool.stop()


@pytest.mark.parametrize("backend", BACKENDS)
def test_fault_across_processes(tool_process, backend):
    tool = tool_process(backend, "--fault-after", "1")
    bus, client = _client(tool.client_spec)
    try:
        client.trigger("w0", lateral_offset_m=0.0, along_track_m=0.0)
        assert client.wait(max_wall_s=5.0)
        out = client.outcomes.get_nowait()
        assert out.outcome == Outcome.FAULT and out.fault == FaultCode.ACTUATOR_STALL
        end = time.monotonic() + 2.0
        while client.tool_state != ToolState.FAULT and time.monotonic() < end:
            client.poll()
            time.sleep(0.005)
        assert client.tool_state == ToolState.FAULT
    finally:
        _close(bus, client)


def test_in_process_slcan_path_with_both_sides_polled_by_one_loop():
    """The closed-loop set-up: tool and companion in one process, real SLCAN over TCP."""
    server = open_bus("slcan-server:127.0.0.1:0")
    tool = ToolSim(
        server,
        truth_pose=lambda t: (0.0, 0.0, 0.0),
        weed_truth={0: (0.0, 0.2)},
        tool_width_m=0.6,
        tool_length_m=0.3,
        extraction_time_s=0.02,
    )
    bus = open_bus(server.client_spec)
    client = ToolClient(bus, ["w0"])
    try:
        end = time.monotonic() + 5.0
        while not client.tool_alive() and time.monotonic() < end:
            tool.poll()
            client.poll()
            time.sleep(0.001)
        client.trigger("w0", lateral_offset_m=0.2, along_track_m=0.0)
        while client.pending and time.monotonic() < end:
            tool.poll()
            client.poll()
            time.sleep(0.001)
        assert client.outcomes.get_nowait().outcome == Outcome.EXTRACTED
    finally:
        client.close()
        bus.shutdown()
        tool.close()
        server.shutdown()
