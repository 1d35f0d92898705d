"""When to trigger the tool: which planned weed is under it, and its offsets.

The tool works on one weed at a time: from actuation until ``extraction_time_s`` later the
weed must stay inside the footprint (``length_m`` along track by ``width_m`` across, centred
on the tool centre) while the rover keeps driving. So a weed can be started only inside a
*window*: from when its whole extraction fits in the footprint to when it no longer does.

:class:`TriggerScheduler` decides, at each loop step, from the estimated tool poses at the
start, middle and end of an extraction that would begin after the link latency:

- a weed is *feasible* when its estimated offsets at all three instants lie inside the
  footprint shrunk by ``margin_m`` along track (the lateral edge is the footprint's: the
  plan already brought the path within r_i of the weed);
- the feasible weed whose window closes first is fired at the earliest of: the middle of
  its extraction within ``lead_m`` of the weed (the lead leaves room for a re-send within the
  window); the last step before its window closes; when the next weed needs the tool soon
  (weeds close together), the moment that leaves both equally far from their window edges;
- each weed is fired at most once (one trigger per weed).

For a tool that times the actuation itself from the trigger's along-track distance (its
odometer, see link/can/tool_sim.py), :meth:`TriggerScheduler.ahead` instead picks every weed
that will pass under the tool within a look-ahead distance, with the distance the tool has
still to travel until the weed is under its centre and the lateral offset it will have then.
No moment matters there, so no latency or loop jitter turns into a position error, and the
look-ahead leaves time for re-sends before the weed arrives.

Everything is geometry on numbers: no clock, no link. Weeds are found with a k-d tree.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

Pose3 = tuple[float, float, float]


@dataclass(frozen=True)
class ToolReach:
    width_m: float  # across track
    length_m: float  # along track
    extraction_time_s: float = 0.2
    margin_m: float = 0.03  # kept clear of the along-track edges (estimate error)

    def __post_init__(self) -> None:
        if not (self.width_m > 0 and self.length_m > 0):
            raise ValueError("tool footprint must have a positive size")
        if self.extraction_time_s < 0 or self.margin_m < 0:
            raise ValueError("extraction time and margin must be >= 0")

    @property
    def half_length(self) -> float:
        return max(self.length_m / 2.0 - self.margin_m, 0.0)

    @property
    def half_width(self) -> float:
        return self.width_m / 2.0


def offsets(tool_pose: Pose3, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(along, lateral) of points from the tool centre: + ahead, + left of the heading."""
    x, y, yaw = tool_pose
    d = np.asarray(xy, dtype=float).reshape(-1, 2) - (x, y)
    c, s = math.cos(yaw), math.sin(yaw)
    return d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c


@dataclass(frozen=True)
class Fire:
    """Trigger weed ``index`` now; offsets are estimated at the start of the extraction."""

    index: int
    along_m: float
    lateral_m: float
    reason: str  # "centred" | "last chance" | "queued" | "stopped" | "ahead"


