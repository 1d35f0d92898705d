"""Dynamic occupancy grid per obstacle (thesis §3.1, Algorithm 6 "DynamicGridAlgorithm").

The thesis sizes each obstacle's grid from the vehicle's turning ability: drive a curve whose
every step turns by the vision cone's extreme angle, at the lattice step length, until the
heading has turned 90 degrees; the lateral displacement dy of that curve gives the free margin
``fd = 1.5 dy`` kept around the extended obstacle's bounding rectangle, so a robot anywhere at
the grid's edge can still swing round the obstacle. Cells are ``grid_cell_m`` wide; a cell is
occupied when its centre lies in the extended obstacle; the free cells within
``buffer_distance_m`` of it are the buffer points the salient points are chosen from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from planner.obstacles.cspace import ObstacleSpace
from planner.params import PlanParams


@dataclass(frozen=True)
class ObstacleGrid:
    polygon: Polygon  # extended obstacle (grown by the safe margin)
    bounds: tuple[float, float, float, float]  # grid rectangle: xmin, ymin, xmax, ymax
    cell: float
    centres: np.ndarray  # (N, 2) cell centres
    occupied: np.ndarray  # (N,) bool
    buffer_points: np.ndarray  # (K, 2) free cell centres next to the obstacle

    def contains(self, xy: np.ndarray) -> bool:
        """Is the point inside the grid rectangle (the thesis's "robot inside the grid")?"""
        x, y = float(xy[0]), float(xy[1])
        xmin, ymin, xmax, ymax = self.bounds
        return xmin <= x <= xmax and ymin <= y <= ymax


def turn_extent(params: PlanParams) -> tuple[float, float]:
    """(dx, dy) of a 90-degree turn made of extreme-angle steps (ComputeDistancesFor90DegreeTurn).

    Each step turns by the graph's extreme angle and moves one step length; the step is the
    lattice's minimum, lengthened if needed so that the turn is never tighter than R.
    """
    theta = math.radians(params.obstacles.graph_angle_deg)
    step = max(params.obstacles.min_step_m, params.robot.turning_radius_m * theta)
    n = math.ceil(math.pi / 2.0 / theta - 1e-9)
    h = np.arange(1, n + 1) * theta
    h = np.minimum(h, math.pi / 2.0)
    return float(step * np.cos(h).sum()), float(step * np.sin(h).sum())


def dynamic_grids(space: ObstacleSpace, params: PlanParams) -> list[ObstacleGrid]:
    """One grid per extended obstacle (overlapping ones are merged by the union)."""
    if space.raw is None:
        return []
    _, dy = turn_extent(params)
    fd = 1.5 * dy
    cell = params.obstacles.grid_cell_m
    buf = params.obstacles.buffer_distance_m
    grids = []
    for poly in shapely.get_parts(space.grown):
        xmin, ymin, xmax, ymax = poly.bounds
        xmin, ymin, xmax, ymax = xmin - fd, ymin - fd, xmax + fd, ymax + fd
        xs = np.arange(xmin + cell / 2.0, xmax, cell)
        ys = np.arange(ymin + cell / 2.0, ymax, cell)
        gx, gy = np.meshgrid(xs, ys)
        centres = np.column_stack([gx.ravel(), gy.ravel()])
        shapely.prepare(poly)
        occupied = shapely.contains_xy(poly, centres[:, 0], centres[:, 1])
        ring = poly.buffer(buf)
        shapely.prepare(ring)
        near = shapely.contains_xy(ring, centres[:, 0], centres[:, 1]) & ~occupied
        near &= space.admissible(centres)
        grids.append(
            ObstacleGrid(
                polygon=poly,
                bounds=(xmin, ymin, xmax, ymax),
                cell=cell,
                centres=centres,
                occupied=occupied,
                buffer_points=centres[near],
            )
        )
    return grids
