"""What happened to each weed: planned, triggered, acknowledged, extracted, or missed and why.

Inputs are the plan's weeds and the logged /tool/trigger and /tool/status messages, plus the
driven tool-centre track (to tell "never reached" from "passed but not triggered"). The
reasons are defined in ``docs/analysis.md``; every planned weed that is not extracted gets
exactly one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geodesy.frames import along_lateral
from planner.geometry import distance_to_polyline
from planner.params import RobotParams
from planner.plandoc import PlanDocument
from replay.logformat import Table

# Missed reasons, in the order a weed is checked for them.
NEVER_REACHED = "never_reached"  # no trigger, and the tool never came within reach
NOT_TRIGGERED = "not_triggered"  # no trigger although the tool passed within reach
NO_ACK = "no_ack"  # triggered, but the tool never answered with a result
TOOL_FAULT = "tool_fault"  # the tool answered fault
REJECTED = "rejected"  # the tool refused (busy or disarmed)
OUT_OF_REACH = "out_of_reach"  # the tool actuated and missed; the logged pose had it out of reach
TOOL_MISSED = "tool_missed"  # the tool actuated and missed although the logged pose had it in reach
REASONS = (NEVER_REACHED, NOT_TRIGGERED, NO_ACK, TOOL_FAULT, REJECTED, OUT_OF_REACH, TOOL_MISSED)

FINAL_RESULTS = ("extracted", "missed", "fault", "rejected", "no_ack")


@dataclass(frozen=True)
class WeedOutcomes:
    """Per-weed arrays in the plan's weed order, and the counts the summary reports."""

    ids: tuple[str, ...]
    xy: np.ndarray  # (N, 2)
    planned: np.ndarray  # bool: reachable in the plan (not listed unreachable)
    triggered: np.ndarray  # bool
    acknowledged: np.ndarray  # bool: the tool answered (accepted or any tool result)
    extracted: np.ndarray  # bool
    in_reach: np.ndarray  # bool: inside the tool footprint at the acting trigger's logged pose
    t_trigger: np.ndarray  # first trigger time (NaN if none)
    t_extracted: np.ndarray  # time of the extracted status (NaN if none)
    closest_m: np.ndarray  # closest approach of the driven tool centre (m)
    reason: tuple[str, ...]  # "" for extracted or unplanned weeds
    extracted_not_planned: tuple[str, ...]  # ids (or "#index") extracted but not planned
    warnings: list[str] = field(default_factory=list)

    @property
    def removal_rate(self) -> float:
        n = int(self.planned.sum())
        return float((self.extracted & self.planned).sum() / n) if n else float("nan")

    def counts(self) -> dict[str, object]:
        p = self.planned
        missed = {r: 0 for r in REASONS}
        for r in self.reason:
            if r:
                missed[r] += 1
        return {
            "weeds_planned": int(p.sum()),
            "weeds_unplanned": int((~p).sum()),
            "weeds_triggered": int((self.triggered & p).sum()),
            "weeds_acknowledged": int((self.acknowledged & p).sum()),
            "weeds_extracted": int((self.extracted & p).sum()),
            "weeds_in_reach_at_trigger": int((self.in_reach & self.triggered & p).sum()),
            "weeds_missed": int(sum(missed.values())),
            "missed_by_reason": missed,
            "extracted_not_planned": len(self.extracted_not_planned),
            "removal_rate": self.removal_rate,
        }


