"""WGS84 geodetic <-> local East-North-Up metres: the one conversion every layer shares.

A leaf package (numpy + pyproj only) so that the planner's I/O (mission/), the simulator
(link/) and log analysis (replay/) put a coordinate at the same place to the micrometre
without importing each other.
"""

from geodesy.topocentric import TopocentricFrame

__all__ = ["TopocentricFrame"]
