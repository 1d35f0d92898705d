"""The simulated weed camera: sees the TRUE weeds in its footprint and reports them on CAN.

The footprint is ``width_m`` across by ``length_m`` along track, centred ``offset_m`` ahead of
the tool centre (the robot's ``camera_*`` parameters). Every ``period_s`` of clock time the
camera takes an image from the true tool pose and, for each true weed inside the footprint,
sends one :class:`~link.can.protocol.CameraDetection` with the weed's offsets from the tool
centre plus Gaussian noise of ``noise_m`` per axis.

Detection probability: each time a weed comes into view (a *pass*: from entering the
footprint to leaving it), one seeded draw decides whether the camera detects it on this pass
(probability ``p_detect``); a detected weed is reported in every image of the pass, a missed
one in none (a weed hidden under leaves stays hidden while the robot drives over it). So
``p_detect`` is the share of weeds in view that are seen, as a vision system is specified.
Confidence is drawn uniformly from [0.6, 1]. All draws come from one ``random.Random(seed)``
in a fixed order, so a run repeats exactly.

Plain inputs only (``link`` knows no planner): ``truth_pose`` gives the true antenna pose,
``weed_truth`` the true weed positions by plan index.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from link.can.protocol import CameraDetection, ToolMessage

Pose2 = tuple[float, float, float]


@dataclass(frozen=True)
class CameraModel:
    width_m: float = 1.2
    length_m: float = 0.6
    offset_m: float = 0.7  # footprint centre ahead of the tool centre
    period_s: float = 0.1  # one image every this much clock time
    p_detect: float = 0.98  # share of the weeds in view detected on a pass
    noise_m: float = 0.02  # 1-sigma position error per axis
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.width_m > 0 and self.length_m > 0 and self.period_s > 0):
            raise ValueError("camera footprint and period must be positive")
        if not 0.0 <= self.p_detect <= 1.0:
            raise ValueError(f"camera detection probability must be in [0, 1], got {self.p_detect}")
        if not 0.0 <= self.noise_m <= 0.255:
            raise ValueError(f"camera noise must be in [0, 0.255] m, got {self.noise_m}")


class CameraSim:
    """Polled by the simulator's step; sends through ``send`` (the tool's adapter)."""

    def __init__(
        self,
        model: CameraModel,
        send: Callable[[ToolMessage], None],
        truth_pose: Callable[[float], Pose2],
        weed_truth: Mapping[int, tuple[float, float]],
        clock: Callable[[], float],
        antenna_to_tool_m: float = 0.0,
    ) -> None:
        self.model = model
        self._send = send
        self._truth_pose = truth_pose
        self._clock = clock
        self._a2t = antenna_to_tool_m
        self._index = np.array(sorted(weed_truth), dtype=int)
        self._xy = np.array([weed_truth[i] for i in self._index], dtype=float).reshape(-1, 2)
        self._tree = cKDTree(self._xy) if len(self._xy) else None
        self._rng = random.Random(model.seed)
        self._next = clock()
        self._frame = 0
        self._in_view: dict[int, bool] = {}  # weed -> detected on this pass
        self.images = 0
        self.sent = 0
        self.passes = 0  # weeds that came into view (counted per pass)
        self.detected_passes = 0

    def poll(self) -> None:
        now = self._clock()
        if now + 1e-9 < self._next:
            return
        self._next = max(self._next + self.model.period_s, now)
        self._image(now)

    def _image(self, now: float) -> None:
        m = self.model
        x, y, yaw = self._truth_pose(now)
        c, s = math.cos(yaw), math.sin(yaw)
        tx, ty = x + self._a2t * c, y + self._a2t * s
        fx, fy = tx + m.offset_m * c, ty + m.offset_m * s
        self.images += 1
        self._frame = (self._frame + 1) % 256
        view: dict[int, bool] = {}
        if self._tree is not None:
            near = self._tree.query_ball_point((fx, fy), math.hypot(m.length_m, m.width_m) / 2)
            for k in sorted(near):
                dx, dy = self._xy[k, 0] - fx, self._xy[k, 1] - fy
                along, lat = dx * c + dy * s, -dx * s + dy * c
                if abs(along) > m.length_m / 2 or abs(lat) > m.width_m / 2:
                    continue
                w = int(self._index[k])
                if w in self._in_view:
                    seen = self._in_view[w]
                else:  # a new pass: one draw
                    seen = self._rng.random() < m.p_detect
                    self.passes += 1
                    self.detected_passes += int(seen)
                view[w] = seen
                if not seen:
                    continue
                na, nl = self._rng.gauss(0.0, m.noise_m), self._rng.gauss(0.0, m.noise_m)
                conf = 0.6 + 0.4 * self._rng.random()
                det = CameraDetection(
                    self._frame,
                    round(along + m.offset_m + na, 3),
                    round(lat + nl, 3),
                    round(conf / 0.005) * 0.005,
                    round(m.noise_m, 3),
                )
                self._send(det)
                self.sent += 1
        self._in_view = view

    def summary(self) -> dict:
        return {
            "images": self.images,
            "detections_sent": self.sent,
            "passes": self.passes,
            "detected_passes": self.detected_passes,
        }


class ToolWithCamera:
    """The tool as the simulator host sees it, with the camera polled on each tool turn.

    Everything else (fetch, frames_received, frames_delivered, counts, close, ...) is the
    tool's; the camera's frames go through the tool's adapter and count in its figures."""

    def __init__(self, tool, camera: CameraSim) -> None:
        self._tool = tool
        self.camera = camera

    def poll(self, rx_limit: int | None = None) -> None:
        if rx_limit is None:
            self._tool.poll()
        else:
            self._tool.poll(rx_limit=rx_limit)
        self.camera.poll()

    def __getattr__(self, name: str):
        return getattr(self._tool, name)
