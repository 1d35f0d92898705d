"""A mission transfer on the vehicle's clock: a busy machine slows it, never breaks it.

The vehicle here is the project's MissionServer stepped by a thread, with its own simulated
clock, as a simulator in lockstep is: each step advances vehicle time by 20 ms, and how much
wall time a step takes is the machine's speed. When the simulator is descheduled (a pause of
wall time in which no vehicle time passes), a client that counts wall time calls the vehicle
silent; a client on the vehicle clock sees no time pass and waits. The messages go through a
real MAVLink encoder/decoder, so headers and ids are what a link would carry.
"""

from __future__ import annotations

import queue
import threading
import time

import pytest

from link.mavlink import mavutil
from link.mavlink.connection import Target
from link.mavlink.errors import TransferError
from link.mavlink.items import Cmd, MissionItem
from link.mavlink.mission_client import MissionClient
from link.mavlink.mission_server import MissionServer, ServerConfig

mavlink = mavutil.mavlink
GCS = (255, 190)
STEP_S = 0.02  # vehicle seconds per simulator step


class _Wire:
    """One direction of a link: messages packed by the sender, parsed by the receiver."""

    def __init__(self, src: tuple[int, int]) -> None:
        self._enc = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
        self._dec = mavlink.MAVLink(None)
        self.q: queue.Queue = queue.Queue()

    def put(self, msg) -> None:
        for m in self._dec.parse_buffer(msg.pack(self._enc)) or []:
            self.q.put(m)


class _SteppedVehicle:
    """A MissionServer on a stepped simulated clock; ``pause_wall_s`` once, at ``pause_at_s``
    of vehicle time, the simulator stops stepping (no vehicle time passes)."""

    def __init__(self, flavour: str, step_wall_s: float, pause_at_s: float, pause_wall_s: float):
        self.server = MissionServer(ServerConfig(flavour=flavour, capacity=500))
        self.to_vehicle = _Wire(GCS)
        self.to_gcs = _Wire((1, 1))
        self.t = 0.0
        self._step_wall_s = step_wall_s
        self._pause = (pause_at_s, pause_wall_s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def clock(self) -> float:
        return self.t

    def _run(self) -> None:
        paused = False
        for _ in range(200_000):  # bounded: 4000 s of vehicle time
            if self._stop.is_set():
                return
            if not paused and self.t >= self._pause[0]:
                paused = True
                self._stop.wait(self._pause[1])
            self.t += STEP_S
            out: list = []
            while True:
                try:
                    msg = self.to_vehicle.q.get_nowait()
                except queue.Empty:
                    break
                out += self.server.handle(msg, self.t)
            out += self.server.tick(self.t)
            for m in out:
                self.to_gcs.put(m)
            time.sleep(self._step_wall_s)

    def __enter__(self) -> _SteppedVehicle:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5.0)


class _QueueLink:
    """What a Session needs of a link, over the two wires."""

    source = GCS
    signed = False
    rejected = 0

    def __init__(self, vehicle: _SteppedVehicle) -> None:
        self._v = vehicle

    def send(self, msg) -> None:
        self._v.to_vehicle.put(msg)

    def recv(self, timeout_s: float):
        try:
            if timeout_s <= 0:
                return self._v.to_gcs.q.get_nowait()
            return self._v.to_gcs.q.get(timeout=timeout_s)
        except queue.Empty:
            return None


def _items(n: int) -> list[MissionItem]:
    return [MissionItem(i, Cmd.NAV_WAYPOINT, x=450000000 + i, y=70000000 - i) for i in range(n)]


def _target(flavour: str) -> Target:
    autopilot = (
        mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA if flavour == "ardupilot" else mavlink.MAV_AUTOPILOT_PX4
    )
    return Target(1, 1, autopilot, mavlink.MAV_TYPE_GROUND_ROVER)


def _upload(flavour: str, *, on_vehicle_clock: bool, pause_wall_s: float, stall_s: float = 30.0):
    with _SteppedVehicle(flavour, 0.002, pause_at_s=0.3, pause_wall_s=pause_wall_s) as v:
        client = MissionClient(
            _QueueLink(v),  # type: ignore[arg-type]
            _target(flavour),
            timeout_s=1.0,
            progress=False,
            clock=v.clock if on_vehicle_clock else None,
            stall_s=stall_s,
        )
        items = _items(60)
        stats = client.upload(items)
        return v, items, stats


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_a_descheduled_simulator_fails_a_wall_clock_upload(flavour):
    """The control: the failure a busy machine caused (issue 15)."""
    with pytest.raises(TransferError, match="no answer"):
        _upload(flavour, on_vehicle_clock=False, pause_wall_s=2.0)


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_on_the_vehicle_clock_the_same_pause_costs_nothing(flavour):
    v, items, stats = _upload(flavour, on_vehicle_clock=True, pause_wall_s=2.0)
    held = v.server.items()
    if flavour == "ardupilot":
        held = held[1:]  # seq 0 is the vehicle's home
        items = items[1:]
    assert [i.wire() for i in held] == [i.wire() for i in items]
    # Round trips were measured in vehicle time (one or two 20 ms steps), not in wall time.
    assert stats.srtt_s is not None and stats.srtt_s <= 3 * STEP_S
    # Measured in vehicle time too: a transfer of 60 requests, not the 2 s pause.
    assert stats.duration_s < 2.0


def test_a_stopped_vehicle_clock_fails_within_the_stall_bound():
    """A simulator that stops for good: no vehicle timeout would ever fire, the stall does."""
    t0 = time.monotonic()
    with pytest.raises(TransferError, match="clock of .* stopped"):
        _upload("ardupilot", on_vehicle_clock=True, pause_wall_s=60.0, stall_s=1.0)
    assert time.monotonic() - t0 < 30.0
