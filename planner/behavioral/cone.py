"""The vision cone (thesis §2.1) and the choice of the next point inside it (§2.4).

The cone is the wedge of half-angle ``cone_half_angle`` around the heading, between
``cone_min_range`` and ``cone_max_range``. Of the visible points, the ``n_candidates`` closest
are the "semi-potential" points; each is scored by its normalised closeness and by how evenly
the ray towards it splits the cone's points (a balanced split keeps the remaining points ahead
of the robot after it turns onto that ray). Everything is vectorised over the points.
"""

from __future__ import annotations

import math

import numpy as np

from planner.behavioral.config import Settings


def visible(dx: np.ndarray, dy: np.ndarray, d2: np.ndarray, yaw: float, s: Settings) -> np.ndarray:
    """Boolean mask of the points (given relative to the robot) inside the vision cone."""
    c, sn = math.cos(yaw), math.sin(yaw)
    along = dx * c + dy * sn
    lateral = dy * c - dx * sn
    return (
        (np.abs(lateral) <= along * s.cone_tan)
        & (d2 >= s.cone_min_range * s.cone_min_range)
        & (d2 <= s.cone_max_range * s.cone_max_range)
    )


def closest_candidates(vis_idx: np.ndarray, d2: np.ndarray, k: int) -> np.ndarray:
    """The ``k`` visible points closest to the robot, nearest first (ties: lower index)."""
    dv = d2[vis_idx]
    if len(vis_idx) > k:
        part = np.argpartition(dv, k - 1)[:k]
        idx, dv = vis_idx[part], dv[part]
    else:
        idx = vis_idx
    order = np.lexsort((idx, dv))
    return idx[order]


def ray_balance(
    cand_dx: np.ndarray, cand_dy: np.ndarray, vdx: np.ndarray, vdy: np.ndarray
) -> np.ndarray:
    """1 - |left - right| / (left + right) of the visible points about each candidate's ray.

    1 means the ray splits the cone's points evenly; 0 means they all lie on one side.
    """
    cross = cand_dx[:, None] * vdy[None, :] - cand_dy[:, None] * vdx[None, :]
    left = np.count_nonzero(cross > 0, axis=1)
    right = np.count_nonzero(cross < 0, axis=1)
    total = left + right
    return np.where(total > 0, 1.0 - np.abs(left - right) / np.maximum(total, 1), 1.0)


def candidate_scores(dist: np.ndarray, balance: np.ndarray, distance_weight: float) -> np.ndarray:
    """Combined score, higher is better: both terms are normalised by their maximum first."""
    closeness = 1.0 - dist / dist.max()
    bmax = balance.max()
    bal = balance / bmax if bmax > 0 else np.ones_like(balance)
    return distance_weight * closeness + (1.0 - distance_weight) * bal


def choose_next(
    vis_idx: np.ndarray, dx: np.ndarray, dy: np.ndarray, d2: np.ndarray, s: Settings
) -> int:
    """Index (into dx/dy) of the best semi-potential point among the visible ones."""
    cand = closest_candidates(vis_idx, d2, s.n_candidates)
    if len(cand) == 1:
        return int(cand[0])
    balance = ray_balance(dx[cand], dy[cand], dx[vis_idx], dy[vis_idx])
    score = candidate_scores(np.sqrt(d2[cand]), balance, s.distance_weight)
    return int(cand[int(np.argmax(score))])  # argmax: ties go to the nearer candidate
