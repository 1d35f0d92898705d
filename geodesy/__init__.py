"""WGS84 geodetic <-> local East-North-Up metres: the one conversion every layer shares; and
:mod:`geodesy.angles`, the angle wraps (planner, MAVLink and estimator conventions).

A leaf package (numpy + pyproj only) so that the planner, the planner's I/O (mission/), the
simulator (link/) and log analysis (replay/) put a coordinate at the same place to the
micrometre, and wrap an angle the same way, without importing each other.
"""

from geodesy.topocentric import TopocentricFrame

__all__ = ["TopocentricFrame"]
