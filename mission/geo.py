"""The plan's origin (parsed and checked for the command line) and its local ENU frame.

The conversion itself is :mod:`geodesy`, shared with the simulator and the log analysis.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from geodesy import TopocentricFrame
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


class EnuFrame(TopocentricFrame):
    """The local ENU frame of a plan, tangent to the WGS84 ellipsoid at ``origin``
    (see :class:`geodesy.TopocentricFrame`)."""

    def __init__(self, origin: Origin) -> None:
        super().__init__(origin.lat, origin.lon, origin.alt)
        self.origin = origin

    def __repr__(self) -> str:
        return f"EnuFrame({self.origin!r})"
