"""The plan's weeds as the run tracks them: ids, positions, and what the tool answered.

One book both policies read (a weed the tool answered for is neither slowed for nor
triggered again) and the summary counts from.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from link.can.tool_client import Outcome, TriggerOutcome
from mission.replan import DONE_REASON
from planner.plandoc import PlanDocument

MAX_REJECTIONS = 3  # a weed the tool rejected is triggered again this often at most


class WeedBook:
    def __init__(self, plan: PlanDocument) -> None:
        weeds = plan.weeds
        self.ids = [w.id for w in weeds]
        self.xy = np.array([[w.x, w.y] for w in weeds], dtype=float).reshape(-1, 2)
        self.done = np.zeros(len(self.xy), dtype=bool)  # the tool answered
        self.rejections: Counter = Counter()  # REJECTED answers per weed index
        self.extracted: set[str] = set()  # weed ids the tool reported extracted
        # weed ids an earlier run's tool reported extracted (mission run --resume): never
        # triggered again, whatever the geometry says
        self.extracted_before: set[str] = set()
        self.replan(plan)

    def replan(self, plan: PlanDocument, extracted_before: set[str] | frozenset = frozenset()):
        """Follow ``plan`` from now on: a plan for the rest of this mission (the same weeds in
        the same order, mission.replan). Its weeds listed ``extracted`` and
        ``extracted_before`` are done for good."""
        if [w.id for w in plan.weeds] != self.ids:
            raise ValueError("a plan for the rest must keep the mission's weeds, in order")
        self.planned_wp = planned_pass(plan, self.xy)  # waypoint of the closest pass
        # the weeds the plan cannot cover (a weed listed done is not among them: counted
        # where it was extracted), and how many it covers
        self.unreachable = {u.id for u in plan.unreachable if u.reason != DONE_REASON}
        self.reachable = len(self.ids) - len(plan.unreachable)
        self.extracted_before |= set(extracted_before)
        self.extracted_before |= {u.id for u in plan.unreachable if u.reason == DONE_REASON}
        for i, wid in enumerate(self.ids):
            if wid in self.extracted_before:
                self.done[i] = True

    def may_trigger(self, index: int) -> bool:
        """False for a weed the tool has reported extracted, in this run or an earlier one:
        the last guard before a trigger frame leaves (planning already left them out)."""
        wid = self.wid(index)
        return wid not in self.extracted and wid not in self.extracted_before

    def again(self, index: int) -> None:
        """A revisit pass: weed ``index`` is to be triggered once more (never an extracted one)."""
        if self.may_trigger(index):
            self.done[index] = False
            self.rejections.pop(index, None)

    def __len__(self) -> int:
        return len(self.ids)

    def wid(self, index: int) -> str:
        return self.ids[index] if 0 <= index < len(self.ids) else f"#{index}"

    def record(self, o: TriggerOutcome) -> bool:
        """Book the tool's final answer; True when the weed may be triggered again (the tool
        never acted on it: honest, no ground truth involved; a few times at most)."""
        if o.outcome == Outcome.EXTRACTED:
            self.extracted.add(o.weed_id)
        if not 0 <= o.weed_index < len(self.done):
            return False
        if o.outcome == Outcome.REJECTED and self.rejections[o.weed_index] < MAX_REJECTIONS:
            self.rejections[o.weed_index] += 1
            return True
        self.done[o.weed_index] = True  # no need to pass it slowly any more
        return False

    def extracted_reachable(self) -> int:
        return len(self.extracted - self.unreachable)


def planned_pass(plan: PlanDocument, weeds_xy: np.ndarray) -> np.ndarray:
    """For each weed, the plan waypoint that ends the leg passing closest to it.

    Each weed's nearest leg comes from a spatial index over the legs (the first of equally
    near ones), then its arc length along the path as ``line_locate_point`` on the whole
    line gives it. That call alone, as this did before, visits every leg for every weed:
    10^5 x 3 x 10^5 at field scale, which kept ``mission run`` busy for over 20 min before
    its first upload (75 s of CPU at 20 000 weeds, now 1 s). A weed exactly on a waypoint
    may go to the other of its two legs than before, by rounding: 1 of the 3000 weeds of
    the segment benchmark's plan, 9 of the 20 000 (one waypoint earlier)."""
    import shapely

    wps = plan.waypoints
    n = len(weeds_xy)
    if len(wps) < 2 or n == 0:
        return np.zeros(n, dtype=int)
    xy = plan.waypoint_xy()
    d = np.diff(xy, axis=0)
    seg_len = np.hypot(*d.T)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    legs = shapely.linestrings(np.stack([xy[:-1], xy[1:]], axis=1))
    w = np.asarray(weeds_xy, dtype=float).reshape(-1, 2)
    which, leg = shapely.STRtree(legs).query_nearest(shapely.points(w), all_matches=True)
    first = np.full(n, len(legs), dtype=np.intp)
    np.minimum.at(first, which, leg)  # the first of the equally near legs
    l2 = seg_len[first] ** 2
    t = np.einsum("ij,ij->i", w - xy[first], d[first]) / np.where(l2 > 0, l2, 1.0)
    # the arc length of the nearest point, as line_locate_point gives it (a leg's end: the
    # next leg's start)
    s = np.where(t >= 1.0, cum[first + 1], cum[first] + np.clip(t, 0.0, 1.0) * seg_len[first])
    return np.minimum(np.searchsorted(cum, s, side="right"), len(wps) - 1).astype(int)
