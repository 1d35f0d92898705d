"""Several simulated rovers side by side (`mission sim --robots K`): the port scheme, each
rover's system id, and the true track each one records for the closest-approach report.

Each rover is its own simulator process (its own clock, lockstep and tool); nothing here
knows plans. Robot k (1-based) gets MAVLink system id k and, for every link the single
simulator would open on port P, port P + PORT_STRIDE x (k - 1); port 0 stays 0 (any free
port, read from the READY line). docs/sim.md, "A fleet".
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field

PORT_STRIDE = 10  # 14550, 14560, 14570, … (14551 / 14555 are other tools' habits)
TRACK_EVERY_S = 0.1  # simulated seconds between recorded true positions

_PORT = re.compile(r"^(?P<head>.*:)(?P<port>\d+)$")


def robot_device(dev: str, k: int) -> str:
    """The connection string ``dev`` (pymavlink ``udpin:HOST:PORT`` or a CAN spec
    ``slcan-server:HOST:PORT``) for robot ``k`` (1-based): the port shifted by
    PORT_STRIDE x (k - 1), port 0 unchanged; a device without a port (``virtual:tool``,
    ``socketcan:vcan0``) gets ``-k`` appended to its name so the rovers never share a bus."""
    if k < 1:
        raise ValueError(f"robot numbers start at 1, got {k}")
    m = _PORT.match(dev)
    if m is None:
        return dev if k == 1 else f"{dev}-{k}"
    port = int(m["port"])
    if port == 0:
        return dev
    shifted = port + PORT_STRIDE * (k - 1)
    if shifted > 65535:
        raise ValueError(f"{dev}: robot {k}'s port {shifted} is beyond 65535")
    return f"{m['head']}{shifted}"


@dataclass
class TrackRecorder:
    """The rover's true antenna position every ``every_s`` simulated seconds (an ``on_step``
    hook of :class:`link.sim.rover.RoverHost`), written as JSON ``{"t": [...], "xy": [...]}``."""

    every_s: float = TRACK_EVERY_S
    t: list[float] = field(default_factory=list)
    xy: list[tuple[float, float]] = field(default_factory=list)
    _next: float = -math.inf
    _last: tuple[float, tuple[float, float]] | None = None

    def __call__(self, rover) -> None:
        now = rover.clock.now()
        x, y, _ = rover.true_pose()
        if now >= self._next:
            self.t.append(round(now, 4))
            self.xy.append((round(x, 4), round(y, 4)))
            self._next = now + self.every_s
        else:  # keep the latest pose at the end of the list current
            self._last = (round(now, 4), (round(x, 4), round(y, 4)))

    def write(self, path: str) -> None:
        t, xy = list(self.t), list(self.xy)
        last = self._last
        if last is not None and (not t or last[0] > t[-1]):
            t.append(last[0])
            xy.append(last[1])
        tmp = f"{path}.tmp-{os.getpid()}"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump({"t": t, "xy": xy}, f)
        os.replace(tmp, path)
