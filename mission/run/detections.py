"""The camera in the loop: place each detection in the field, match it to a planned weed, and
refine that weed's position estimate.

An area target (a drone fix the plan sweeps, :mod:`planner.areas`) is *held* by the trigger
scheduler until the camera sees it: the tool never fires on a drone fix, only on a position
the camera refined. A detection (:class:`~link.can.protocol.CameraDetection`: offsets from the
tool centre) is placed with the estimated tool pose at its arrival.

Association is in two steps, because in a cluster of drone fixes 0.3 m off one detection
alone cannot say which fix is its weed's, and handing detections out one at a time lets the
first weed seen take a neighbour's fix (then both estimates are swapped, and both triggers
miss):

1. *tracks*: a detection joins the nearest track (one seen weed: the inverse-variance mean of
   its detections) whose gate holds it (three sigmas of the track mean and the measurement
   together, at least ``TRACK_GATE_MIN_M``), else it starts a new track. The camera's 2 cm
   is far finer than the fixes' 0.3 m, so tracks separate weeds that the fixes cannot.
2. *tracks to weeds*: each new track re-solves a one-to-one assignment of the tracks to the
   planned weeds near it (the connected part of the gate graph, Hungarian method, scipy's
   ``linear_sum_assignment``) minimising the summed negative log-likelihood of the track
   means given the fixes (2-D Gaussian, variance sigma^2 + the track mean's; the likelihood
   and not the Mahalanobis distance alone, so a track 5 cm from an RTK fix is not given to a
   drone fix 0.3 m away). A weed's gate is its confidence disk (the plan's region radius)
   grown by three measurement sigmas for an area target, three sigmas of fix and track for a
   point weed. That is the most likely association of all the weeds seen so far, not of the
   first come; a later track can move a weed to another track (its estimate follows; an area
   target left without a track is held again unless it was triggered).

Point weeds are matched so their detections are not taken for a neighbour's, but keep their
position (an RTK fix is better than the camera). The estimate of an area target is the
inverse-variance weighted mean of its drone fix (variance sigma^2 per axis) and every
detection of its track (variance = the frame's PositionSigma^2 + ``pose_sigma_m``^2, the tool
pose's share), i.e. a Kalman update of a static 2-D position with isotropic noise.

An area target never seen by the end of the run is ``not_detected``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from geodesy import TopocentricFrame
from link.can.protocol import CameraDetection
from mission.run.triggers import TriggerScheduler
from planner.params import RobotParams
from planner.plandoc import PlanDocument
from planner.problem import area_mask, confidence_radius, coverage_radius
from replay.logformat import RunLogWriter

Pose3 = tuple[float, float, float]
GATE_SIGMAS = 3.0
TRACK_GATE_MIN_M = 0.1  # a track's gate: camera noise plus the tool pose's error, between passes


@dataclass(frozen=True)
class Match:
    """One detection as placed and matched (``index`` -1: no weed's gate holds it)."""

    index: int
    x: float
    y: float
    est_x: float
    est_y: float
    est_sigma_m: float


class DetectionBook:
    """Per-weed position estimates from the camera (see the module docstring)."""

    def __init__(
        self,
        plan: PlanDocument,
        robot: RobotParams,
        *,
        pose_sigma_m: float = 0.03,
        min_confidence: float = 0.5,
    ) -> None:
        weeds = plan.weeds
        self.ids = [w.id for w in weeds]
        self.prior = np.array([[w.x, w.y] for w in weeds], dtype=float).reshape(-1, 2)
        sigma = np.array([w.sigma for w in weeds], dtype=float)
        unreachable = plan.unreachable_ids()
        listed = np.array([w in unreachable for w in self.ids], dtype=bool)
        self.area = area_mask(sigma, coverage_radius(sigma, robot), robot) & ~listed
        self.region = np.where(self.area, confidence_radius(sigma, robot.area_confidence), 0.0)
        self.est = self.prior.copy()
        self.prior_var = np.maximum(sigma, 1e-3) ** 2
        self.var = self.prior_var.copy()
        self.seen = np.zeros(len(self.ids), dtype=int)  # detections of the weed's track
        self.track_of = np.full(len(self.ids), -1, dtype=int)  # weed -> track
        self.ever = np.zeros(len(self.ids), dtype=bool)  # ever given a track (seen)
        # tracks: sum of xy / var, sum of 1 / var, detections, the weed it is assigned to
        self._t_sum = np.zeros((0, 2))
        self._t_w = np.zeros(0)
        self._t_n = np.zeros(0, dtype=int)
        self._t_weed = np.zeros(0, dtype=int)
        self._banned: set[tuple[int, int]] = set()  # (track, weed): the tool missed it there
        self._pinned: set[int] = set()  # extracted at their track: theirs for good
        self._tree = cKDTree(self.prior) if len(self.prior) else None
        self._max_gate = float(self.region.max(initial=0.0)) + 1.0
        self.pose_var = pose_sigma_m**2
        self.min_confidence = min_confidence
        self.received = 0
        self.unmatched = 0
        self.changed: set[int] = set()  # weeds whose estimate or track changed (on_detection)

    def place(self, det: CameraDetection, tool: Pose3) -> tuple[float, float]:
        """The detection in the field, from the tool-centre pose."""
        x, y, yaw = tool
        c, s = math.cos(yaw), math.sin(yaw)
        return (x + det.along_m * c - det.lateral_m * s, y + det.along_m * s + det.lateral_m * c)

    def update(self, det: CameraDetection, tool: Pose3) -> Match | None:
        """Place, track, match and fold in one detection; None when its confidence is too
        low. The weeds whose estimate changed are added to ``changed``."""
        self.received += 1
        if det.confidence < self.min_confidence:
            return None
        px, py = self.place(det, tool)
        var_m = det.sigma_m**2 + self.pose_var
        k = self._track(px, py, var_m)
        i = int(self._t_weed[k])
        if i < 0:
            self.unmatched += 1
            return Match(-1, px, py, math.nan, math.nan, math.nan)
        self._refresh(i)
        return Match(
            i, px, py, float(self.est[i, 0]), float(self.est[i, 1]), float(math.sqrt(self.var[i]))
        )

    def _track(self, px: float, py: float, var_m: float) -> int:
        """The track the detection joins (a new one re-solves the assignment near it)."""
        if len(self._t_w):
            mean = self._t_sum / self._t_w[:, None]
            d = np.hypot(mean[:, 0] - px, mean[:, 1] - py)
            gate = np.maximum(GATE_SIGMAS * np.sqrt(1.0 / self._t_w + var_m), TRACK_GATE_MIN_M)
            d[d > gate] = np.inf
            k = int(np.argmin(d))
            if np.isfinite(d[k]):
                self._t_sum[k] += np.array([px, py]) / var_m
                self._t_w[k] += 1.0 / var_m
                self._t_n[k] += 1
                return k
        self._t_sum = np.vstack([self._t_sum, [[px / var_m, py / var_m]]])
        self._t_w = np.append(self._t_w, 1.0 / var_m)
        self._t_n = np.append(self._t_n, 1)
        self._t_weed = np.append(self._t_weed, -1)
        k = len(self._t_w) - 1
        self._assign(k)
        return k

    def _gated(self, k: int) -> np.ndarray:
        """The weeds whose gate holds track ``k``'s mean."""
        if self._tree is None:
            return np.zeros(0, dtype=int)
        m = self._t_sum[k] / self._t_w[k]
        near = np.asarray(self._tree.query_ball_point(m, self._max_gate), dtype=int)
        if len(near) == 0:
            return near
        t_var = 1.0 / self._t_w[k]
        d = np.hypot(*(self.prior[near] - m).T)
        gate = np.where(
            self.area[near],
            self.region[near] + GATE_SIGMAS * math.sqrt(t_var),
            GATE_SIGMAS * np.sqrt(self.prior_var[near] + t_var),
        )
        return near[d <= gate]

    def _assign(self, k0: int, limit: int = 60) -> None:
        """Re-solve the tracks-to-weeds assignment over the part of the gate graph that
        holds track ``k0`` (at most ``limit`` tracks: a bound, never reached in a field)."""
        tracks, weeds = [k0], set()
        edges: dict[int, np.ndarray] = {}
        todo = [k0]
        while todo and len(tracks) <= limit:
            k = todo.pop()
            edges[k] = np.array([i for i in self._gated(k) if i not in self._pinned], dtype=int)
            for i in edges[k]:
                if i in weeds:
                    continue
                weeds.add(int(i))
                j = int(self.track_of[i])
                if j >= 0 and j not in edges and j not in todo:
                    tracks.append(j)
                    todo.append(j)
        for k in todo:  # (over the limit: their current weed stays theirs)
            edges[k] = np.array([self._t_weed[k]] if self._t_weed[k] >= 0 else [], dtype=int)
            weeds.update(int(i) for i in edges[k])
        if not weeds:
            return
        cols = sorted(weeds)
        col = {i: c for c, i in enumerate(cols)}
        big = 1e9
        cost = np.full((len(tracks), len(cols)), big)
        for r, k in enumerate(tracks):
            m = self._t_sum[k] / self._t_w[k]
            t_var = 1.0 / self._t_w[k]
            for i in edges[k]:
                if (k, int(i)) in self._banned:
                    continue
                sv = self.prior_var[i] + t_var
                d2 = float(np.sum((self.prior[i] - m) ** 2))
                cost[r, col[int(i)]] = d2 / sv + 2.0 * math.log(sv)
        rows, cs = linear_sum_assignment(cost)
        new = {tracks[r]: cols[c] for r, c in zip(rows, cs, strict=True) if cost[r, c] < big}
        for k in tracks:
            old = int(self._t_weed[k])
            i = new.get(k, -1)
            if old == i:
                continue
            if old >= 0 and self.track_of[old] == k:
                self.track_of[old] = -1
                self._refresh(old)
            self._t_weed[k] = i
        for k, i in new.items():
            if self.track_of[i] != k:
                self.track_of[i] = k
                self._refresh(i)

    def on_extracted(self, i: int) -> None:
        """The tool extracted weed ``i`` at its estimate: its track is its own for good (a
        later assignment must not hand it to a neighbour)."""
        if self.track_of[i] >= 0:
            self._pinned.add(int(i))

    def on_missed(self, i: int) -> bool:
        """The tool answered ``missed`` for weed ``i``, triggered at its track's estimate:
        maybe the track is another weed's (two fixes of a cluster taken the wrong way round).
        If the assignment without that pair gives the track to another weed, keep it so
        (weed ``i`` then takes another track, or none: then it is an unseen area target
        again, swept by the revisit); if no other weed would take the track, the weed was
        there and the tool missed it anyway (it is revisited there). True when the
        assignment changed (the weeds in ``changed``)."""
        k = int(self.track_of[i])
        if k < 0 or not self.area[i]:
            return False
        self._banned.add((k, i))
        self._assign(k)
        if self._t_weed[k] < 0:  # no other explanation: undo
            self._banned.discard((k, i))
            self._assign(k)
            return False
        return True

    def _refresh(self, i: int) -> None:
        """Weed ``i``'s estimate from its fix and its track (its fix alone without one)."""
        k = int(self.track_of[i])
        self.seen[i] = int(self._t_n[k]) if k >= 0 else 0
        self.ever[i] |= k >= 0
        if self.area[i]:
            w0 = 1.0 / self.prior_var[i]
            if k >= 0:
                w = w0 + self._t_w[k]
                self.est[i] = (self.prior[i] * w0 + self._t_sum[k]) / w
                self.var[i] = 1.0 / w
            else:
                self.est[i] = self.prior[i]
                self.var[i] = self.prior_var[i]
        self.changed.add(i)

    def refined(self, robot: RobotParams) -> np.ndarray:
        """Indices of the area targets whose estimate one tool pass now covers (the posterior
        sigma gives r_i > 0): a revisit plans them as point weeds at their estimate."""
        sd = np.sqrt(self.var)
        ok = self.area & (self.seen > 0) & (coverage_radius(sd, robot) > 0)
        return np.flatnonzero(ok)

    def refined_plan(self, plan: PlanDocument, robot: RobotParams, frame: TopocentricFrame):
        """``plan`` with every refined area target (:meth:`refined`) moved to its estimate,
        with its posterior sigma: a plan for the rest made from it brings the tool over the
        weed where the camera saw it, not over the drone fix's region again. Weeds never seen
        keep their fix and sigma (they are swept again)."""
        idx = self.refined(robot)
        if len(idx) == 0:
            return plan
        lat, lon, _ = frame.to_geodetic(self.est[idx, 0], self.est[idx, 1])
        weeds = list(plan.weeds)
        for k, i in enumerate(idx):
            weeds[i] = replace(
                weeds[i],
                x=float(self.est[i, 0]),
                y=float(self.est[i, 1]),
                lat=float(lat[k]),
                lon=float(lon[k]),
                sigma=float(math.sqrt(self.var[i])),
                radius=float(coverage_radius(np.sqrt(self.var[i : i + 1]), robot)[0]),
            )
        return replace(plan, weeds=tuple(weeds))

    def not_detected(self) -> list[str]:
        """Ids of the area targets the camera never saw (no detection was ever theirs; as
        ``mission analyze`` counts them)."""
        return [self.ids[i] for i in np.flatnonzero(self.area & ~self.ever)]

    def counts(self) -> dict[str, int]:
        return {
            "area_targets": int(self.area.sum()),
            "detected": int((self.area & self.ever).sum()),
            "detections": self.received,
            "unmatched": self.unmatched,
        }


def on_detection(
    book: DetectionBook,
    det: CameraDetection,
    pose: Pose3 | None,
    scheduler: TriggerScheduler,
    log: RunLogWriter | None,
    t: float,
) -> list[int]:
    """The loop's hook for one CameraDetection: match it, move the area targets whose
    estimate changed in the scheduler (one given a track is released, one left without a
    track held again at its fix unless it was triggered), log it (/camera/detection).
    Returns the indices of the area targets it moved."""
    if pose is None:  # no tool pose yet: the detection cannot be placed
        return []
    book.changed.clear()
    m = book.update(det, pose)
    if m is None:
        return []
    moved = apply_changes(book, scheduler)
    if log is not None:
        log.detection(
            t=t,
            weed_index=m.index,
            weed_id=book.ids[m.index] if m.index >= 0 else "",
            along_mm=round(1000 * det.along_m, 1),
            lateral_mm=round(1000 * det.lateral_m, 1),
            confidence=det.confidence,
            x=m.x,
            y=m.y,
            est_x=m.est_x,
            est_y=m.est_y,
            est_sigma_m=m.est_sigma_m,
        )
    return moved


def apply_changes(book: DetectionBook, scheduler: TriggerScheduler) -> list[int]:
    """Move the area targets in ``book.changed`` in the scheduler: one with a track to its
    estimate (released), one without back to its fix, held (unless it was triggered).
    Returns their indices."""
    moved = []
    for i in sorted(book.changed):
        if not book.area[i]:
            continue
        if book.track_of[i] >= 0:
            scheduler.move(i, (float(book.est[i, 0]), float(book.est[i, 1])))
            moved.append(i)
        elif not scheduler.fired[i]:
            scheduler.hold(i, (float(book.prior[i, 0]), float(book.prior[i, 1])))
            moved.append(i)
    return moved
