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
        h * d / R_earth off sideways at distance d (8 cm at 1 km for h = 500 m). This also makes
        ``to_enu(*to_geodetic(x, y)[:2])`` give (x, y) back to a few micrometres.
        """
        lat_a, lon_a, alt_a = _broadcast(lat, lon, self.alt if alt is None else alt)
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
    return (
        np.array(a_arr, dtype=float),
        np.array(b_arr, dtype=float),
        np.array(c_arr, dtype=float),
    )


def _out(values: object, shape: tuple[int, ...]) -> np.ndarray:
    return np.asarray(values, dtype=float).reshape(shape)
