"""Autopilot waypoints from a densely sampled path.

An autopilot in waypoint mode drives straight lines between waypoints, so the waypoints must
be dense enough on arcs that those lines stay close to the planned curve (the tool must pass
within a few centimetres of each weed), yet sparse on straights so the mission stays small and
the autopilot does not slow down for every point. Each waypoint also carries the speed for the
leg that *starts* at it, so the robot slows down exactly where the curved pieces begin, and
whether that leg is driven in reverse (reverse spurs: the path's ``reverse`` flags), so every
direction change (a stop) is a waypoint. Reverse legs are driven at the curved speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.dubins import advance
from planner.geometry import BLOCK_POINTS, point_segment_distance
from planner.metrics import CURVED_FRACTION as _CURVED_FRACTION  # one definition of "curved"
from planner.motion import reverse_pieces
from planner.params import RobotParams
from planner.types import Path

MAX_CHORD_ERROR_M = 0.05  # legs stay this close to the path (also the leg check's tolerance)
_MAX_REFINE = 60  # bisection rounds of the verification step (each halves the worst leg)
_DUPLICATE_M = 1e-9


@dataclass(frozen=True)
class Waypoint:
    """A point to drive to, with the speed (and its reasons) for the leg that starts here."""

    x: float
    y: float
    speed_mps: float
    curved: bool
    reverse: bool = False  # the leg that starts here is driven backwards


def _piece_geometry(poses: np.ndarray, kappa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed curvature and arc length of each piece, as the arc through its two samples.

    A piece whose chord is too long for its curvature (chord > 2 / |k|: not a circular arc
    of that radius) is treated as straight, so every piece is an exact curve joining its
    end samples and interpolation along the path is continuous.
    """
    chord = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    k = np.where(0.5 * chord * np.abs(kappa) <= 1.0, kappa, 0.0)
    mag = np.abs(k)
    safe = np.where(mag > 0.0, mag, 1.0)
    arc = np.where(mag > 0.0, 2.0 * np.arcsin(np.minimum(0.5 * chord * safe, 1.0)) / safe, chord)
    return k, arc


def _arc_spacing(radius: float, max_chord_error: float) -> float:
    """Longest arc whose chord stays within ``max_chord_error`` of it (sagitta bound).

    An arc of length s on radius r deviates from its chord by r (1 - cos(s / 2r)); solving for
    s gives 2 r acos(1 - e / r). Beyond a half circle the bound is no longer monotonic, so
    the spacing is capped at pi r.
    """
    if max_chord_error >= radius:
        return np.pi * radius
    return 2.0 * radius * float(np.arccos(1.0 - max_chord_error / radius))


def _points_at(
    poses: np.ndarray, k: np.ndarray, arc: np.ndarray, cum: np.ndarray, s: np.ndarray
) -> np.ndarray:
    """Positions at arc lengths ``s`` along the path, on the sampled pieces' own arcs.

    Each piece is re-created from its two end samples and its curvature (start heading = chord
    direction minus half the turn), so the point lies on the drawn curve even where the stored
    yaw is coarse, and lands exactly on a sample when ``s`` is a sample's arc length.
    """
    piece = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(arc) - 1)
    p0 = poses[piece, :2]
    d = poses[piece + 1, :2] - p0
    heading = np.arctan2(d[:, 1], d[:, 0]) - 0.5 * k[piece] * arc[piece]
    start = np.column_stack([p0, heading])
    return advance(start, k[piece], s - cum[piece])[:, :2]


# State of the leg that starts at a waypoint: bit 0 curved, bit 1 reverse.
_CURVED, _REVERSE = 1, 2