def weed_outcomes(
    plan: PlanDocument,
    triggers: Table,
    status: Table,
    track_t: np.ndarray,
    tool_xy: np.ndarray,
    robot: RobotParams,
) -> WeedOutcomes:
    """Classify every plan weed from the logged triggers and statuses (vectorised over weeds).

    Weeds are matched by ``weed_index`` (what travels on CAN); a ``weed_id`` that disagrees
    with the plan's id at that index is reported in ``warnings``.
    """
    weeds = plan.weeds
    n = len(weeds)
    ids = tuple(str(w.id) for w in weeds)
    xy = np.array([[w.x, w.y] for w in weeds], dtype=float).reshape(-1, 2)
    unreachable = {str(u.id) for u in plan.unreachable}
    planned = np.array([i not in unreachable for i in ids], dtype=bool)
    warnings: list[str] = []

    def valid_index(tab: Table) -> np.ndarray:
        idx = tab["weed_index"].astype(np.int64) if len(tab) else np.zeros(0, dtype=np.int64)
        ok = (idx >= 0) & (idx < n)
        if len(tab) and n:
            known = np.flatnonzero(ok)
            wrong = [int(k) for k in known if str(tab["weed_id"][k]) != ids[idx[k]]]
            if wrong:
                k = wrong[0]
                warnings.append(
                    f"{tab.topic}: {len(wrong)} message(s) name a weed id that is "
                    f"not the plan's at that index (first: index {idx[k]} is "
                    f"{ids[idx[k]]!r} in the plan, {tab['weed_id'][k]!r} in the log)"
                )
        return idx

    t_idx = valid_index(triggers)
    s_idx = valid_index(status)

    t_trigger = np.full(n, np.nan)
    first = np.full(n, -1, dtype=np.int64)  # row of each weed's first trigger
    rows, weeds_hit = _first_per_weed(t_idx, triggers.t if len(triggers) else np.zeros(0), n)
    first[weeds_hit] = rows
    triggered = first >= 0
    t_trigger[triggered] = triggers.t[first[triggered]]
    # The trigger the tool acted on: the first transmission (attempt 1) of the weed's latest
    # trigger. Re-sends repeat it; a new one follows only a rejected trigger (never actuated).
    # A refresh (same Seq, another AlongTrack: the companion's later estimate) moves the
    # tool's mark, so the last transmission that changed the offsets is the one acted on.
    acting = first.copy()
    if len(triggers):
        sel = np.flatnonzero(triggers["attempt"] == 1)
        rows, weeds_hit = _first_per_weed(t_idx[sel], -triggers.t[sel], n)
        acting[weeds_hit] = _latest_refresh(triggers, t_idx, sel[rows])

    results = status["result"] if len(status) else np.zeros(0, dtype=object)
    s_ok = (s_idx >= 0) & (s_idx < n)

    def any_result(names: tuple[str, ...]) -> np.ndarray:
        hit = np.zeros(n, dtype=bool)
        m = s_ok & np.isin(results, names)
        hit[s_idx[m]] = True
        return hit

    extracted = any_result(("extracted",))
    acknowledged = any_result(("accepted", "extracted", "missed", "fault", "rejected"))
    st = status.t if len(status) else np.zeros(0)
    t_extracted = np.full(n, np.nan)
    sel = np.flatnonzero(s_ok & (results == "extracted"))
    rows, weeds_hit = _first_per_weed(s_idx[sel], st[sel], n)
    t_extracted[weeds_hit] = st[sel][rows]
    # the last final answer per weed decides the reason of a miss
    last_final = np.full(n, "", dtype=object)
    sel = np.flatnonzero(s_ok & np.isin(results, FINAL_RESULTS))
    rows, weeds_hit = _first_per_weed(s_idx[sel], -st[sel], n)
    last_final[weeds_hit] = results[sel][rows]

    extracted_not_planned = []
    if len(status):
        planned_at = np.zeros(len(status), dtype=bool)
        planned_at[s_ok] = planned[s_idx[s_ok]]
        bad = (results == "extracted") & ~planned_at
        for k in np.flatnonzero(bad):
            i = s_idx[k]
            name = ids[i] if 0 <= i < n else f"#{i} ({status['weed_id'][k]})"
            if name not in extracted_not_planned:
                extracted_not_planned.append(name)

    in_reach = np.zeros(n, dtype=bool)
    if triggered.any():
        k = acting[triggered]
        pose = np.column_stack([triggers["x"][k], triggers["y"][k], triggers["yaw"][k]])
        to_go = np.maximum(np.nan_to_num(triggers["along_mm"][k] / 1000.0), 0.0)
        pose = _acting_pose(pose, triggers.t[k], to_go, track_t, tool_xy)
        along, lateral = along_lateral(pose, xy[triggered])
        # A trigger without a logged pose falls back on the offsets it carried (at the acting
        # point the weed is expected under the tool centre: ``to_go`` ahead of the trigger).
        nan = ~np.isfinite(along) | ~np.isfinite(lateral)
        along[nan] = triggers["along_mm"][k][nan] / 1000.0 - to_go[nan]
        lateral[nan] = triggers["lateral_mm"][k][nan] / 1000.0
        in_reach[triggered] = (np.abs(along) <= robot.tool_length_m / 2) & (
            np.abs(lateral) <= robot.tool_width_m / 2
        )

    closest = distance_to_polyline(xy, tool_xy) if n and len(tool_xy) else np.full(n, np.inf)
    reach = robot.tool_half_width_m

    reason = []
    for i in range(n):
        if not planned[i] or extracted[i]:
            reason.append("")
        elif not triggered[i]:
            reason.append(NEVER_REACHED if closest[i] > reach else NOT_TRIGGERED)
        elif last_final[i] == "fault":
            reason.append(TOOL_FAULT)
        elif last_final[i] == "rejected":
            reason.append(REJECTED)
        elif last_final[i] == "missed":
            reason.append(TOOL_MISSED if in_reach[i] else OUT_OF_REACH)
        else:  # no final result, or the companion's no_ack
            reason.append(NO_ACK)

    return WeedOutcomes(
        ids,
        xy,
        planned,
        triggered,
        acknowledged,
        extracted,
        in_reach,
        t_trigger,
        t_extracted,
        closest,
        tuple(reason),
        tuple(extracted_not_planned),
        warnings,
    )


