"""Dubins open travelling salesman (thesis Algorithm 4): visit points from a fixed start pose
with a vehicle of bounded turning radius, ending anywhere.

Two decoupled steps, the usual "order first, headings second" decomposition (as in the
alternating algorithm of Savla, Frazzoli & Bullo):

1. **Order** from the Euclidean open TSP (:func:`planner.tsp.open_tour`). The thesis solves a
   *closed* TSP through the start node and then deletes the heavier of the start node's two
   edges; solving the open path from the start directly has the same intent and is never longer.
2. **Headings** by dynamic programming over a discretised heading set per point, pricing every
   transition with the exact Dubins length. The result is optimal for that order over that set.

The heading set of point k is ``n_headings`` evenly spaced yaws plus two point-specific ones:
the direction of the edge arriving at k and of the edge leaving it. With those two in the set
the DP can reproduce the classical "drive the chords straight" heuristics (heading along the
incoming or the outgoing edge, the alternating algorithm), so its tour is never longer than any
of them -- a guarantee the plain grid would not give.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geodesy.angles import wrap_angle
from planner.dubins import distance
from planner.tsp import open_tour, path_length

_PAIRS_PER_CHUNK = 1 << 19  # Dubins evaluations per vectorised call (bounds temporaries)


@dataclass(frozen=True)
class DubinsTour:
    order: np.ndarray  # (K,) indices into the input points, visiting order
    poses: np.ndarray  # (K + 1, 3) start pose, then the points in order with their headings
    length_m: float  # Dubins length of the whole tour
    euclidean_length_m: float  # length of the straight-line open TSP path, start included


def heading_candidates(start_xy: np.ndarray, points: np.ndarray, n_headings: int) -> np.ndarray:
    """(K, n_headings + 2) candidate yaws for ordered points: the grid, then the arriving-edge and
    leaving-edge directions (the last point reuses its arriving direction)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    k = len(pts)
    grid = np.arange(n_headings) * (2.0 * np.pi / n_headings)
    seq = np.vstack([np.asarray(start_xy, dtype=float).reshape(1, 2), pts])
    step = np.diff(seq, axis=0)  # edge arriving at each point
    arrive = np.arctan2(step[:, 1], step[:, 0])
    leave = np.append(arrive[1:], arrive[-1:]) if k else arrive
    cand = np.empty((k, n_headings + 2))
    cand[:, :n_headings] = grid
    cand[:, n_headings] = arrive
    cand[:, n_headings + 1] = leave
    return wrap_angle(cand)


def _transition_costs(xy: np.ndarray, cand: np.ndarray, radius: float) -> np.ndarray:
    """(K-1, H, H) Dubins lengths from (xy[k], cand[k, h]) to (xy[k+1], cand[k+1, h'])."""
    k, h = cand.shape
    out = np.empty((max(k - 1, 0), h, h))
    rows = max(1, _PAIRS_PER_CHUNK // (h * h))
    for i in range(0, k - 1, rows):
        j = min(i + rows, k - 1)
        q_from = np.empty((j - i, h, 1, 3))
        q_from[..., 0] = xy[i:j, 0, None, None]
        q_from[..., 1] = xy[i:j, 1, None, None]
        q_from[:, :, 0, 2] = cand[i:j]
        q_to = np.empty((j - i, 1, h, 3))
        q_to[..., 0] = xy[i + 1 : j + 1, 0, None, None]
        q_to[..., 1] = xy[i + 1 : j + 1, 1, None, None]
        q_to[:, 0, :, 2] = cand[i + 1 : j + 1]
        out[i:j] = distance(q_from, q_to, radius)
    return out


def _dp_headings(
    start: np.ndarray, xy: np.ndarray, cand: np.ndarray, radius: float
) -> tuple[np.ndarray, float]:
    """Optimal candidate index per point (Viterbi over the heading sets) and the tour length."""
    k, h = cand.shape
    first = np.empty((h, 3))
    first[:, :2] = xy[0]
    first[:, 2] = cand[0]
    cost = distance(np.broadcast_to(start, (h, 3)), first, radius)  # (H,)
    trans = _transition_costs(xy, cand, radius)
    back = np.empty((max(k - 1, 0), h), dtype=np.intp)
    for i in range(k - 1):
        total = cost[:, None] + trans[i]  # (from h, to h')
        back[i] = np.argmin(total, axis=0)
        cost = total[back[i], np.arange(h)]
    choice = np.empty(k, dtype=np.intp)
    choice[-1] = int(np.argmin(cost))
    for i in range(k - 2, -1, -1):
        choice[i] = back[i, choice[i + 1]]
    return choice, float(cost[choice[-1]])


def optimise_headings(
    start: np.ndarray, points: np.ndarray, radius: float, n_headings: int = 16
) -> np.ndarray:
    """(K,) yaws for the ordered ``points`` minimising the Dubins length from the fixed ``start``
    pose, over :func:`heading_candidates`."""
    yaw, _ = _optimise(start, points, radius, n_headings)
    return yaw


def _optimise(
    start: np.ndarray, points: np.ndarray, radius: float, n_headings: int
) -> tuple[np.ndarray, float]:
    if n_headings < 1:
        raise ValueError(f"n_headings must be >= 1, got {n_headings}")
    q0 = np.asarray(start, dtype=float).reshape(3)
    xy = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        return np.zeros(0), 0.0
    cand = heading_candidates(q0[:2], xy, n_headings)
    choice, length = _dp_headings(q0, xy, cand, radius)
    return cand[np.arange(len(xy)), choice], length


def dubins_tour(
    start: np.ndarray, points: np.ndarray, radius: float, *, n_headings: int = 16
) -> DubinsTour:
    """Algorithm 4 with its by-products (order and lengths) for callers that report them."""
    q0 = np.asarray(start, dtype=float).reshape(3)
    xy = np.asarray(points, dtype=float).reshape(-1, 2)
    order = open_tour(xy, q0[:2])
    yaw, length = _optimise(q0, xy[order], radius, n_headings)
    poses = np.vstack([q0[None, :], np.column_stack([xy[order], yaw])])
    return DubinsTour(
        order=order,
        poses=poses,
        length_m=length,
        euclidean_length_m=path_length(xy, q0[:2], order) if len(xy) else 0.0,
    )


def dubins_open_tour(
    start: np.ndarray, points: np.ndarray, radius: float, *, n_headings: int = 16
) -> np.ndarray:
    """(K+1, 3) poses: ``start``, then every point once, in open-TSP order with DP headings.
    Consecutive poses joined by shortest Dubins paths give the tour."""
    return dubins_tour(start, points, radius, n_headings=n_headings).poses


def tour_length(poses: np.ndarray, radius: float) -> float:
    """Dubins length of consecutive joins of ``poses`` (N, 3)."""
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    if len(p) < 2:
        return 0.0
    return float(np.sum(distance(p[:-1], p[1:], radius)))
