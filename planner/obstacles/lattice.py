"""Lattice graph over (x, y, heading) and A* through it (thesis §3.3, Algorithm 10).

The thesis grows a graph from the robot pose: each node spawns children one step length away
at the two extreme angles of the vision cone, generation after generation, cells of the grid
de-duplicating nodes, until the goal (a salient point) is in the graph; A* then takes the
shortest path. Here a node's children are constant-curvature arcs of one step length turning by
the extreme angles (curvature +-angle/step, never tighter than 1/R), optionally plus a straight
child and the tightest turns (+-1/R) -- the set is a parameter. The graph is grown lazily by the
A* itself (the generations it would build up front are the A* frontier), with the (weighted)
straight-line distance to the goal as heuristic, nodes closed per (cell, heading bin), and every
expansion collision-checked on its sampled arc. A goal is reached either when a node lies within
``goal_tol`` of a goal position (the thesis's salient point) or when a Dubins "shot" from a node
to a goal pose is obstacle-free (so the result ends exactly on the goal pose).

The automatic step length (thesis: a straight line fitted to experiments, step proportional to
the distance to the salient point) is :func:`auto_step`; ``step_reductions`` retries with
shorter steps when the goal is not found within ``max_generations``.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from planner import dubins
from planner.obstacles.cspace import ObstacleSpace
from planner.params import ObstacleParams
from planner.path import PATH_STEP_M

_HEADING_BINS = 72  # closed-set heading resolution (5 degrees)
_COARSE_STEP_M = 0.4  # first-pass sampling of a Dubins shot
_SHOT_GAIN_M = 0.5  # a shot is tried when a node is this much closer to the goal than before


@dataclass(frozen=True)
class LatticeResult:
    poses: np.ndarray  # (K, 3) node poses from the start to the reached goal, both included
    samples: np.ndarray  # (M, 3) the sampled path through them
    curvature: np.ndarray  # (M,) signed curvature of the piece starting at each sample
    expansions: int
    generations: int  # depth of the reached node
    step: float


def auto_step(distance_m: float, params: ObstacleParams) -> float:
    """Step length from the distance to the goal (thesis §3.3, its linear step-length model).

    The line is chosen so that the goal lies about ``max_generations / 2`` steps away (sparse
    far from the goal, leaving generations to densify near it), floored at ``min_step_m``.
    """
    return max(params.min_step_m, 2.0 * float(distance_m) / max(params.max_generations, 1))


def _primitive_table(curvatures: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples of every primitive in the frame of its start pose: (P, S, 3), and end poses (P, 3)."""
    n = max(int(math.ceil(step / PATH_STEP_M)), 1)
    s = np.linspace(0.0, step, n + 1)[1:]
    zero = np.zeros(3)
    samples = np.stack([dubins.advance(zero, np.full_like(s, k), s) for k in curvatures])
    return samples, samples[:, -1, :]


