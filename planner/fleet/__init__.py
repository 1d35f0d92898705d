"""A fleet on one field: split the weeds among K robots, plan each share, check that robots
driving at the same time stay apart (docs/fleet.md)."""

from planner.fleet.plan import FleetError, FleetPlan, FleetSettings, RobotPlan, plan_fleet
from planner.fleet.separation import SeparationReport, Track, check_tracks, footprint_radius

__all__ = [
    "FleetError",
    "FleetPlan",
    "FleetSettings",
    "RobotPlan",
    "SeparationReport",
    "Track",
    "check_tracks",
    "footprint_radius",
    "plan_fleet",
]
