"""WGS84 geodetic <-> local East-North-Up metres, by an exact topocentric conversion.

A flat-earth approximation (metres per degree at the origin) drifts by centimetres over a
field a few hundred metres wide, which is the same order as the tool's coverage slack; the
PROJ pipeline geodetic -> ECEF (``cart``) -> topocentric is exact on the ellipsoid, so the
only error left is the survey's own.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pyproj import Transformer

from mission.errors import InputError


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


class EnuFrame:
    """A local ENU frame tangent to the WGS84 ellipsoid at ``origin``.

    x points east, y north, z up (along the ellipsoid normal at the origin). Far from the
    origin z goes negative as the earth curves away (about -7.8 cm at 1 km).
    """

    def __init__(self, origin: Origin) -> None:
        self.origin = origin
        pipeline = (
            "+proj=pipeline"
            " +step +proj=cart +ellps=WGS84"
            f" +step +proj=topocentric +ellps=WGS84"
            f" +lat_0={origin.lat!r} +lon_0={origin.lon!r} +h_0={origin.alt!r}"
        )
        # Built once: constructing a Transformer costs far more than transforming points.
        self._transformer = Transformer.from_pipeline(pipeline)

    def __repr__(self) -> str:
        return f"EnuFrame({self.origin!r})"

    def to_enu(
        self, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Geodetic degrees (+ ellipsoidal height, default 0) -> east, north, up metres."""
        lat_a, lon_a, alt_a = _broadcast(lat, lon, alt)
        x, y, z = self._transformer.transform(lon_a, lat_a, alt_a)
        return _out(x, lat_a.shape), _out(y, lat_a.shape), _out(z, lat_a.shape)

    def to_geodetic(
        self, x: ArrayLike, y: ArrayLike, z: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """East, north (, up, default 0) metres -> latitude, longitude degrees, height metres.

        With ``z`` omitted the point is taken on the local tangent plane, not on the ellipsoid:
        the returned height then grows with the distance from the origin (about 7.8 cm at 1 km).
        """
        x_a, y_a, z_a = _broadcast(x, y, z)
        lon, lat, alt = self._transformer.transform(x_a, y_a, z_a, direction="INVERSE")
        return _out(lat, x_a.shape), _out(lon, x_a.shape), _out(alt, x_a.shape)


def _broadcast(
    a: ArrayLike, b: ArrayLike, c: ArrayLike | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a_arr = np.asarray(a, dtype=float)
    b_arr = np.asarray(b, dtype=float)
    c_arr = np.zeros(()) if c is None else np.asarray(c, dtype=float)
    a_arr, b_arr, c_arr = np.broadcast_arrays(a_arr, b_arr, c_arr)
    # pyproj writes into contiguous float buffers; copies keep the caller's arrays untouched.
    return (np.array(a_arr, dtype=float), np.array(b_arr, dtype=float),
            np.array(c_arr, dtype=float))


def _out(values: object, shape: tuple[int, ...]) -> np.ndarray:
    return np.asarray(values, dtype=float).reshape(shape)
