"""The field cut into strips, one per robot, and the zones that keep neighbours apart.

The strips run across one axis ``u`` of the plan frame (x when the field's bounding box is
wider than tall, else y), cut at the *seams* c_1 < ... < c_{K-1}. Robot k covers the weeds
of its strip in up to three phases (docs/fleet.md, "The split"):

* **W** (not robot 1): the weeds within ``z`` of its west seam, first;
* **C**: the core of its strip;
* **E** (not robot K): the weeds within ``w`` of its east seam, last.

Each phase's path is confined to a region of the field (the phase's planning field, so the
pipeline's field-edge clearance and the validator keep it there):

* W: from ``e`` beyond the west seam to the east band's edge,
* C: from ``z`` inside the west seam to the east band's edge,
* E: from ``z`` inside the west seam to ``e`` beyond the east seam,

with ``e`` the overhang a path may need past a seam to reach a weed at it and
``w = z = separation + margin + e``. Then, whatever the timing, a robot in its C or E phase
is at least ``separation + margin`` from its east neighbour's C or E phase and from its west
neighbour's W, C and E phases... except for one pair: the west robot's E phase and the east
robot's W phase share the seam. Those are separated in time: each robot does its W phase
first and the neighbour its E phase last, and the fleet check asks for a timing slack
between the two (:mod:`planner.fleet.plan`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Point, Polygon, box
from shapely.geometry.base import BaseGeometry

PHASES = ("W", "C", "E")


@dataclass(frozen=True)
class Strips:
    axis: int  # 0: strips across x (seams x = c), 1: across y
    lo: float  # the field's extent along the axis
    hi: float
    seams: tuple[float, ...]  # K - 1 increasing positions
    band_m: float  # w = z
    overhang_m: float  # e

    @property
    def robots(self) -> int:
        return len(self.seams) + 1

    def bounds(self, k: int) -> tuple[float, float]:
        """The strip of robot k (0-based) along the axis."""
        edges = (self.lo, *self.seams, self.hi)
        return edges[k], edges[k + 1]

    def owner(self, u: np.ndarray) -> np.ndarray:
        """Robot (0-based) whose strip holds each axis coordinate (seams belong west)."""
        return np.searchsorted(np.asarray(self.seams), u, side="left")

    def zone(self, k: int, u: np.ndarray) -> np.ndarray:
        """Phase name of each of robot k's weeds (axis coordinates ``u``)."""
        a, b = self.bounds(k)
        out = np.full(len(u), "C", dtype="<U1")
        if k > 0:
            out[u <= a + self.band_m] = "W"
        if k < self.robots - 1:
            out[u > b - self.band_m] = "E"  # a strip narrower than 2 bands: E wins, W first
        return out

    def region(self, k: int, phase: str) -> tuple[float, float]:
        """The axis range robot k's path may use in a phase."""
        a, b = self.bounds(k)
        first, last = k == 0, k == self.robots - 1
        w, e = self.band_m, self.overhang_m
        west = {"W": a - e, "C": a + w, "E": a + w}[phase] if not first else -math.inf
        east = {"W": b - w, "C": b - w, "E": b + e}[phase] if not last else math.inf
        return west, east

    def u_of(self, xy: np.ndarray) -> np.ndarray:
        return np.asarray(xy, dtype=float)[..., self.axis]

    def clip(self, field: BaseGeometry, lo: float, hi: float) -> BaseGeometry:
        """The field between two axis positions."""
        minx, miny, maxx, maxy = field.bounds
        lo, hi = max(lo, self.lo - 1.0), min(hi, self.hi + 1.0)
        if self.axis == 0:
            cut = box(lo, miny - 1.0, hi, maxy + 1.0)
        else:
            cut = box(minx - 1.0, lo, maxx + 1.0, hi)
        return field.intersection(cut)


def choose_axis(field: BaseGeometry) -> int:
    """Cut across the longer side of the field's bounding box (fewer, longer strips' ends)."""
    minx, miny, maxx, maxy = field.bounds
    return 0 if (maxx - minx) >= (maxy - miny) else 1


def band_width(separation_m: float, margin_m: float, overhang_m: float) -> float:
    return separation_m + margin_m + overhang_m


def min_strip_m(band_m: float, turning_radius_m: float) -> float:
    """A middle strip holds both bands and room for a turn between them."""
    return 2.0 * band_m + 2.0 * turning_radius_m


def part_holding(geom: BaseGeometry, x: float, y: float) -> Polygon | None:
    """The polygon of ``geom`` that covers (x, y), else the nearest one (None if empty)."""
    polys = [g for g in shapely.get_parts(geom) if isinstance(g, Polygon) and not g.is_empty]
    if not polys:
        return None
    p = Point(x, y)
    for g in polys:
        if g.covers(p):
            return g
    return min(polys, key=lambda g: g.distance(p))


def quantile_seams(u: np.ndarray, weight: np.ndarray, k: int) -> list[float]:
    """Seams cutting the weights into k equal parts (weeds sorted along the axis)."""
    order = np.argsort(u, kind="stable")
    us, ws = np.asarray(u)[order], np.asarray(weight, dtype=float)[order]
    cum = np.cumsum(ws)
    total = cum[-1] if len(cum) else 0.0
    seams = []
    for j in range(1, k):
        i = int(np.searchsorted(cum, total * j / k))
        i = min(max(i, 0), len(us) - 2)
        seams.append(float(0.5 * (us[i] + us[i + 1])) if len(us) > 1 else float(us[0]))
    return seams


def clamp_seams(
    seams: list[float], lo: float, hi: float, min_width: float, pinned: list[tuple[float, float]]
) -> list[float]:
    """Seams moved the least so that every strip is ``min_width`` wide and seam j lies in
    ``pinned[j]`` (what user-given starts allow). Raises ValueError when nothing fits."""
    k = len(seams) + 1
    if hi - lo < k * min_width:
        raise ValueError(
            f"the field is {hi - lo:.1f} m across; {k} strips need {k * min_width:.1f} m "
            f"({min_width:.1f} m each: two seam bands and a turn)"
        )
    out = list(seams)
    for j in range(len(out)):  # forward: room to the west
        low = max(lo + (j + 1) * min_width, pinned[j][0])
        if j:
            low = max(low, out[j - 1] + min_width)
        out[j] = max(out[j], low)
    for j in reversed(range(len(out))):  # backward: room to the east
        high = min(hi - (k - 1 - j) * min_width, pinned[j][1])
        if j + 1 < len(out):
            high = min(high, out[j + 1] - min_width)
        out[j] = min(out[j], high)
    for j in range(len(out)):
        west = lo if j == 0 else out[j - 1]
        if (
            out[j] - west < min_width - 1e-9
            or not pinned[j][0] - 1e-9 <= out[j] <= pinned[j][1] + 1e-9
        ):
            raise ValueError("the starts given leave no seams with strips wide enough")
    if hi - out[-1] < min_width - 1e-9:
        raise ValueError("the starts given leave no seams with strips wide enough")
    return out