def _compose(pose: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Local poses (..., 3) expressed in the frame of ``pose`` -> world poses."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    out = np.empty_like(local)
    out[..., 0] = pose[0] + c * local[..., 0] - s * local[..., 1]
    out[..., 1] = pose[1] + s * local[..., 0] + c * local[..., 1]
    out[..., 2] = pose[2] + local[..., 2]
    return out


@dataclass(frozen=True)
class LatticeSpec:
    """How one search grows the lattice and when it stops.

    ``curvatures`` are the primitives (each one ``step`` long, none tighter than 1/``radius``);
    nodes are closed per (``cell``, heading bin). The heuristic is ``weight`` times the
    straight-line distance to the nearest goal: with ``weight`` 1 the search is A* proper
    (shortest over the lattice); above 1 it is weighted A*, much faster in clutter and at most
    ``weight`` times longer. With ``shot`` a goal pose is reached by an obstacle-free Dubins path
    of ``radius`` (tried every ``shot_every``-th expansion and whenever a node gets closer);
    with ``goal_tol`` a node within that distance of a goal position is a goal (heading free).
    ``max_expansions`` and ``max_generations`` bound the search.
    """

    radius: float
    curvatures: tuple[float, ...]  # signed, 1/m: a hashable value, read as an array once
    step: float
    cell: float
    max_expansions: int = 4000
    max_generations: int | None = None
    goal_tol: float | None = None
    shot: bool = True
    shot_every: int = 8
    weight: float = 1.5


@dataclass
class _Tree:
    """The searched nodes, one list entry per node (index = node id)."""

    poses: list[np.ndarray]
    parent: list[int]
    prim: list[int]  # primitive that reached the node (-1: the start)
    depth: list[int]
    g_cost: list[float]
    h_of: list[float]
    passed: list[bool]  # has the path to the node passed the via point?

    def add(self, pose, parent: int, prim: int, g: float, h: float, passed: bool) -> int:
        self.poses.append(pose)
        self.parent.append(parent)
        self.prim.append(prim)
        self.depth.append(self.depth[parent] + 1 if parent >= 0 else 0)
        self.g_cost.append(g)
        self.h_of.append(h)
        self.passed.append(passed)
        return len(self.poses) - 1


def search(
    start: np.ndarray,
    goals: np.ndarray,
    space: ObstacleSpace,
    spec: LatticeSpec,
    via: tuple[np.ndarray, float] | None = None,
) -> LatticeResult | None:
    """A* from ``start`` to any of ``goals`` (G, 3) over the lattice ``spec``; None when not
    found.

    With ``via = (point, r)`` the path must pass within r of the point on its way (a weed to
    cover): the state carries a "passed" flag, closed per (cell, heading, flag), and only a
    path that has passed (or whose final shot passes) ends the search.
    """
    return _Search(start, goals, space, spec, via).run()


class _Search:
    """One A* run: the tree grown so far, its frontier (``heap``), the closed (cell, heading,
    passed) states and the goal tests. The steps of a node are :meth:`_goal_from` (does it end
    the search?) and :meth:`_expand` (its admissible children onto the frontier)."""

    def __init__(
        self,
        start: np.ndarray,
        goals: np.ndarray,
        space: ObstacleSpace,
        spec: LatticeSpec,
        via: tuple[np.ndarray, float] | None,
    ) -> None:
        start = np.asarray(start, dtype=float).reshape(3)
        self.goals = np.asarray(goals, dtype=float).reshape(-1, 3)
        curv = np.asarray(spec.curvatures, dtype=float)
        if np.any(np.abs(curv) > 1.0 / spec.radius + 1e-12):
            raise ValueError("lattice primitives must not turn tighter than the turning radius")
        self.space = space
        self.spec = spec
        self.local, _ = _primitive_table(curv, spec.step)
        self.key = _cell_key(spec.cell)
        self.via: tuple[np.ndarray, float] | None = None
        self.via_to_goal = 0.0
        if via is not None:
            vxy = np.asarray(via[0], dtype=float).reshape(2)
            self.via = (vxy, float(via[1]))
            self.via_to_goal = float(np.hypot(*(self.goals[:, :2] - vxy).T).min())
        passed0 = self.via is None or float(np.hypot(*(start[:2] - self.via[0]))) <= self.via[1]
        h_start = self._heuristic(start, passed0)
        self.tree = _Tree([start], [-1], [-1], [0], [0.0], [h_start], [passed0])
        self.heap = [(h_start, 0, 0)]
        self.best_h = np.inf  # the least heuristic a shot was tried from
        self.closed: set[tuple[int, int, int, bool]] = set()
        self.expansions = 0

    def run(self) -> LatticeResult | None:
        while self.heap and self.expansions < self.spec.max_expansions:
            _, _, node = heapq.heappop(self.heap)
            k = (*self.key(self.tree.poses[node]), self.tree.passed[node])
            if k in self.closed:
                continue
            self.closed.add(k)
            self.expansions += 1
            found = self._goal_from(node)
            if found is not None:
                return found
            self._expand(node)
        return None

    def _heuristic(self, p: np.ndarray, passed: bool) -> float:
        """Weighted straight-line distance from pose p to the nearest goal (through the via
        point while it is not passed)."""
        weight, goals = self.spec.weight, self.goals
        p = np.asarray(p, dtype=float).reshape(-1, 1, 3)
        if not passed:
            vxy, vr = self.via
            d = np.maximum(np.hypot(p[:, 0, 0] - vxy[0], p[:, 0, 1] - vxy[1]) - vr, 0.0)
            return float((weight * (d + self.via_to_goal))[0])
        d = np.hypot(p[..., 0] - goals[None, :, 0], p[..., 1] - goals[None, :, 1]).min(axis=1)
        return float((weight * d)[0])

    def _goal_from(self, node: int) -> LatticeResult | None:
        """The result if the node ends the search: within ``goal_tol`` of a goal position, or
        by an obstacle-free Dubins shot to a goal pose. Shots are the costly part: one is tried
        from every node that gets closer to a goal than any before, and from every
        ``shot_every``-th node (only those while the via point is still to be passed, as the
        shot may pass it itself)."""
        tree, spec = self.tree, self.spec
        p = tree.poses[node]
        tick = self.expansions % spec.shot_every == 1
        if not tree.passed[node]:
            if spec.shot and tick:
                tail = _shoot(p, self.goals, self.space, spec.radius, via=self.via)
                if tail is not None:
                    return self._result(node, tail)
            return None
        if spec.goal_tol is not None:
            near = np.hypot(self.goals[:, 0] - p[0], self.goals[:, 1] - p[1]) <= spec.goal_tol
            if near.any():
                return self._result(node, None)
        if spec.shot and (tree.h_of[node] < self.best_h - _SHOT_GAIN_M * spec.weight or tick):
            self.best_h = min(self.best_h, tree.h_of[node])
            tail = _shoot(p, self.goals, self.space, spec.radius)
            if tail is not None:
                return self._result(node, tail)
        return None

    def _expand(self, node: int) -> None:
        """Push the node's admissible, not yet closed children (none past ``max_generations``)."""
        tree, spec = self.tree, self.spec
        if spec.max_generations is not None and tree.depth[node] >= spec.max_generations:
            return
        via = None if tree.passed[node] else self.via
        kids = _children(tree.poses[node], self.local, self.space, self.closed, self.key, via)
        g = tree.g_cost[node] + spec.step
        for j, child, hit in kids:
            new = tree.add(child, node, j, g, self._heuristic(child, hit), hit)
            heapq.heappush(self.heap, (g + tree.h_of[new], new, new))

    def _result(self, node: int, tail) -> LatticeResult:
        return _result(self.tree, node, self.local, tail, self.expansions, self.spec.step)


def _cell_key(cell: float):
    """(x cell, y cell, heading bin) of a pose: the closed-set key."""
    bin_w = 2.0 * math.pi / _HEADING_BINS

    def key(p: np.ndarray) -> tuple[int, int, int]:
        return (
            int(math.floor(p[0] / cell)),
            int(math.floor(p[1] / cell)),
            int(math.floor((p[2] % (2 * math.pi)) / bin_w)),
        )

    return key


def _children(p, local, space: ObstacleSpace, closed, key, via):
    """[(primitive, child pose, passed)] of the admissible, not yet closed primitives from p;
    ``via`` (point, r) while the via point is still to be passed, else None."""
    world = _compose(p, local)  # (P, S, 3)
    ok = space.admissible(world[..., :2].reshape(-1, 2)).reshape(world.shape[:2]).all(axis=1)
    if via is None:
        hits = np.ones(len(ok), dtype=bool)
    else:
        vxy, vr = via
        hits = (np.hypot(world[..., 0] - vxy[0], world[..., 1] - vxy[1]) <= vr).any(axis=1)
    kids = []
    for j in np.flatnonzero(ok):
        child = world[j, -1].copy()
        child[2] = float(dubins.wrap_angle(child[2]))
        if (*key(child), bool(hits[j])) not in closed:
            kids.append((int(j), child, bool(hits[j])))
    return kids


def _shoot(
    p: np.ndarray,
    goals: np.ndarray,
    space: ObstacleSpace,
    radius: float,
    tries: int = 2,
    via: tuple[np.ndarray, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Shortest obstacle-free Dubins path from p to one of the goals: (goal, samples, curv);
    with ``via`` it must also pass within r of the via point."""
    sol = dubins.shortest(np.broadcast_to(p, goals.shape), goals, radius)
    for g in np.argsort(sol.length)[:tries]:
        coarse, _ = dubins.sample(p, int(sol.word[g]), sol.segments[g], radius, _COARSE_STEP_M)
        if not space.admissible(coarse[:, :2]).all():
            continue
        samples, curv = dubins.sample(p, int(sol.word[g]), sol.segments[g], radius, PATH_STEP_M)
        if via is not None:
            vxy, vr = via
            if not (np.hypot(samples[:, 0] - vxy[0], samples[:, 1] - vxy[1]) <= vr).any():
                continue
        if space.admissible(samples[:, :2]).all():
            return goals[g], samples, curv
    return None


def _result(tree: _Tree, node: int, local, tail, expansions: int, step: float) -> LatticeResult:
    poses, parent, prim = tree.poses, tree.parent, tree.prim
    chain = [node]
    while parent[chain[-1]] >= 0:
        chain.append(parent[chain[-1]])
    chain = chain[::-1]
    pieces = [poses[chain[0]][None, :]]
    curvs = []
    for a, b in zip(chain[:-1], chain[1:], strict=True):
        seg = _compose(poses[a], local[prim[b]])
        k = local[prim[b], -1, 2] / step  # constant curvature of the primitive
        curvs.append(np.full(len(seg), k))
        pieces.append(seg)
    node_poses = np.vstack([poses[i] for i in chain])
    samples = np.vstack(pieces)
    curvature = np.concatenate([curvs[0][:1] if curvs else [0.0], *curvs]) if curvs else np.zeros(1)
    # curvature[i] belongs to the piece starting at sample i: shift by one
    curvature = np.append(curvature[1:], curvature[-1])
    if tail is not None:
        goal, ts, tc = tail
        samples = np.vstack([samples[:-1], ts])
        curvature = np.concatenate([curvature[:-1], tc])
        node_poses = np.vstack([node_poses, goal])
    samples[:, 2] = dubins.wrap_angle(samples[:, 2])
    node_poses[:, 2] = dubins.wrap_angle(node_poses[:, 2])
    return LatticeResult(node_poses, samples, curvature, expansions, tree.depth[node], step)
