"""The link a mission-transfer worker thread uses while the loop owns the socket.

:class:`QueueLink` is what :class:`~link.mavlink.mission_client.MissionClient` needs of a link:
``recv`` reads what the loop's thread feeds it, ``send`` queues for the loop to send, so only
the loop's thread ever touches the socket (mission/run/loop.py).

When the simulator runs in lockstep (mission/run/lockstep.py) a transfer's timing is the
vehicle's: the worker's :class:`~link.mavlink.transfer.Session` reads the vehicle clock for its
timeouts (mission/run/uploads.py), and ``settle`` makes the loop wait (bounded), after feeding
the worker, until the worker has taken everything and waits again, so its answers leave in the
same vehicle step on any machine. That wait is bounded only as a safety net (5 s of wall,
``SETTLE_WALL_S``): a worker held off the CPU on a busy machine must still answer in its step,
or the round trips it measures on the vehicle clock grow with the load. A worker that waits on
something other than the link (the loop taking up a segment) says so with ``parked()``.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, Protocol

SETTLE_WALL_S = 5.0  # the longest the loop waits for the worker to take up a step (safety net)


class VehicleLink(Protocol):
    """What the loop and a mission client need of a MAVLink link (link.mavlink.MavLink)."""

    def send(self, msg: Any) -> None: ...

    def recv(self, timeout_s: float) -> Any: ...

    @property
    def source(self) -> tuple[int, int]: ...

    @property
    def signed(self) -> bool: ...

    @property
    def rejected(self) -> int: ...


class QueueLink:
    """A :class:`VehicleLink` for the worker: its I/O goes through queues, the ids and the
    signing state are the real link's."""

    def __init__(self, link: VehicleLink | None) -> None:
        self._link = link
        self.inbox: queue.Queue = queue.Queue()
        self.outbox: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._put = 0  # messages fed
        self._got = 0  # messages taken by the worker
        self._idle_at = -1  # _got when the worker last began to wait on an empty inbox
        self._waiting = threading.Event()
        self._parked = threading.Event()
        self._fed = False

    @property
    def source(self) -> tuple[int, int]:
        assert self._link is not None
        return self._link.source

    @property
    def signed(self) -> bool:
        return self._link is not None and self._link.signed

    @property
    def rejected(self) -> int:
        return self._link.rejected if self._link is not None else 0

    # -- the loop's side -----------------------------------------------------------------

    def started(self) -> None:
        """A worker starts: the next settle waits for its first messages too."""
        self._fed = True

    def feed(self, msg) -> None:
        with self._lock:
            self._put += 1
            self._fed = True
        self.inbox.put(msg)

    def drain_inbox(self) -> None:
        while not self.inbox.empty():
            try:
                self.inbox.get_nowait()
            except queue.Empty:
                break
            with self._lock:
                self._got += 1

    def settle(self, wall_s: float, done: Callable[[], bool] = lambda: False) -> None:
        """Wait (at most ``wall_s``) until the worker took all it was fed and waits again,
        or has ended (``done()``)."""
        if not self._fed:
            return
        self._fed = False
        end = time.monotonic() + wall_s
        while time.monotonic() < end and not done():
            if self._parked.is_set():
                return
            with self._lock:
                if self._waiting.is_set() and self._idle_at == self._put:
                    return
            time.sleep(0.0001)

    # -- the worker's side ---------------------------------------------------------------

    def send(self, msg) -> None:
        self.outbox.put(msg)

    @contextlib.contextmanager
    def parked(self) -> Iterator[None]:
        """The worker waits on the loop, not on the link: ``settle`` must not wait for it."""
        self._parked.set()
        try:
            yield
        finally:
            self._parked.clear()

    def _take(self, timeout_s: float):
        try:
            msg = self.inbox.get(timeout=timeout_s) if timeout_s > 0 else self.inbox.get_nowait()
        except queue.Empty:
            return None
        with self._lock:
            self._got += 1
        return msg

    def recv(self, timeout_s: float):
        msg = self._take(0.0)
        if msg is not None:
            return msg
        with self._lock:
            self._idle_at = self._got
            self._waiting.set()
        try:
            return self._take(max(timeout_s, 0.0))
        finally:
            self._waiting.clear()
