"""A loopback UDP link emulator: loss, duplication, reordering, latency and a serial bottleneck.

The proxy listens on ``127.0.0.1`` for the ground side and forwards to the vehicle's UDP port;
whatever the vehicle answers goes back to the last ground address seen. Each direction has
its own :class:`LinkProfile`. Everything random comes from one seeded RNG, so a run can be
repeated; the thread stops after ``lifetime_s`` even if nobody calls :meth:`LossyProxy.stop`.
A ``tap`` sees every datagram as it arrives (tests count HEARTBEATs, or drop chosen messages).

Bandwidth models a telemetry radio's serial side: a datagram of ``n`` bytes occupies the link
for ``n * 10 / baud`` seconds (8N1: ten bits per byte) and datagrams queue behind each other;
latency is added after serialisation. Packets that would wait longer than ``queue_limit_s``
are dropped, as a radio's full buffer would.
"""

from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class LinkProfile:
    loss: float = 0.0  # probability a datagram is lost
    duplicate: float = 0.0  # probability a datagram is delivered twice
    reorder: float = 0.0  # probability a datagram is held back by up to reorder_delay_s
    reorder_delay_s: float = 0.02
    latency_s: float = 0.0  # one-way, after serialisation
    jitter_s: float = 0.0  # uniform extra delay in [0, jitter_s]
    baud: int | None = None  # serial bottleneck; None = unlimited
    queue_limit_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {v}")
        if self.baud is not None and self.baud <= 0:
            raise ValueError("baud must be positive")

    def airtime_s(self, nbytes: int) -> float:
        return 0.0 if self.baud is None else nbytes * 10.0 / self.baud


@dataclass
class DirectionStats:
    received: int = 0
    delivered: int = 0
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    overflowed: int = 0
    tapped: int = 0  # dropped by the tap
    bytes: int = 0


@dataclass
class ProxyStats:
    up: DirectionStats = field(default_factory=DirectionStats)  # ground -> vehicle
    down: DirectionStats = field(default_factory=DirectionStats)  # vehicle -> ground


class LossyProxy:
    """UDP proxy between a ground station (``address``) and a vehicle at ``upstream``."""

    def __init__(
        self,
        upstream: tuple[str, int],
        *,
        up: LinkProfile | None = None,
        down: LinkProfile | None = None,
        seed: int = 0,
        listen: tuple[str, int] = ("127.0.0.1", 0),
        lifetime_s: float = 120.0,
        tap: Callable[[str, bytes], bool | None] | None = None,
    ) -> None:
        """``tap(direction, datagram)`` ("up" = ground to vehicle) is called in the proxy's
        thread for every datagram received, before loss; returning False drops it."""
        self.upstream = upstream
        self._tap = tap
        self.profiles = {"up": up or LinkProfile(), "down": down or LinkProfile()}
        self.stats = ProxyStats()
        self._rng = random.Random(seed)
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind(listen)
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back.bind((listen[0], 0))
        self._ground: tuple[str, int] | None = None
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._free_at = {"up": 0.0, "down": 0.0}
        self._counter = 0
        self._deadline = time.monotonic() + lifetime_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lossy-proxy", daemon=True)

    @property
    def port(self) -> int:
        return self._front.getsockname()[1]

    @property
    def address(self) -> str:
        """Connection string for the ground side."""
        return f"udpout:127.0.0.1:{self.port}"

    def start(self) -> LossyProxy:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._front.close()
        self._back.close()

    def __enter__(self) -> LossyProxy:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ internals

    def _stats(self, direction: str) -> DirectionStats:
        return self.stats.up if direction == "up" else self.stats.down

    def _schedule(self, direction: str, data: bytes, now: float) -> None:
        p = self.profiles[direction]
        st = self._stats(direction)
        st.received += 1
        st.bytes += len(data)
        if self._tap is not None and self._tap(direction, data) is False:
            st.tapped += 1
            return
        rng = self._rng
        copies = 2 if rng.random() < p.duplicate else 1
        if copies == 2:
            st.duplicated += 1
        for _ in range(copies):
            start = max(now, self._free_at[direction])
            if start - now > p.queue_limit_s:
                st.overflowed += 1
                continue
            done = start + p.airtime_s(len(data))
            self._free_at[direction] = done  # a lost packet still used the air
            if rng.random() < p.loss:
                st.lost += 1
                continue
            at = done + p.latency_s + (rng.uniform(0.0, p.jitter_s) if p.jitter_s else 0.0)
            if p.reorder and rng.random() < p.reorder:
                st.reordered += 1
                at += rng.uniform(0.0, p.reorder_delay_s)
            self._counter += 1
            heapq.heappush(self._queue, (at, self._counter, direction, data))

    def _deliver_due(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, direction, data = heapq.heappop(self._queue)
            try:
                if direction == "up":
                    self._back.sendto(data, self.upstream)
                elif self._ground is not None:
                    self._front.sendto(data, self._ground)
                else:
                    continue
                self._stats(direction).delivered += 1
            except OSError:
                pass  # nobody listening (yet); UDP would drop it too

    def _run(self) -> None:
        socks = [self._front, self._back]
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= self._deadline:
                break
            wait = 0.01
            if self._queue:
                wait = min(wait, max(self._queue[0][0] - now, 0.0))
            try:
                ready, _, _ = select.select(socks, [], [], wait)
            except (OSError, ValueError):
                break
            now = time.monotonic()
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self._front:
                    self._ground = addr
                    self._schedule("up", data, now)
                else:
                    self._schedule("down", data, now)
            self._deliver_due(time.monotonic())