def _latest_refresh(triggers: Table, t_idx: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """For each first transmission in ``rows``, the last later transmission of the same
    trigger (weed and Seq) that carried other offsets than the one before it; a plain
    re-send repeats the frame and changes nothing. Vectorised: one sort of all rows."""
    out = np.array(rows, dtype=np.int64, copy=True)
    if not len(out):
        return out
    seq = np.asarray(triggers["can_seq"], dtype=np.int64)
    t = np.asarray(triggers.t, dtype=float)
    along = np.asarray(triggers["along_mm"], dtype=float)
    lat = np.asarray(triggers["lateral_mm"], dtype=float)
    order = np.lexsort((np.arange(len(t)), t, seq, t_idx))  # by weed, Seq, time, row
    w, q = t_idx[order], seq[order]
    same = np.zeros(len(order), dtype=bool)
    same[1:] = (w[1:] == w[:-1]) & (q[1:] == q[:-1])
    changed = same.copy()
    changed[1:] &= (along[order][1:] != along[order][:-1]) | (lat[order][1:] != lat[order][:-1])
    # the latest changed row of each run so far (or -1), carried along the run
    pos = np.where(changed, np.arange(len(order)), -1)
    run_start = np.flatnonzero(~same)
    run_id = np.cumsum(~same) - 1
    latest = np.maximum.accumulate(np.where(pos >= 0, pos, -1))
    latest = np.where(latest >= run_start[run_id], latest, -1)  # not from an earlier run
    last_of_run = np.r_[run_start[1:] - 1, len(order) - 1]
    best = latest[last_of_run]  # per run: its last changed row, in sorted positions
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    for_rows = best[run_id[rank[out]]]
    # only transmissions after the first one count (a change before it is another trigger)
    ok = (for_rows >= 0) & (for_rows > rank[out])
    out[ok] = order[for_rows[ok]]
    return out


def _acting_pose(
    pose: np.ndarray,
    t: np.ndarray,
    to_go: np.ndarray,
    track_t: np.ndarray,
    tool_xy: np.ndarray,
) -> np.ndarray:
    """Where the tool acted on each trigger: ``to_go`` metres further along the logged track.

    A tool with an odometer acts when it has travelled the trigger's along-track distance
    (docs/can-protocol.md), so a trigger sent ahead is judged at that point, not where it was
    sent. The trigger's own pose is moved by the track's displacement over that distance (so
    an estimate offset from the track stays offset) and takes the track's heading there: the
    direction it arrived from (at a reverse spur's cusp the track turns back on itself, so a
    window around the point would have no direction), turned by 180° where it opposes the
    trigger's own heading (the body faces the other way while reversing).
    Triggers with nothing to go, or without a track to walk, keep their pose.
    """
    out = np.array(pose, dtype=float, copy=True)
    move = np.flatnonzero((to_go > 0) & np.all(np.isfinite(out), axis=1))
    track_t = np.asarray(track_t, dtype=float)
    tool_xy = np.asarray(tool_xy, dtype=float).reshape(-1, 2)
    if len(move) == 0 or len(tool_xy) < 2 or len(track_t) != len(tool_xy):
        return out
    s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(tool_xy, axis=0).T))))
    s_from = np.interp(t[move], track_t, s)
    s_at = np.minimum(s_from + to_go[move], s[-1])

    def at(arc: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(arc, s, tool_xy[:, 0]), np.interp(arc, s, tool_xy[:, 1])])

    shift = at(s_at) - at(s_from)
    ahead = at(s_at) - at(np.maximum(s_at - 0.1, 0.0))
    heading_known = np.hypot(ahead[:, 0], ahead[:, 1]) > 1e-6
    course = np.arctan2(ahead[:, 1], ahead[:, 0])
    course = np.where(np.cos(course - out[move, 2]) < 0.0, course + np.pi, course)
    out[move, :2] += shift
    out[move[heading_known], 2] = np.angle(np.exp(1j * course[heading_known]))
    return out


def _first_per_weed(weed: np.ndarray, t: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """For each weed index in [0, n) that occurs, the row with the smallest ``t`` (ties: the
    first row). Returns (rows, weed indices)."""
    weed = np.asarray(weed, dtype=np.int64)
    ok = np.flatnonzero((weed >= 0) & (weed < n))
    if len(ok) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = ok[np.lexsort((ok, np.asarray(t)[ok], weed[ok]))]  # by weed, then time, then row
    weeds_sorted = weed[order]
    keep = np.concatenate(([True], weeds_sorted[1:] != weeds_sorted[:-1]))
    return order[keep], weeds_sorted[keep]


__all__ = ["WeedOutcomes", "weed_outcomes", "REASONS"]
