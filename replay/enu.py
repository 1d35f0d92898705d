"""WGS84 <-> the plan's local ENU frame, for reading logs (replay/ may not import mission/).

The same exact PROJ topocentric pipeline as ``mission.geo.EnuFrame`` (which planned the run),
so a logged fix lands where the plan's coordinates put it, to the micrometre.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from pyproj import Transformer


class Enu:
    """Topocentric ENU frame at a plan's ``origin`` ({lat, lon, alt})."""

    def __init__(self, lat: float, lon: float, alt: float = 0.0) -> None:
        self._tr = Transformer.from_pipeline(
            "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84"
            f" +lat_0={float(lat)!r} +lon_0={float(lon)!r} +h_0={float(alt)!r}")

    @classmethod
    def of_plan(cls, plan: dict[str, Any]) -> Enu:
        o = plan["origin"]
        return cls(o["lat"], o["lon"], o.get("alt", 0.0))

    def to_enu(self, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Degrees (+ ellipsoidal height, default 0) -> east, north metres.

        Pass a fix's logged height: the horizontal position of a point depends on it by
        ~ height * distance / earth radius (5 mm at 300 m and 100 m)."""
        lat_a = np.array(lat, dtype=float)
        lon_a = np.array(lon, dtype=float)
        alt_a = np.zeros_like(lat_a) if alt is None else np.array(alt, dtype=float)
        x, y, _ = self._tr.transform(lon_a, lat_a, alt_a)
        return np.asarray(x, dtype=float), np.asarray(y, dtype=float)

    def to_geodetic(self, x: ArrayLike, y: ArrayLike
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """East, north metres on the tangent plane (up = 0) -> latitude, longitude degrees and
        ellipsoidal height; ``to_enu`` of all three gives (x, y) back exactly."""
        x_a = np.array(x, dtype=float)
        y_a = np.array(y, dtype=float)
        lon, lat, h = self._tr.transform(x_a, y_a, np.zeros_like(x_a), direction="INVERSE")
        return (np.asarray(lat, dtype=float), np.asarray(lon, dtype=float),
                np.asarray(h, dtype=float))
