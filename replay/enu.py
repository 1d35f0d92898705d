"""WGS84 <-> the plan's local ENU frame, for reading logs.

The same :mod:`geodesy` conversion that planned the run, so a logged fix lands where the
plan's coordinates put it, to the micrometre.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from geodesy import TopocentricFrame


class Enu(TopocentricFrame):
    """Topocentric ENU frame at a plan's ``origin`` ({lat, lon, alt}), horizontal only."""

    @classmethod
    def of_plan(cls, plan: dict[str, Any]) -> Enu:
        o = plan["origin"]
        return cls(o["lat"], o["lon"], o.get("alt", 0.0))

    def to_enu(self, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike | None = None
               ) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[override]
        """Degrees (+ ellipsoidal height, default 0) -> east, north metres.

        Pass a fix's logged height: the horizontal position of a point depends on it by
        ~ height * distance / earth radius (5 mm at 300 m and 100 m)."""
        x, y, _ = super().to_enu(lat, lon, alt)
        return x, y

    def to_geodetic(self, x: ArrayLike, y: ArrayLike  # type: ignore[override]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """East, north metres on the tangent plane (up = 0) -> latitude, longitude degrees and
        ellipsoidal height; ``to_enu`` of all three gives (x, y) back exactly."""
        return super().to_geodetic(x, y)