class TriggerScheduler:
    """Tracks which weeds were fired and picks the next one (see the module docstring)."""

    def __init__(self, weeds_xy: np.ndarray, reach: ToolReach) -> None:
        self.xy = np.asarray(weeds_xy, dtype=float).reshape(-1, 2)
        self.reach = reach
        self.fired = np.zeros(len(self.xy), dtype=bool)
        # held: not to be triggered until released (an area target the camera has not seen
        # yet, mission/run/detections.py)
        self.held = np.zeros(len(self.xy), dtype=bool)
        self._tree = cKDTree(self.xy) if len(self.xy) else None

    def mark_fired(self, index: int) -> None:
        self.fired[index] = True

    def move(self, index: int, xy: tuple[float, float]) -> None:
        """A weed's position estimate changed (a camera detection): trigger on the new one,
        and release it if it was held."""
        self.xy[index] = xy
        self.held[index] = False
        self._tree = cKDTree(self.xy)

    def hold(self, index: int, xy: tuple[float, float]) -> None:
        """The camera took its detections for another weed: back to ``xy`` (the fix), held
        until seen again."""
        self.xy[index] = xy
        self.held[index] = True
        self._tree = cKDTree(self.xy)

    def candidates_all(self, xy: tuple[float, float], radius: float) -> np.ndarray:
        """Indices of all weeds within ``radius`` of ``xy``, fired or not."""
        if self._tree is None:
            return np.zeros(0, dtype=int)
        return np.asarray(self._tree.query_ball_point(xy, radius), dtype=int)

    def candidates(self, tool_xy: tuple[float, float], radius: float) -> np.ndarray:
        """Indices of weeds not yet fired within ``radius`` of ``tool_xy``."""
        if self._tree is None:
            return np.zeros(0, dtype=int)
        idx = np.asarray(self._tree.query_ball_point(tool_xy, radius), dtype=int)
        return idx[~self.fired[idx] & ~self.held[idx]] if len(idx) else idx

    def choose(
        self,
        pose_at: Callable[[float], Pose3],
        t_start: float,
        *,
        lead_m: float = 0.0,
        step_s: float = 0.01,
        gap_s: float = 0.0,
    ) -> Fire | None:
        """The weed to trigger now, if any.

        ``pose_at(t)``: estimated tool-centre pose at time ``t``; ``t_start``: when an
        extraction triggered now would begin (now + latency); ``step_s``: time to the next
        decision (a weed that would be lost by then is fired now); ``gap_s``: dead time
        between one extraction's end and the next one's start (result and trigger transit).
        """
        r = self.reach
        T = r.extraction_time_s
        p0, pm, p1 = pose_at(t_start), pose_at(t_start + T / 2), pose_at(t_start + T)
        horizon = max(T, step_s)
        p_h = p1 if T >= step_s else pose_at(t_start + horizon)
        speed = math.hypot(p_h[0] - p0[0], p_h[1] - p0[1]) / horizon
        reach_ahead = r.length_m / 2 + speed * (2 * T + gap_s + step_s) + lead_m
        idx = self.candidates((pm[0], pm[1]), math.hypot(reach_ahead, r.half_width) + 0.05)
        if len(idx) == 0:
            return None
        pts = self.xy[idx]
        a0, l0 = offsets(p0, pts)
        am, lm = offsets(pm, pts)
        a1, l1 = offsets(p1, pts)
        hl, hw = r.half_length, r.half_width
        inside = (
            (np.abs(a0) <= hl)
            & (np.abs(l0) <= hw)
            & (np.abs(am) <= hl)
            & (np.abs(lm) <= hw)
            & (np.abs(a1) <= hl)
            & (np.abs(l1) <= hw)
        )
        if not inside.any():
            return None
        k = np.flatnonzero(inside)
        j = int(k[np.argmin(a1[k])])  # earliest exit first: its window closes soonest
        if speed < 1e-3:
            return Fire(int(idx[j]), float(a0[j]), float(l0[j]), "stopped")
        # Fire j at the first of: its centred moment; the last step before its window
        # closes; the latest start that still leaves the next weed room for its own.
        wait = {
            "centred": max(am[j] - lead_m, 0.0) / speed,
            "last chance": (a1[j] + hl) / speed - step_s,
        }
        others = np.abs(l0) <= hw
        others[j] = False
        need = (a1[others] + hl) / speed - T - gap_s  # j's latest start for each other weed
        need = need[need >= 0.0]  # a weed that cannot fit after j anyway does not hold j up
        if len(need):
            # split the slack: j has been startable for `since`, the next weed still has
            # `need` to spare; firing when the two meet leaves both equally far from an edge
            since = max(hl - a0[j], 0.0) / speed
            wait["queued"] = 0.5 * (float(need.min()) - since)
        reason = min(wait, key=wait.get)
        if wait[reason] > 0.5 * step_s:
            return None
        return Fire(int(idx[j]), float(a0[j]), float(l0[j]), reason)

    def to_centre(
        self, pose_at: Callable[[float], Pose3], t_arrive: float, speed: float, index: int
    ) -> tuple[float, float]:
        """(distance the tool travels from ``t_arrive`` until weed ``index`` is under its
        centre, the weed's lateral offset then), on the predicted track: what a trigger (or
        a refresh of one) sent now carries."""
        p0 = pose_at(t_arrive)
        a0, l0 = offsets(p0, self.xy[index][None, :])
        return self._to_centre(pose_at, t_arrive, speed, index, a0[0], l0[0])

    def _to_centre(
        self,
        pose_at: Callable[[float], Pose3],
        t_arrive: float,
        speed: float,
        index: int,
        along0: float,
        lateral0: float,
    ) -> tuple[float, float]:
        along, lat = float(along0), float(lateral0)
        if speed > 1e-3:
            t = t_arrive + along / speed  # when the weed is under the centre, iterated
            for _ in range(3):
                a, lat_a = offsets(pose_at(t), self.xy[index][None, :])
                t += float(a[0]) / speed
                lat = float(lat_a[0])
            along = speed * (t - t_arrive)
        return along, lat

    def ahead(
        self,
        pose_at: Callable[[float], Pose3],
        t_arrive: float,
        speed: float,
        ahead_m: float,
    ) -> list[Fire]:
        """Weeds to trigger now for a distance-triggered tool, nearest first.

        ``t_arrive``: when a trigger sent now reaches the tool; ``speed``: the estimated
        speed (m/s); ``ahead_m``: how far ahead of the footprint's front edge a weed may be.
        A weed qualifies when it lies between the footprint's rear edge and ``ahead_m``
        beyond its front edge and, on the predicted track, passes the tool centre within the
        footprint's half width, unless it is already so far past the centre that an
        extraction started on arrival would carry it out of the footprint (less
        ``margin_m``): a trigger that cannot succeed would spend the weed's one trigger, and
        a later pass of the path may still reach it. ``Fire.along_m`` is the distance the
        tool travels (from ``t_arrive``) until the weed is under its centre,
        ``Fire.lateral_m`` the weed's lateral offset then; both from the estimate, so a
        curving track is accounted for.
        """
        r = self.reach
        half = r.length_m / 2.0
        p0 = pose_at(t_arrive)
        idx = self.candidates((p0[0], p0[1]), math.hypot(half + ahead_m, r.half_width) + 0.05)
        if len(idx) == 0:
            return []
        a0, l0 = offsets(p0, self.xy[idx])
        # the latest start: the weed must still be inside when the extraction ends
        too_late = -half + r.margin_m + max(speed, 0.0) * r.extraction_time_s
        out: list[Fire] = []
        for k in np.flatnonzero((a0 >= -half) & (a0 <= half + ahead_m)):
            along, lat = self._to_centre(pose_at, t_arrive, speed, int(idx[k]), a0[k], l0[k])
            if abs(lat) <= r.half_width and along >= too_late:
                out.append(Fire(int(idx[k]), along, lat, "ahead"))
        out.sort(key=lambda f: f.along_m)
        return out
