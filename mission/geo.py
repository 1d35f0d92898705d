"""The plan's origin (parsed and checked for the command line) and its local ENU frame.

The conversion itself is :mod:`geodesy`, shared with the simulator and the log analysis.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from geodesy import TopocentricFrame
from mission.errors import InputError

# How far from the origin a plan's points may lie (docs/geometry.md, "Extent").
SPAN_WARN_M = 2_000.0  # beyond: a warning naming the farthest weeds (a survey this large is rare)
FRAME_RADIUS_M = 20_000.0  # the tested range: round trip <= 1 mm, scale error <= 5e-6
FAR_LIMIT_M = 200_000.0  # hard limit, even with --far-origin: scale error 5e-4 there


@dataclass(frozen=True)
class Origin:
    """Origin of the local frame: WGS84 latitude, longitude (degrees), ellipsoidal height (m)."""

    lat: float
    lon: float
    alt: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lat", "lon", "alt"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise InputError(f"origin {name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise InputError(f"origin {name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))  # Origin(45, 7) == Origin(45.0, 7.0)
        if not -90.0 <= self.lat <= 90.0:
            raise InputError(f"origin latitude {self.lat} is outside [-90, 90] degrees")
        if not -180.0 <= self.lon <= 180.0:
            raise InputError(f"origin longitude {self.lon} is outside [-180, 180] degrees")

    @classmethod
    def parse(cls, text: str) -> Origin:
        """Parse ``"LAT,LON[,ALT]"`` (degrees, degrees, metres), e.g. from ``--origin``."""
        parts = [p.strip() for p in str(text).split(",")]
        if len(parts) not in (2, 3) or any(not p for p in parts):
            raise InputError(f"origin must be 'LAT,LON' or 'LAT,LON,ALT', got {text!r}")
        values = []
        for label, part in zip(("latitude", "longitude", "altitude"), parts, strict=False):
            try:
                values.append(float(part))
            except ValueError:
                raise InputError(f"origin {label} {part!r} is not a number (in {text!r})") from None
        return cls(*values)

    def __str__(self) -> str:
        return f"{self.lat:.9f},{self.lon:.9f},{self.alt:.3f}"


class EnuFrame(TopocentricFrame):
    """The local ENU frame of a plan, tangent to the WGS84 ellipsoid at ``origin``
    (see :class:`geodesy.TopocentricFrame`)."""

    def __init__(self, origin: Origin) -> None:
        super().__init__(origin.lat, origin.lon, origin.alt)
        self.origin = origin

    def __repr__(self) -> str:
        return f"EnuFrame({self.origin!r})"


def origin_distances(origin: Origin, lat: ArrayLike, lon: ArrayLike) -> np.ndarray:
    """Geodesic distance (m, WGS84) from the origin to each point."""
    from pyproj import Geod

    lat_a = np.atleast_1d(np.asarray(lat, dtype=float))
    lon_a = np.atleast_1d(np.asarray(lon, dtype=float))
    if lat_a.size == 0:
        return np.zeros(0)
    _, _, d = Geod(ellps="WGS84").inv(
        np.full(lat_a.shape, origin.lon), np.full(lat_a.shape, origin.lat), lon_a, lat_a
    )
    return np.asarray(d, dtype=float)


def farthest(ids: Sequence[str], distances: np.ndarray, limit: float, shown: int = 3) -> str:
    """``"3 weeds lie more than 2 km from the origin: W7 5.31 km, W2 5.30 km, W9 4.98 km"``."""
    far = np.flatnonzero(distances > limit)
    order = far[np.argsort(-distances[far], kind="stable")]
    names = ", ".join(f"{ids[i]} {distances[i] / 1000:.2f} km" for i in order[:shown])
    more = ", …" if len(order) > shown else ""
    noun = "weed lies" if len(far) == 1 else "weeds lie"
    return f"{len(far)} {noun} more than {limit / 1000:g} km from the origin: {names}{more}"


def check_extent(
    origin: Origin,
    lat: ArrayLike,
    lon: ArrayLike,
    ids: Sequence[str],
    *,
    allow_far: bool = False,
    source: str | None = None,
) -> list[str]:
    """Warnings for a survey far from its origin; InputError where the frame is not certified.

    Within SPAN_WARN_M nothing is said. Up to FRAME_RADIUS_M the weeds only get a warning
    (the frame is exact there, but a survey spanning kilometres is more often a mistyped
    coordinate). Beyond it planning stops unless ``allow_far`` (``--far-origin``); beyond
    FAR_LIMIT_M it always stops: the frame's metres would no longer be ground metres.
    """
    d = origin_distances(origin, lat, lon)
    if d.size == 0 or float(d.max()) <= SPAN_WARN_M:
        return []
    at = f"the origin ({origin.lat:.6f}, {origin.lon:.6f})"
    hint = (
        "give an --origin near the field, or leave it out (default: the weeds' south-west corner)"
    )
    if float(d.max()) > FAR_LIMIT_M:
        raise InputError(
            farthest(ids, d, FAR_LIMIT_M).replace("the origin", at)
            + f"; the local plan frame holds at most {FAR_LIMIT_M / 1000:g} km (docs/geometry.md): "
            + hint,
            file=source,
        )
    if float(d.max()) > FRAME_RADIUS_M:
        text = farthest(ids, d, FRAME_RADIUS_M).replace("the origin", at)
        if not allow_far:
            raise InputError(
                f"{text}; the plan frame is certified within {FRAME_RADIUS_M / 1000:g} km of its "
                f"origin (docs/geometry.md): {hint}; or --far-origin to plan anyway",
                file=source,
            )
        return [
            f"{text} (--far-origin): beyond {FRAME_RADIUS_M / 1000:g} km the frame's metres are "
            f"up to {_scale_error(float(d.max())):.1e} off ground metres"
        ]
    return [
        farthest(ids, d, SPAN_WARN_M).replace("the origin", at)
        + "; the frame is exact there, but check for a mistyped coordinate or origin"
    ]


def _scale_error(d: float) -> float:
    """Relative scale error of the plan frame at distance d (1 - cos(d / R))."""
    return 1.0 - math.cos(d / 6_371_000.0)
