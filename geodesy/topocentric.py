"""Exact topocentric ENU frame on the WGS84 ellipsoid.

A flat-earth approximation (metres per degree at the origin) drifts by centimetres over a
field a few hundred metres wide, the same order as the tool's coverage slack; the PROJ
pipeline geodetic -> ECEF (``cart``) -> topocentric is exact on the ellipsoid, so the only
error left is the survey's own.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from pyproj import Transformer


class TopocentricFrame:
    """ENU metres tangent to the WGS84 ellipsoid at (lat, lon, alt).

    x points east, y north, z up (along the ellipsoid normal at the origin). Far from the
    origin z goes negative as the earth curves away (about -7.8 cm at 1 km).
    """

    def __init__(self, lat: float, lon: float, alt: float = 0.0) -> None:
        self.lat, self.lon, self.alt = float(lat), float(lon), float(alt)
        # Built once: constructing a Transformer costs far more than transforming points.
        self._transformer = Transformer.from_pipeline(
            "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84"
            f" +lat_0={self.lat!r} +lon_0={self.lon!r} +h_0={self.alt!r}"
        )

    def __repr__(self) -> str:
        return f"TopocentricFrame({self.lat!r}, {self.lon!r}, {self.alt!r})"

    def to_enu(
        self, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Geodetic degrees (+ ellipsoidal height) -> east, north, up metres.

        Without ``alt`` a point is taken at the origin's height, not at height 0: a survey
        without heights lies in the field, and a point h metres off the assumed height lands
        h * d / R_earth off sideways at distance d (8 cm at 1 km for h = 500 m). With
        ``to_geodetic(x, y)`` (no ``z``) it is an exact two-dimensional map and its inverse.
        """
        lat_a, lon_a, alt_a = _broadcast(lat, lon, self.alt if alt is None else alt)
        x, y, z = self._transformer.transform(lon_a, lat_a, alt_a)
        return _out(x, lat_a.shape), _out(y, lat_a.shape), _out(z, lat_a.shape)

    def to_geodetic(
        self, x: ArrayLike, y: ArrayLike, z: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """East, north (, up) metres -> latitude, longitude degrees, ellipsoidal height metres.

        With ``z`` given, the point (x, y, z) itself. Without it, the point at the origin's
        height whose east and north are (x, y): the exact inverse of ``to_enu(lat, lon)``, so
        the pair is a two-dimensional map of the origin-height surface (docs/geometry.md). A
        plan's waypoints are 2-D; taking them on the tangent plane (z = 0) instead would put
        them d^2/2R above the field, and their latitude/longitude d^3/2R^2 off (12 um at 1 km,
        10 cm at 20 km, 1.5 m at 50 km).
        """
        x_a, y_a, z_a = _broadcast(x, y, z)
        if z is not None:
            lon, lat, alt = self._transformer.transform(x_a, y_a, z_a, direction="INVERSE")
            return _out(lat, x_a.shape), _out(lon, x_a.shape), _out(alt, x_a.shape)
        # Solve height(x, y, z) = alt_0 for z. The height grows with z at the cosine of the
        # angle between the two verticals (1 - d^2/2R^2), so each step shrinks the error by
        # that factor's complement: two steps reach nanometres within 100 km.
        for _ in range(_MAX_SURFACE_STEPS):
            lon, lat, alt = (
                np.asarray(v, dtype=float)
                for v in self._transformer.transform(x_a, y_a, z_a, direction="INVERSE")
            )
            off = alt - self.alt
            if np.all(np.abs(off) <= _SURFACE_TOL_M):
                break
            z_a = z_a - off
        return _out(lat, x_a.shape), _out(lon, x_a.shape), _out(alt, x_a.shape)


_SURFACE_TOL_M = 1e-8  # height error left by to_geodetic's surface inverse (ECEF round-off ~1e-9)
_MAX_SURFACE_STEPS = 12  # enough for a point a quarter of the earth away


def _broadcast(
    a: ArrayLike, b: ArrayLike, c: ArrayLike | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a_arr = np.asarray(a, dtype=float)
    b_arr = np.asarray(b, dtype=float)
    c_arr = np.zeros(()) if c is None else np.asarray(c, dtype=float)
    a_arr, b_arr, c_arr = np.broadcast_arrays(a_arr, b_arr, c_arr)
    # pyproj writes into contiguous float buffers; copies keep the caller's arrays untouched.
    return (
        np.array(a_arr, dtype=float),
        np.array(b_arr, dtype=float),
        np.array(c_arr, dtype=float),
    )


def _out(values: object, shape: tuple[int, ...]) -> np.ndarray:
    return np.asarray(values, dtype=float).reshape(shape)
