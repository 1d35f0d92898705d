"""WGS84 <-> local ENU for the simulator, by the same exact PROJ topocentric pipeline as
``mission.geo.EnuFrame`` (link/ may not import mission/; ``mission sim`` passes that one).
"""

from __future__ import annotations

import numpy as np
from pyproj import Transformer


class TopocentricFrame:
    """ENU metres tangent to the WGS84 ellipsoid at (lat, lon, alt)."""

    def __init__(self, lat: float, lon: float, alt: float = 0.0) -> None:
        self.origin = (float(lat), float(lon), float(alt))
        self._t = Transformer.from_pipeline(
            "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84"
            f" +lat_0={float(lat)!r} +lon_0={float(lon)!r} +h_0={float(alt)!r}")

    def to_enu(self, lat, lon, alt=None):
        alt = np.zeros_like(np.asarray(lat, dtype=float)) if alt is None else alt
        x, y, z = self._t.transform(np.asarray(lon, float), np.asarray(lat, float),
                                    np.asarray(alt, float))
        return np.asarray(x), np.asarray(y), np.asarray(z)

    def to_geodetic(self, x, y, z=None):
        z = np.zeros_like(np.asarray(x, dtype=float)) if z is None else z
        lon, lat, alt = self._t.transform(np.asarray(x, float), np.asarray(y, float),
                                          np.asarray(z, float), direction="INVERSE")
        return np.asarray(lat), np.asarray(lon), np.asarray(alt)