def _insert(
    s: np.ndarray, state: np.ndarray, s_new: np.ndarray, state_new: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Merge new arc positions (and their leg states) into the sorted waypoint positions."""
    s_all = np.concatenate([s, s_new])
    order = np.argsort(s_all, kind="stable")
    return s_all[order], np.concatenate([state, state_new])[order]


def _leg_error(path_xy: np.ndarray, xy: np.ndarray, leg: np.ndarray) -> np.ndarray:
    """Distance of each path sample to its leg ``xy[leg] .. xy[leg + 1]``, in blocks: no
    copy of the legs per sample (millions at field scale)."""
    err = np.empty(len(leg))
    for s in range(0, len(leg), BLOCK_POINTS):
        j = leg[s : s + BLOCK_POINTS]
        err[s : s + BLOCK_POINTS] = point_segment_distance(
            path_xy[s : s + BLOCK_POINTS], xy[j], xy[j + 1]
        )
    return err


def waypoints_from_path(
    path: Path,
    robot: RobotParams,
    *,
    max_chord_error_m: float = MAX_CHORD_ERROR_M,
    max_spacing_m: float = 10.0,
    through: np.ndarray | None = None,
) -> list[Waypoint]:
    """Waypoints whose connecting straight lines follow ``path`` within ``max_chord_error_m``.

    The path is split into runs of constant kind (left arc / straight / right arc, a piece
    being curved when |curvature| > 0.05 / R, and forward / reverse); run ends are always
    waypoints, so the speed switches (``robot.v_curved_mps`` vs ``v_straight_mps``) fall
    exactly where the curvature does, and the direction changes on the cusps. Within a run
    the waypoints are spread evenly, no farther apart than ``max_spacing_m`` and, on arcs,
    than the sagitta bound for the run's tightest radius.
    The result is then *measured*: any leg that some path sample is farther than
    ``max_chord_error_m`` from (possible on paths whose curvature varies within a run) is
    bisected until none is. First and last path samples are the first and last waypoints, and
    so is every sample listed in ``through`` (the route's poses: a target with no slack must
    be on the legs the autopilot drives, not 5 cm off them).
    The bound is checked at the samples; between samples the path can bulge by a further
    step^2 / 8R (0.16 mm for 5 cm steps at R = 2 m).
    """
    if not max_chord_error_m > 0.0 or not max_spacing_m > 0.0:
        raise ValueError("max_chord_error_m and max_spacing_m must be positive")
    poses = np.asarray(path.poses, dtype=float)
    if len(poses) == 0:
        raise ValueError("cannot make waypoints from an empty path")
    radius = robot.turning_radius_m
    kappa = np.asarray(path.curvature, dtype=float)
    threshold = _CURVED_FRACTION / radius

    def make(xy: np.ndarray, state: np.ndarray) -> list[Waypoint]:
        return [
            Waypoint(
                x=float(x),
                y=float(y),
                speed_mps=robot.v_curved_mps if st else robot.v_straight_mps,
                curved=bool(st & _CURVED),
                reverse=bool(st & _REVERSE),
            )
            for (x, y), st in zip(xy, state, strict=True)
        ]

    if len(poses) == 1:
        return make(poses[:, :2], np.array([_CURVED if abs(kappa[0]) > threshold else 0]))

    k_piece = kappa[:-1]
    rev = reverse_pieces(path)
    # run kind: -1 / 0 / +1 (right arc / straight / left arc), offset by 3 when reversed
    kind = np.where(np.abs(k_piece) > threshold, np.sign(k_piece), 0.0) + 3.0 * rev
    piece_state = np.where(kind % 3.0 != 0.0, _CURVED, 0) + np.where(rev, _REVERSE, 0)
    k_geom, arc = _piece_geometry(poses, k_piece)
    cum = np.concatenate([[0.0], np.cumsum(arc)])

    # Even spacing within each run of constant kind; run starts are waypoints.
    run_start = np.concatenate([[0], np.flatnonzero(kind[1:] != kind[:-1]) + 1])
    run_end = np.concatenate([run_start[1:], [len(kind)]])
    s_list, state_list = [], []
    for i0, i1 in zip(run_start, run_end, strict=True):
        length = cum[i1] - cum[i0]
        spacing = max_spacing_m
        if piece_state[i0] & _CURVED:
            tightest = 1.0 / float(np.max(np.abs(k_piece[i0:i1])))
            spacing = min(spacing, _arc_spacing(tightest, max_chord_error_m))
        n = max(1, int(np.ceil(length / spacing - 1e-9)))
        s_list.append(cum[i0] + length * np.arange(n) / n)
        state_list.append(np.full(n, piece_state[i0]))
    s_wp = np.concatenate([*s_list, [cum[-1]]])
    state = np.concatenate([*state_list, [piece_state[-1]]])
    sample_state = np.concatenate([piece_state, piece_state[-1:]])
    if through is not None and len(through):
        j = np.unique(np.clip(np.asarray(through, dtype=np.intp), 0, len(poses) - 1))
        j = j[~np.isin(cum[j], s_wp)]
        s_wp, state = _insert(s_wp, state, cum[j], sample_state[j])

    # Measure, and bisect the legs that stray too far from the samples. Should bisection not
    # settle (it does on any path of circular pieces), every sample of the offending legs
    # becomes a waypoint, which meets the bound trivially.
    for rounds in range(_MAX_REFINE + 1):
        xy = _points_at(poses, k_geom, arc, cum, s_wp)
        leg = np.clip(np.searchsorted(s_wp, cum, side="right") - 1, 0, len(s_wp) - 2)
        err = _leg_error(poses[:, :2], xy, leg)
        bad = np.unique(leg[err > max_chord_error_m])
        if bad.size == 0:
            break
        if rounds < _MAX_REFINE:
            s_wp, state = _insert(s_wp, state, 0.5 * (s_wp[bad] + s_wp[bad + 1]), state[bad])
        else:
            j = np.flatnonzero(np.isin(leg, bad))
            s_wp, state = _insert(s_wp, state, cum[j], sample_state[j])
    xy = _points_at(poses, k_geom, arc, cum, s_wp)
    xy[0], xy[-1] = poses[0, :2], poses[-1, :2]

    # Merge waypoints that coincide with their successor (zero-length runs or pieces): the
    # earlier one takes over the successor's kind, which governs what follows.
    same = np.flatnonzero(np.hypot(*np.diff(xy, axis=0).T) <= _DUPLICATE_M)
    keep = np.ones(len(xy), dtype=bool)
    for i in same[::-1]:
        state[i], xy[i] = state[i + 1], xy[i + 1]
        keep[i + 1] = False
    return make(xy[keep], state[keep])
