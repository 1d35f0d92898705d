"""Are robots driving at the same time ever too close? The fleet's independent check.

Each robot is a *timed track*: its GNSS antenna's position at a sorted list of times,
moving linearly between them (a plan sampled every 0.05 m, timed by
:func:`planner.fleet.timing.sample_times`; or a simulator's logged truth). Before its first
time a robot stands at its first position, after its last it stays parked at its last. The
closest approach of two tracks is computed exactly for that motion: on every interval
between consecutive times of either track both move linearly, so their distance is the
norm of a linear function, minimised in closed form. Nothing here trusts the split that
made the plans: any two tracks can be judged (docs/fleet.md, "Safe together").

Footprints: the robot configuration has no body outline, only the tool footprint
(``tool_length_m`` along by ``tool_width_m`` across, centred ``antenna_to_tool_m`` ahead of
the antenna). A robot is modelled as the disk around its antenna that holds that footprint
(:func:`footprint_radius`), or a larger disk given by the user; the antenna separation must
exceed two such radii, and the report gives the clearance left between the disks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner.params import RobotParams

DEFAULT_SEPARATION_M = 3.0


@dataclass(frozen=True)
class Track:
    """Antenna positions (N, 2) at times (N,) seconds, times non-decreasing."""

    t: np.ndarray
    xy: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        xy = np.asarray(self.xy, dtype=float)
        if t.ndim != 1 or xy.shape != (len(t), 2) or len(t) == 0:
            raise ValueError(
                f"a track needs N times and N x 2 positions, got {t.shape}, {xy.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(xy))):
            raise ValueError("a track's times and positions must be finite")
        if np.any(np.diff(t) < 0):
            raise ValueError("a track's times must not decrease")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "xy", xy)

    def at(self, times: np.ndarray) -> np.ndarray:
        """Positions at ``times`` (parked before the first and after the last time)."""
        return np.stack(
            [np.interp(times, self.t, self.xy[:, 0]), np.interp(times, self.t, self.xy[:, 1])],
            axis=1,
        )


@dataclass(frozen=True)
class Approach:
    """The closest approach of two robots (indices into the tracks given)."""

    a: int
    b: int
    distance_m: float
    t_s: float
    xy_a: tuple[float, float]
    xy_b: tuple[float, float]


@dataclass(frozen=True)
class SeparationReport:
    separation_m: float
    footprint_radius_m: float
    closest: Approach | None  # None with fewer than two robots
    pairs: tuple[Approach, ...]  # every pair's closest approach

    @property
    def ok(self) -> bool:
        return self.closest is None or self.closest.distance_m >= self.separation_m

    @property
    def footprint_clearance_m(self) -> float | None:
        """Gap left between the two footprint disks at the closest approach."""
        if self.closest is None:
            return None
        return self.closest.distance_m - 2.0 * self.footprint_radius_m

    def as_dict(self) -> dict:
        def one(p: Approach) -> dict:
            return {
                "robots": [p.a + 1, p.b + 1],
                "distance_m": round(p.distance_m, 4),
                "t_s": round(p.t_s, 3),
                "xy": [[round(v, 3) for v in p.xy_a], [round(v, 3) for v in p.xy_b]],
            }

        clearance = self.footprint_clearance_m
        return {
            "ok": self.ok,
            "separation_m": self.separation_m,
            "footprint_radius_m": round(self.footprint_radius_m, 4),
            "closest": None if self.closest is None else one(self.closest),
            "footprint_clearance_m": None if clearance is None else round(clearance, 4),
            "pairs": [one(p) for p in self.pairs],
        }

    def summary(self) -> str:
        if self.closest is None:
            return "one robot: nothing to separate"
        c = self.closest
        verdict = "ok" if self.ok else "TOO CLOSE"
        return (
            f"closest approach {c.distance_m:.2f} m (robots {c.a + 1} and {c.b + 1} at "
            f"t = {c.t_s:.1f} s), separation {self.separation_m:g} m: {verdict}"
        )


def footprint_radius(robot: RobotParams) -> float:
    """Radius of the smallest antenna-centred disk holding the tool footprint."""
    along = abs(robot.antenna_to_tool_m) + robot.tool_length_m / 2.0
    return math.hypot(along, robot.tool_width_m / 2.0)


def check_separation_value(separation_m: float, footprint_radius_m: float) -> str:
    """Why a separation cannot be used ('' when it can): two footprints must fit apart."""
    if not (math.isfinite(separation_m) and separation_m > 0):
        return f"the separation must be a positive distance, got {separation_m!r}"
    if not (math.isfinite(footprint_radius_m) and footprint_radius_m >= 0):
        return f"the footprint radius must be >= 0, got {footprint_radius_m!r}"
    if separation_m <= 2.0 * footprint_radius_m:
        return (
            f"a separation of {separation_m:g} m between antennas lets two footprints of "
            f"radius {footprint_radius_m:.3g} m touch; it must exceed {2 * footprint_radius_m:.3g} m"
        )
    return ""


def antenna_xy(poses: np.ndarray, antenna_to_tool_m: float) -> np.ndarray:
    """The antenna's positions for path poses of the tool centre (``antenna_to_tool_m``
    ahead of the antenna, along the body's yaw)."""
    poses = np.asarray(poses, dtype=float)
    yaw = poses[:, 2]
    return poses[:, :2] - antenna_to_tool_m * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)


def closest_pair(a: Track, b: Track) -> tuple[float, float, np.ndarray, np.ndarray]:
    """(distance, time, position of a, position of b) at the closest approach, exact for
    linear motion between the tracks' times (and parking outside them)."""
    times = np.union1d(a.t, b.t)
    pa, pb = a.at(times), b.at(times)
    d = pb - pa
    if len(times) == 1:
        return float(np.hypot(*d[0])), float(times[0]), pa[0], pb[0]
    d0, d1 = d[:-1], d[1:]
    dv = d1 - d0
    vv = np.einsum("ij,ij->i", dv, dv)
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = np.where(vv > 0, -np.einsum("ij,ij->i", d0, dv) / vv, 0.0)
    tau = np.clip(tau, 0.0, 1.0)
    closest = d0 + tau[:, None] * dv
    dist = np.hypot(closest[:, 0], closest[:, 1])
    k = int(np.argmin(dist))
    t = float(times[k] + tau[k] * (times[k + 1] - times[k]))
    return float(dist[k]), t, a.at(np.array([t]))[0], b.at(np.array([t]))[0]


def check_tracks(
    tracks: Sequence[Track], separation_m: float, footprint_radius_m: float
) -> SeparationReport:
    """Every pair's closest approach, and whether all stay ``separation_m`` apart."""
    pairs = []
    for i in range(len(tracks)):
        for j in range(i + 1, len(tracks)):
            dist, t, pa, pb = closest_pair(tracks[i], tracks[j])
            pairs.append(Approach(i, j, dist, t, tuple(map(float, pa)), tuple(map(float, pb))))
    closest = min(pairs, key=lambda p: p.distance_m) if pairs else None
    return SeparationReport(separation_m, footprint_radius_m, closest, tuple(pairs))
