"""The camera in the loop: place each detection in the field, match it to a planned weed, and
refine that weed's position estimate.

An area target (a drone fix the plan sweeps, :mod:`planner.areas`) is *held* by the trigger
scheduler until the camera sees it: the tool never fires on a drone fix, only on a position
the camera refined. A detection (:class:`~link.can.protocol.CameraDetection`: offsets from the
tool centre) is placed with the estimated tool pose at its arrival and associated with the
most likely planned weed (the 2-D Gaussian likelihood of the detection given the weed's
estimate and its variance plus the measurement's) among those whose gate holds it:

- an area target's gate is its confidence disk (the plan's region radius) grown by three
  measurement sigmas, around the drone fix;
- a point weed's is three sigmas of the fix and the measurement together (a point weed is
  matched so its detections are not taken for a neighbour's, but its position is kept: an
  RTK fix is better than the camera).

The estimate of an area target is the inverse-variance weighted mean of its drone fix
(variance sigma^2 per axis) and every detection matched to it (variance = the frame's
PositionSigma^2 + ``pose_sigma_m``^2, the tool pose's share), i.e. a Kalman update of a static
2-D position with isotropic noise. Each update moves the weed in the scheduler
(:meth:`~mission.run.triggers.TriggerScheduler.move`), which also releases it.

An area target never seen by the end of the run is ``not_detected``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from link.can.protocol import CameraDetection
from mission.run.triggers import TriggerScheduler
from planner.params import RobotParams
from planner.plandoc import PlanDocument
from planner.problem import area_mask, confidence_radius, coverage_radius
from replay.logformat import RunLogWriter

Pose3 = tuple[float, float, float]
GATE_SIGMAS = 3.0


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
        self.var = np.maximum(sigma, 1e-3) ** 2
        self.seen = np.zeros(len(self.ids), dtype=int)  # detections matched per weed
        self.pose_var = pose_sigma_m**2
        self.min_confidence = min_confidence
        self.received = 0
        self.unmatched = 0

    def place(self, det: CameraDetection, tool: Pose3) -> tuple[float, float]:
        """The detection in the field, from the tool-centre pose."""
        x, y, yaw = tool
        c, s = math.cos(yaw), math.sin(yaw)
        return (x + det.along_m * c - det.lateral_m * s, y + det.along_m * s + det.lateral_m * c)

    def update(self, det: CameraDetection, tool: Pose3) -> Match | None:
        """Place, match and fold in one detection; None when its confidence is too low."""
        self.received += 1
        if det.confidence < self.min_confidence:
            return None
        px, py = self.place(det, tool)
        var_m = det.sigma_m**2 + self.pose_var
        sd_m = math.sqrt(var_m)
        d_prior = np.hypot(self.prior[:, 0] - px, self.prior[:, 1] - py)
        gate = np.where(
            self.area,
            self.region + GATE_SIGMAS * sd_m,
            GATE_SIGMAS * np.sqrt(self.var + var_m),
        )
        cand = np.flatnonzero(d_prior <= gate)
        if len(cand) == 0:
            self.unmatched += 1
            return Match(-1, px, py, math.nan, math.nan, math.nan)
        d2 = (self.est[cand, 0] - px) ** 2 + (self.est[cand, 1] - py) ** 2
        s = self.var[cand] + var_m
        # the most likely weed (2-D Gaussian negative log-likelihood, not the Mahalanobis
        # distance alone: that would give a detection 5 cm from a refined estimate to an
        # unseen neighbour whose 0.3 m fix is 0.3 m away)
        i = int(cand[np.argmin(d2 / s + 2.0 * np.log(s))])
        self.seen[i] += 1
        if self.area[i]:
            w_prior, w_meas = 1.0 / self.var[i], 1.0 / var_m
            self.est[i] = (self.est[i] * w_prior + np.array([px, py]) * w_meas) / (w_prior + w_meas)
            self.var[i] = 1.0 / (w_prior + w_meas)
        return Match(
            i, px, py, float(self.est[i, 0]), float(self.est[i, 1]), float(math.sqrt(self.var[i]))
        )

    def not_detected(self) -> list[str]:
        """Ids of the area targets the camera never saw."""
        return [self.ids[i] for i in np.flatnonzero(self.area & (self.seen == 0))]

    def counts(self) -> dict[str, int]:
        return {
            "area_targets": int(self.area.sum()),
            "detected": int((self.area & (self.seen > 0)).sum()),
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
) -> int | None:
    """The loop's hook for one CameraDetection: match it, move an area target in the
    scheduler (which releases it), log it (/camera/detection). Returns the index of the area
    target it moved, else None."""
    if pose is None:  # no tool pose yet: the detection cannot be placed
        return None
    m = book.update(det, pose)
    if m is None:
        return None
    moved = None
    if m.index >= 0 and book.area[m.index]:
        scheduler.move(m.index, (m.est_x, m.est_y))
        moved = m.index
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
