"""Final-path clearance and field containment for any planner's output (past the thesis).

The thesis checks only the straight moves, so its Dubins arcs can cut obstacle corners and
leave the field. :func:`clear_route` checks the *sampled* drivable path instead: every piece
between two consecutive route poses with a sample inside the obstacles grown by the safe margin,
or outside the field, is replanned by :class:`~planner.obstacles.detour.JoinPlanner` (direct
Dubins, visibility-graph detour, other end headings, lattice A*), and pieces that are fine are
kept sample for sample. Route poses stay where they are (they carry the coverage), except those
lying in the keep-out themselves, which move to the nearest admissible point; only their
headings may change. Weeds that a replaced piece covered only in passing are then re-covered:
each gets a route pose at an admissible point within its r_i (on the input path where that
covered it), inserted into the replaced piece passing nearest to it, with its two joins planned
the same way. Every loop is bounded; see docs/obstacles.md for the order of the attempts.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.spatial import cKDTree

from geodesy.angles import wrap_angle
from planner.geometry import COVER_EPS_M, point_segment_distance
from planner.obstacles.cspace import ObstacleSpace, weed_targets
from planner.obstacles.detour import JoinPlanner
from planner.obstacles.visibility import polyline_poses
from planner.params import PlanParams
from planner.path import path_through
from planner.types import Path, Problem, Route

MAX_COVER_ROUNDS = 4
MAX_COVER_TRIES = 2  # re-cover attempts per weed
MAX_BACKTRACKS = 2
MAX_SKIPS = 2  # route poses skipped in a row from one pose before a piece is given up
_LOCATE_TOL = 0.05  # a route pose and its path sample may be this far apart (thinned paths)


@dataclass
class _Piece:
    """Samples from one route pose to the next (inclusive), plus via poses in between."""

    samples: np.ndarray | None  # (M, 3); None = to be planned
    curvature: np.ndarray | None
    via: np.ndarray  # (V, 3) route poses strictly between the two ends
    how: str = "kept"


def _todo() -> _Piece:
    """A piece still to be planned."""
    return _Piece(None, None, np.zeros((0, 3)))


def clear_route(
    route: Route, path: Path, problem: Problem, params: PlanParams
) -> tuple[Route, Path, dict]:
    """Return a route and path that keep the clearance and stay in the field, with a trace.

    The trace lists what was replanned: ``pieces`` (joins planned, per method), ``moved_poses``
    (route poses that were in the keep-out), ``trapped_poses`` (headings facing a boundary too
    closely), ``split_pieces`` / ``via_pieces`` / ``skipped_poses``, ``recovered_weeds`` (weeds
    re-covered after a piece was replaced), ``uncovered_weeds`` and ``no_turn_room_weeds`` (those
    of them where no radius-R turn fits), ``failed`` (pieces no method could clear; the validator
    will report them) and ``time_s``. When the path is already admissible the inputs come back
    unchanged.
    """
    t0 = time.perf_counter()
    space = ObstacleSpace.of(problem, params)
    samples = np.asarray(path.poses, dtype=float)
    ok = space.admissible(samples[:, :2])
    trace: dict = {"pieces": {}, "moved_poses": 0, "recovered_weeds": [], "failed": 0}
    if ok.all():
        trace["time_s"] = round(time.perf_counter() - t0, 4)
        return route, path, trace

    planner = JoinPlanner(space, params)
    poses, pieces, last_fixed = _cut_pieces(route, path, ok)
    _free_moved_poses(poses, pieces, space, trace)
    joint = _trapped_poses(poses, pieces, space, planner)
    trace["trapped_poses"] = int(sum(joint))

    weeds = problem.weeds
    reach = np.flatnonzero(problem.reachable_mask & (weeds.radius > 0))
    slack_at = _slack_function(weeds.xy[reach], weeds.radius[reach])
    poses, pieces = _resolve(poses, pieces, planner, trace, joint, last_fixed, slack_at)

    # Re-cover weeds the replanned pieces no longer pass.
    attempts: dict[int, int] = {}
    for _ in range(MAX_COVER_ROUNDS):
        new = _assemble(poses, pieces)
        lost = _uncovered(weeds.xy[reach], weeds.radius[reach], new.poses[:, :2], reach)
        lost = np.array(
            [w for w in lost.tolist() if attempts.get(w, 0) < MAX_COVER_TRIES], dtype=np.intp
        )
        if len(lost) == 0:
            break
        for w in lost.tolist():  # a weed that keeps failing is given up
            attempts[w] = attempts.get(w, 0) + 1
        poses, pieces = _insert_targets(poses, pieces, problem, params, lost, new, planner, path)
        poses, pieces = _resolve(poses, pieces, planner, trace, None, last_fixed, slack_at)

    out_path = _assemble(poses, pieces)
    if attempts:
        _trace_cover(trace, attempts, out_path, problem, reach, space, planner.radius)
    route_poses = [poses[0]]
    for i, p in enumerate(pieces):
        route_poses.extend(p.via)
        route_poses.append(poses[i + 1])
    trace["pieces"] = dict(sorted(planner.stats.items()))
    trace["time_s"] = round(time.perf_counter() - t0, 4)
    return Route(np.vstack(route_poses)), out_path, trace


def _cut_pieces(route: Route, path: Path, ok: np.ndarray) -> tuple[np.ndarray, list[_Piece], bool]:
    """The path cut at its route poses: (poses anchored on their samples, one piece per pair
    of consecutive poses -- kept when all its samples are admissible (``ok``), else to be
    planned -- and whether a pseudo pose at the path's end was added, which must stay)."""
    samples = np.asarray(path.poses, dtype=float)
    poses = np.asarray(route.poses, dtype=float).reshape(-1, 3).copy()
    at = locate_route_samples(poses, samples)
    poses = samples[at].copy()  # anchor pieces on the samples (see locate_route_samples)
    curv = np.asarray(path.curvature, dtype=float)
    pieces = []
    bad_prefix = np.concatenate([[0], np.cumsum(~ok)])
    for i in range(len(poses) - 1):
        a, b = int(at[i]), int(at[i + 1])
        clean = bad_prefix[b + 1] - bad_prefix[a] == 0
        if clean:
            pieces.append(_Piece(samples[a : b + 1], curv[a : b + 1], np.zeros((0, 3))))
        else:
            pieces.append(_todo())
    # Samples after the last route pose (a planner may end its path beyond it) form a piece
    # to a pseudo pose at the path's end.
    if at[-1] >= len(samples) - 1:
        return poses, pieces, False
    a = int(at[-1])
    clean = bad_prefix[len(samples)] - bad_prefix[a] == 0
    poses = np.vstack([poses, samples[-1].copy()])
    pieces.append(_Piece(samples[a:], curv[a:], np.zeros((0, 3))) if clean else _todo())
    return poses, pieces, True


def _free_moved_poses(
    poses: np.ndarray, pieces: list[_Piece], space: ObstacleSpace, trace: dict
) -> None:
    """Route poses inside the keep-out move out (keeping their heading); the pieces on both
    sides are re-planned. The start is where the robot is: the caller checks it."""
    bad_pose = ~space.admissible(poses[:, :2])
    bad_pose[0] = False
    if not bad_pose.any():
        return
    idx = np.flatnonzero(bad_pose)
    poses[idx, :2] = space.project(poses[idx, :2])
    trace["moved_poses"] = int(len(idx))
    for i in idx:
        pieces[i - 1].samples = None
        if i < len(pieces):
            pieces[i].samples = None


def _trapped_poses(
    poses: np.ndarray, pieces: list[_Piece], space: ObstacleSpace, planner: JoinPlanner
) -> list[bool]:
    """Route poses facing the keep-out or the field edge too closely to drive on: their pieces
    are re-planned with the heading chosen jointly with the joins into and out of them
    (``joint[i]``: pose i+1). The path's last pose may face a boundary: nothing drives on."""
    joint = [False] * len(pieces)
    near = ~space.admissible_within(poses[:, :2], 2.0 * planner.radius)
    for i in np.flatnonzero(near):
        if 0 < i < len(poses) - 1 and planner.trapped(poses[i]):
            pieces[i - 1].samples = None
            joint[i - 1] = True
            if i < len(pieces):
                pieces[i].samples = None
    return joint


def _trace_cover(
    trace: dict,
    attempts: dict[int, int],
    out_path: Path,
    problem: Problem,
    reach: np.ndarray,
    space: ObstacleSpace,
    radius: float,
) -> None:
    """Which re-covered weeds the final path covers, which it still misses, and of those which
    sit where no forward turn fits (farther than r_i from every radius-R circle inside the
    drivable region: a concave corner's pocket; the validator's reachability rule does not
    know the turning radius)."""
    weeds = problem.weeds
    still = set(
        _uncovered(weeds.xy[reach], weeds.radius[reach], out_path.poses[:, :2], reach).tolist()
    )
    trace["recovered_weeds"] = sorted(set(attempts) - still)
    trace["uncovered_weeds"] = sorted(still)
    if still:
        idx = np.array(sorted(still), dtype=np.intp)
        room = space.turn_room(radius)
        d = shapely.distance(room, shapely.points(weeds.xy[idx])) if not room.is_empty else None
        trace["no_turn_room_weeds"] = (
            sorted(idx.tolist()) if d is None else idx[d > weeds.radius[idx]].tolist()
        )


def _resolve(
    poses: np.ndarray,
    pieces: list[_Piece],
    planner: JoinPlanner,
    trace: dict,
    joint: list[bool] | None = None,
    fixed_last: bool = False,
    slack_at: Callable[[np.ndarray], float | None] | None = None,
) -> tuple[np.ndarray, list[_Piece]]:
    """Plan every piece marked None, in route order (:class:`_Resolver` holds the steps).

    Piece i runs from pose i (fixed by then) to pose i+1, whose heading may change: first both
    headings kept (direct, then visibility detour); then pose i+1's heading chosen so that the
    direct joins into *and out of* it are admissible; then detours to any heading. When all that
    fails: a long piece is split at its visibility-polyline vertices (once); pose i's heading
    may be the culprit (e.g. facing the field edge too close to turn), so the previous piece is
    re-planned with it chosen jointly (at most MAX_BACKTRACKS times per piece); then a lattice
    path to pose i+2 that passes within pose i+1's slack (``slack_at``) replaces both pieces;
    then pose i+1 is skipped (at most MAX_SKIPS in a row), or, when it is the path's last pose,
    the path ends at pose i; or pose i itself is bypassed the same way or dropped (it cannot be
    driven through, e.g. in a concave corner); skipped weeds are re-covered by the caller. Only
    then is the piece left as it is and counted in ``trace["failed"]``. The last piece ends the
    path, so its end heading may face a boundary (``stop``). The start pose (index 0) never
    changes.
    """
    return _Resolver(poses, pieces, planner, trace, joint, fixed_last, slack_at).run()


class _Resolver:
    """The state of one :func:`_resolve` pass and its steps, tried in order on piece ``i``.

    Per piece (index i: pose i -> pose i+1): ``backtracks``, ``skips``, ``split``. Per end pose
    (index i: pose i+1): ``joint`` (its heading is bad: choose it with the joins into and out of
    it) and ``fixed`` (it must not be skipped). Each step returns True when it acted (and moved
    ``i`` where the next step starts), False to hand the piece to the next step.
    """

    def __init__(
        self,
        poses: np.ndarray,
        pieces: list[_Piece],
        planner: JoinPlanner,
        trace: dict,
        joint: list[bool] | None,
        fixed_last: bool,
        slack_at: Callable[[np.ndarray], float | None] | None,
    ) -> None:
        n = len(pieces)
        self.poses = poses.copy()
        self.pieces = pieces
        self.planner = planner
        self.trace = trace
        self.slack_at = slack_at
        self.joint = list(joint) if joint is not None else [False] * n
        self.fixed = [False] * n
        if fixed_last:
            self.fixed[-1] = True
        self.backtracks = [0] * n
        self.skips = [0] * n
        self.split = [False] * n
        self.drops = 0
        self.i = 0

    def run(self) -> tuple[np.ndarray, list[_Piece]]:
        steps = (
            self._direct,
            self._pair,
            self._free_heading,
            self._split_piece,
            self._backtrack,
            self._via_next,
            self._skip_next,
            self._end_before_last,
            self._via_prev,
            self._drop_prev,
            self._give_up,
        )
        for _ in range(10 * len(self.pieces) + 10):  # bounded: backtracks per piece, skips per pose
            if self.i >= len(self.pieces):
                break
            if self.pieces[self.i].samples is not None:
                self.i += 1
                continue
            for step in steps:
                if step():
                    break
        return self.poses, self.pieces

    # -- helpers -----------------------------------------------------------------------------

    def _ends(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Poses i, i+1 and i+2 (None when piece i is the last)."""
        i, poses = self.i, self.poses
        c = poses[i + 2] if i + 1 < len(self.pieces) else None
        return poses[i], poses[i + 1], c

    def _count(self, key: str) -> None:
        self.trace[key] = self.trace.get(key, 0) + 1

    def _remove_pose(self, k: int, piece: int) -> None:
        """Drop route pose k with the per-piece entries of ``piece`` (the piece after it, or
        before it when k is the last pose) and the per-end-pose entries of pose k."""
        self.poses = np.delete(self.poses, k, axis=0)
        for marks in (self.pieces, self.backtracks, self.skips, self.split):
            del marks[piece]
        del self.joint[k - 1], self.fixed[k - 1]

    # -- the steps, in order -------------------------------------------------------------------

    def _direct(self) -> bool:
        """Both headings kept: the direct join or a visibility detour."""
        i = self.i
        a, b, c = self._ends()
        if not self.joint[i] and c is not None and self.planner.trapped(b):
            self.joint[i] = True
        j = None if self.joint[i] else self.planner.join_fixed(a, b)
        if j is None:
            return False
        _set(self.pieces[i], j)
        self.i += 1
        return True

    def _pair(self) -> bool:
        """Pose i+1's heading chosen so that the joins into and out of it are admissible."""
        i = self.i
        a, b, c = self._ends()
        stop = c is None  # the path ends at b: any heading that reaches it will do
        both = self.planner.pair(a, b, c, skip_own=self.joint[i], stop=stop)
        if both is None:
            both = self.planner.pair(a, b, c, detours=True, skip_own=self.joint[i], stop=stop)
        if both is None:
            return False
        first, second = both
        _set(self.pieces[i], first)
        self.poses[i + 1, 2] = first.poses[-1, 2]
        if second is not None:
            _set(self.pieces[i + 1], second)
        self.i += 1
        return True

    def _free_heading(self) -> bool:
        """Any join into pose i+1 with any heading (the next piece is re-planned if it changed)."""
        i = self.i
        a, b, c = self._ends()
        j = self.planner.join(a, b, free_heading=True, skip_own=self.joint[i], stop=c is None)
        if j is None:
            return False
        _set(self.pieces[i], j)
        if abs(float(wrap_angle(j.poses[-1, 2] - self.poses[i + 1, 2]))) > 1e-9:
            self.poses[i + 1, 2] = j.poses[-1, 2]
            if i + 1 < len(self.pieces):
                self.pieces[i + 1].samples = None
        self.i += 1
        return True

    def _split_piece(self) -> bool:
        """Long or tangled: cut the piece at the vertices of its visibility polyline (new,
        skippable route poses) and resolve the shorter pieces one by one. Once per piece."""
        i = self.i
        if self.split[i]:
            return False
        self.split[i] = True
        a, b, _ = self._ends()
        poly = self.planner.polyline(a, b)
        if poly is None or len(poly) <= 2:
            return False
        mids = polyline_poses(poly, a[2], b[2])[1:-1]
        m = len(mids)
        self.poses = np.insert(self.poses, i + 1, mids, axis=0)
        self.pieces[i : i + 1] = [_todo() for _ in range(m + 1)]
        self.joint[i : i + 1] = [False] * (m + 1)
        self.backtracks[i : i + 1] = [0] * (m + 1)
        self.fixed[i : i + 1] = [False] * (m + 1)
        self.skips[i : i + 1] = [0] * (m + 1)
        self.split[i : i + 1] = [True] * (m + 1)
        self._count("split_pieces")
        return True

    def _backtrack(self) -> bool:
        """Pose i's heading may be the culprit: re-plan the previous piece choosing it jointly."""
        i = self.i
        if i == 0 or self.backtracks[i] >= MAX_BACKTRACKS:
            return False
        self.backtracks[i] += 1
        self.pieces[i - 1].samples = None
        self.joint[i - 1] = True
        self.i -= 1
        return True

    def _via_next(self) -> bool:
        """Before giving pose i+1 up: a lattice path a -> pose i+2 that still passes within the
        slack of pose i+1 (so its weeds stay covered)."""
        i = self.i
        if i + 1 >= len(self.pieces) or self.slack_at is None:
            return False
        a, b, c = self._ends()
        s_b = self.slack_at(b[:2])
        if s_b is None:
            return False
        j = self.planner.join_via(a, b, s_b, c)
        if j is None:
            return False
        self._remove_pose(i + 1, piece=i + 1)
        _set(self.pieces[i], j)
        self._count("via_pieces")
        self.i += 1
        return True

    def _skip_next(self) -> bool:
        """Skip pose i+1 (its weeds are re-covered afterwards): plan a -> pose i+2."""
        i = self.i
        if i + 1 >= len(self.pieces) or self.fixed[i] or self.skips[i] >= MAX_SKIPS:
            return False
        self.skips[i] += 1
        self._count("skipped_poses")
        self._remove_pose(i + 1, piece=i + 1)
        self.pieces[i] = _todo()
        return True

    def _end_before_last(self) -> bool:
        """The path's last pose cannot be reached (nothing comes after it to skip to): end the
        path at pose i; its weeds are re-covered by the caller, or left to spurs. Dropping the
        poses before it instead would only unwind the route."""
        i = self.i
        if i + 1 != len(self.pieces) or i == 0 or self.fixed[i]:
            return False
        self._count("skipped_poses")
        self._remove_pose(i + 1, piece=i)
        return True

    def _via_prev(self) -> bool:
        """Before dropping pose i: a lattice path pose i-1 -> pose i+1 that passes within the
        slack of pose i."""
        i = self.i
        if i == 0 or self.slack_at is None:
            return False
        a, b, _ = self._ends()
        s_a = self.slack_at(a[:2])
        if s_a is None:
            return False
        j = self.planner.join_via(self.poses[i - 1], a, s_a, b)
        if j is None:
            return False
        self._remove_pose(i, piece=i)
        _set(self.pieces[i - 1], j)
        self._count("via_pieces")
        return True

    def _drop_prev(self) -> bool:
        """Pose i itself cannot be driven through (e.g. deep in a concave corner, where no turn
        of radius R fits): drop it and join pose i-1 -> pose i+1."""
        i = self.i
        if i == 0 or self.fixed[i - 1] or self.drops >= len(self.pieces):
            return False
        self.drops += 1
        self._count("skipped_poses")
        self._remove_pose(i, piece=i)
        self.pieces[i - 1] = _todo()
        self.i -= 1
        return True

    def _give_up(self) -> bool:
        """Nothing cleared the piece: keep its plain Dubins join, counted as failed."""
        i = self.i
        self.trace["failed"] += 1
        fp = path_through(self.poses[i : i + 2], self.planner.radius)
        piece = self.pieces[i]
        piece.samples, piece.curvature, piece.via, piece.how = (
            fp.poses,
            fp.curvature,
            np.zeros((0, 3)),
            "failed",
        )
        self.i += 1
        return True


def _set(piece: _Piece, j) -> None:
    piece.samples, piece.curvature, piece.via, piece.how = (
        j.samples,
        j.curvature,
        j.poses[1:-1],
        j.how,
    )


def _assemble(poses: np.ndarray, pieces: list[_Piece]) -> Path:
    parts = [p.samples[:-1] for p in pieces[:-1]] + [pieces[-1].samples] if pieces else [poses[:1]]
    curvs = (
        [p.curvature[:-1] for p in pieces[:-1]] + [pieces[-1].curvature]
        if pieces
        else [np.zeros(1)]
    )
    return Path(poses=np.vstack(parts), curvature=np.concatenate(curvs))


def _insert_targets(
    poses: np.ndarray,
    pieces: list[_Piece],
    problem: Problem,
    params: PlanParams,
    lost: np.ndarray,
    path: Path,
    planner: JoinPlanner,
    hint: Path,
):
    """Give every lost weed a route pose at an admissible point within its r_i: on the input
    path ``hint`` where that covered it admissibly (so a replaced straight run comes back on
    its line), else the weed's nearest admissible point.

    The weeds are assigned to the replaced piece passing nearest to them and, per piece,
    ordered along it, then inserted one by one, each heading chosen (the input path's there
    first) so that its joins into and out of it are admissible (:meth:`JoinPlanner.pair`,
    detours allowed); failing that, the join into it is planned with the full machinery
    (:meth:`JoinPlanner.join`, lattice included); what is left goes to :func:`_resolve`.
    """
    targets, hint_yaw = _targets_on(hint, problem, params, lost)
    lengths = [len(p.samples) - 1 for p in pieces]
    owner = np.append(np.repeat(np.arange(len(pieces)), lengths), len(pieces) - 1)
    # A weed is lost because a piece was replaced: it goes back into the nearest replaced
    # piece (on dense routes, e.g. lawnmower rows 0.5 m apart, the nearest piece overall is
    # often a neighbouring run whose own coverage a new chain would break).
    replaced = np.array([p.how != "kept" for p in pieces] + [pieces[-1].how != "kept"])
    cand = np.flatnonzero(replaced[owner])
    if len(cand) == 0:
        cand = np.arange(len(owner))
    _, near_c = cKDTree(path.poses[cand, :2]).query(targets)
    nearest = cand[near_c]
    groups: dict[int, list[int]] = {}
    for k in np.argsort(nearest, kind="stable"):
        groups.setdefault(int(owner[nearest[k]]), []).append(int(k))
    new_poses = [poses[0]]
    new_pieces: list[_Piece] = []
    for i, piece in enumerate(pieces):
        if i not in groups:
            new_pieces.append(piece)
            new_poses.append(poses[i + 1])
            continue
        b = poses[i + 1]
        pts = targets[groups[i]]
        cur = poses[i]
        for k, t in zip(groups[i], pts, strict=True):
            yaw = hint_yaw[k] if np.isfinite(hint_yaw[k]) else path.poses[nearest[k], 2]
            goal = np.array([t[0], t[1], yaw])
            both = planner.pair(cur, goal, b, detours=True)
            first = _todo()
            if both is not None:
                _set(first, both[0])
                goal = both[0].poses[-1]
            else:
                # the full join machinery (lattice included) into the weed, any heading
                j = planner.join(cur, goal, free_heading=True)
                if j is not None:
                    _set(first, j)
                    goal = j.poses[-1]
            new_pieces.append(first)
            new_poses.append(goal)
            cur = goal
        new_pieces.append(_todo())
        new_poses.append(b)
    return np.vstack(new_poses), new_pieces


def _slack_function(xy: np.ndarray, r: np.ndarray):
    """slack(point) -> how far a path may pass from the point and still cover every weed the
    point covers (min of r_j - |point - w_j| over those weeds), or None if it covers none."""
    if len(xy) == 0:
        return lambda p: None
    tree = cKDTree(xy)
    r_max = float(r.max())

    def slack(p: np.ndarray) -> float | None:
        idx = tree.query_ball_point(np.asarray(p, dtype=float)[:2], r_max)
        if not idx:
            return None
        idx = np.asarray(idx, dtype=np.intp)
        s = r[idx] - np.hypot(*(xy[idx] - np.asarray(p)[:2]).T)
        s = s[s >= 0.0]
        return float(s.min()) if len(s) else None

    return slack


def _targets_on(
    hint: Path, problem: Problem, params: PlanParams, lost: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(targets (N, 2), headings (N,), NaN where none): the nearest point of ``hint`` to each
    weed where it is admissible and within r_i, else the weed's own admissible target."""
    weeds = problem.weeds
    xy = weeds.xy[lost]
    out = weed_targets(problem, params, lost)
    yaw = np.full(len(lost), np.nan)
    h = np.asarray(hint.poses, dtype=float)
    if len(h) < 2 or len(lost) == 0:
        return out, yaw
    _, k = cKDTree(h[:, :2]).query(xy)
    best_d = np.full(len(lost), np.inf)
    best_p = np.zeros((len(lost), 2))
    best_y = np.zeros(len(lost))
    for s0 in (np.clip(k - 1, 0, len(h) - 2), np.clip(k, 0, len(h) - 2)):
        a, b = h[s0, :2], h[s0 + 1, :2]
        ab = b - a
        den = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
        t = np.clip(np.einsum("ij,ij->i", xy - a, ab) / den, 0.0, 1.0)
        q = a + t[:, None] * ab
        d = np.hypot(*(xy - q).T)
        better = d < best_d
        best_d[better], best_p[better] = d[better], q[better]
        best_y[better] = np.arctan2(ab[better, 1], ab[better, 0])
    space = ObstacleSpace.of(problem, params)
    ok = (best_d <= weeds.radius[lost] - 1e-6) & space.admissible(best_p)
    out[ok] = best_p[ok]
    yaw[ok] = best_y[ok]
    return out, yaw


def _uncovered(xy: np.ndarray, r: np.ndarray, path_xy: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Indices (from ``index``) of the weeds the path polyline does not cover.

    The same rule as :func:`planner.geometry.within_reach` (distance <= r + COVER_EPS_M), but
    only the path pieces near a weed are measured: a piece with both ends farther than r + its
    length from the weed cannot come within r of it.
    """
    if len(index) == 0:
        return index
    h = np.hypot(*np.diff(path_xy, axis=0).T)
    reach = float(r.max()) + (float(h.max()) if len(h) else 0.0)
    # built for one ball query (sets of neighbours; the tree's shape does not matter)
    tree = cKDTree(path_xy, balanced_tree=False, compact_nodes=False)
    near = tree.query_ball_point(xy, reach)
    miss = np.zeros(len(index), dtype=bool)
    counts = np.array([len(c) for c in near])
    miss[counts == 0] = True
    has = np.flatnonzero(counts > 0)
    if len(has):
        owner = np.repeat(has, counts[has])
        samp = np.concatenate([np.asarray(near[k], dtype=np.intp) for k in has])
        # the pieces on both sides of each near sample
        lo = np.clip(samp - 1, 0, len(path_xy) - 2)
        hi = np.clip(samp, 0, len(path_xy) - 2)
        seg = np.concatenate([lo, hi])
        own = np.concatenate([owner, owner])
        if len(path_xy) >= 2:
            d = point_segment_distance(xy[own], path_xy[seg], path_xy[seg + 1])
        else:
            d = np.hypot(*(xy[own] - path_xy[0]).T)
        best = np.full(len(index), np.inf)
        np.minimum.at(best, own, d)
        miss[has] = best[has] > r[has] + COVER_EPS_M
    return index[miss]


def locate_route_samples(poses: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Index of the path sample at each route pose, non-decreasing along the route.

    A planner may thin its samples, so the first pass of the path within ``_LOCATE_TOL`` of a
    pose (at or after the previous match) stands for it, at its nearest sample; callers anchor
    pieces on that sample. Scans forward in growing windows, so the cost is linear.
    """
    out = np.empty(len(poses), dtype=np.intp)
    prev = 0
    m = len(samples)
    for i, q in enumerate(poses):
        window = 256
        found = -1
        while True:
            seg = samples[prev : prev + window, :2]
            d = np.hypot(seg[:, 0] - q[0], seg[:, 1] - q[1])
            hit = np.flatnonzero(d <= _LOCATE_TOL)
            if len(hit):
                run_end = hit[0]
                while run_end + 1 < len(d) and d[run_end + 1] <= _LOCATE_TOL:
                    run_end += 1
                if run_end + 1 < len(d) or prev + window >= m:
                    k = hit[0] + int(np.argmin(d[hit[0] : run_end + 1]))
                    found = prev + k
                    break
            if prev + window >= m:
                break
            window *= 4
        if found < 0:
            raise ValueError(f"route pose {i} at ({q[0]:.3f}, {q[1]:.3f}) is not on the path")
        out[i] = prev = found
    return out
