"""MAVSDK's autopilot side (``MissionRawServer``, the native ``mavsdk`` binding) as a test peer.

A real third-party implementation of the vehicle's half of the mission protocol (MAVSDK's C++
core, used on companion computers). :class:`MavsdkVehicle` runs it in a child process (this
file run as a script), so the native library's threads, logs and teardown stay out of the test
process, and stopping the child is a vehicle that stops answering mid-transfer.

The child listens on ``udpin://127.0.0.1:PORT`` as system 1, component 1 (autopilot) and prints
one JSON object per line on stdout: ``ready`` (port, MAVSDK version), ``mission`` (each result
of MissionRawServer's incoming-mission subscription, with every item field) and ``log`` (MAVSDK's
own log lines, silenced on stderr). It exits when its stdin closes or after ``--lifetime`` s.
"""

from __future__ import annotations

import json
import queue
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

ITEM_FIELDS = (
    "seq",
    "frame",
    "command",
    "current",
    "autocontinue",
    "param1",
    "param2",
    "param3",
    "param4",
    "x",
    "y",
    "z",
    "mission_type",
)


@dataclass
class Event:
    t: float  # time.monotonic() in the test process when the line arrived
    data: dict[str, Any]


class MavsdkVehicle:
    """The child process and the events it reports; a context manager that always stops it."""

    def __init__(self, lifetime_s: float = 120.0, start_timeout_s: float = 20.0) -> None:
        self.events: queue.Queue[Event] = queue.Queue()
        self.log: list[Event] = []
        self.missions: list[Event] = []
        self._proc = subprocess.Popen(
            [sys.executable, __file__, "--lifetime", str(lifetime_s)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.stderr: list[str] = []  # kept for the error message if the child fails
        self._readers = [
            threading.Thread(target=self._read, name="mavsdk-vehicle", daemon=True),
            threading.Thread(target=self._read_stderr, name="mavsdk-stderr", daemon=True),
        ]
        for r in self._readers:
            r.start()
        try:
            ready = self._next("ready", start_timeout_s)
        except TimeoutError as exc:
            self.stop()
            raise TimeoutError(f"{exc}; stderr: {''.join(self.stderr[-20:])}") from None
        except BaseException:
            self.stop()
            raise
        self.port: int = int(ready["port"])
        self.version: str = ready["version"]

    @property
    def address(self) -> tuple[str, int]:
        return ("127.0.0.1", self.port)

    def _read(self) -> None:
        assert self._proc.stdout is not None
        for line in self._proc.stdout:
            try:
                data = json.loads(line)
            except ValueError:
                continue
            ev = Event(time.monotonic(), data)
            if data.get("event") == "log":
                self.log.append(ev)
            elif data.get("event") == "mission":
                self.missions.append(ev)
            self.events.put(ev)

    def _read_stderr(self) -> None:
        assert self._proc.stderr is not None
        for line in self._proc.stderr:
            self.stderr.append(line)

    def _next(self, kind: str, timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                ev = self.events.get(timeout=min(remaining, 0.1))
            except queue.Empty:
                if self._proc.poll() is not None and self.events.empty():
                    time.sleep(0.1)  # let the stderr reader finish
                    raise RuntimeError(
                        f"MAVSDK vehicle exited with {self._proc.returncode} (is the `mavsdk` "
                        f"test extra installed?): {''.join(self.stderr[-20:])}"
                    ) from None
                continue
            if ev.data.get("event") == kind:
                return ev.data
        raise TimeoutError(f"MAVSDK vehicle: no {kind!r} within {timeout_s:g} s")

    def wait_mission(self, timeout_s: float, result: str = "SUCCESS") -> Event:
        """The first incoming-mission report with ``result`` (a repeated MISSION_COUNT makes
        MAVSDK report BUSY for the repeat while the first transfer goes on)."""
        deadline = time.monotonic() + timeout_s
        while True:
            for ev in self.missions:
                if ev.data["result"] == result:
                    return ev
            if time.monotonic() >= deadline:
                got = [ev.data["result"] for ev in self.missions]
                raise TimeoutError(
                    f"MAVSDK vehicle: no {result} mission within {timeout_s:g} s {got}"
                )
            time.sleep(0.02)

    def heartbeat_timeouts(self) -> list[Event]:
        """MAVSDK's "Heartbeats from system 255 timed out" (it waits 3 s for one)."""
        return [ev for ev in self.log if "timed out" in ev.data["msg"]]

    def stop(self) -> None:
        """Stop the child (idempotent): close its stdin, then terminate, then kill."""
        proc = self._proc
        if proc.poll() is None:
            try:
                if proc.stdin is not None:
                    proc.stdin.close()
                proc.wait(timeout=3.0)
            except (OSError, subprocess.TimeoutExpired):
                proc.terminate()
                try:
                    proc.wait(timeout=3.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=3.0)
        for r in self._readers:
            r.join(timeout=3.0)
        for f in (proc.stdout, proc.stderr):
            if f is not None:
                f.close()

    def kill(self) -> None:
        """The vehicle stops answering at once (SIGKILL: no ACK, no goodbye)."""
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait(timeout=3.0)

    def __enter__(self) -> MavsdkVehicle:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


# ---------------------------------------------------------------------- the child process


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _child(lifetime_s: float) -> int:
    import mavsdk
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
    from mavsdk.plugins.mission_raw_server import MissionRawServer

    out_lock = threading.Lock()

    def emit(**data) -> None:
        with out_lock:
            sys.stdout.write(json.dumps(data) + "\n")
            sys.stdout.flush()

    def on_log(level, msg, file, line) -> bool:
        emit(event="log", level=level.name, msg=msg)
        return True  # True: MAVSDK prints nothing itself

    mavsdk.log_subscribe(on_log)
    config = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
    sdk = Mavsdk(config)
    try:
        for _ in range(10):  # another process may take the port between probe and bind
            port = _free_udp_port()
            if sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == ConnectionResult.SUCCESS:
                break
        else:
            emit(event="error", msg="no UDP port")
            return 1
        server = MissionRawServer(sdk.server_component())

        def on_mission(result, plan, _user) -> None:
            items = [{f: getattr(it, f) for f in ITEM_FIELDS} for it in plan.mission_items]
            emit(event="mission", result=result.name, items=items)

        server.subscribe_incoming_mission(on_mission)
        emit(event="ready", port=port, version=sdk.version())
        done = threading.Event()

        def watch_stdin() -> None:
            sys.stdin.read()  # returns when the parent closes it (or dies)
            done.set()

        threading.Thread(target=watch_stdin, daemon=True).start()
        done.wait(lifetime_s)
        return 0
    finally:
        sdk.destroy()
        config.destroy()


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lifetime", type=float, default=120.0, help="exit after this many s")
    sys.exit(_child(ap.parse_args().lifetime))
