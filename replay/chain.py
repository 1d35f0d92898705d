"""One mission over several run logs: a resumed run, battery parts, a fleet's robots.

The logs may follow different plans (the rest of an interrupted mission, parts of a split
plan, one plan per robot: disjoint weed sets), so weeds are matched by **id**, never by
index: the mission's weeds are the union of the weeds the logs' plans cover (not listed
unreachable), and a weed's state combines over the logs: extracted when any log's tool
reported it extracted. The logs are taken in the order given (the order they were driven);
within a log, by time. Each log's passes (``/mission/pass``: the plan's, a resumed run's,
revisit passes) split its triggers by time; a log without that topic is one pass.

What must be 0 when the loop is correct: ``weeds_extracted_twice`` (two different triggers
of one weed both answered extracted) and ``triggers_after_extracted`` (first transmissions of
a trigger for a weed already reported extracted, in that log or an earlier one).

Pure log reading: a :class:`~replay.logformat.RunLog` in, plain values out
(docs/analysis.md, "A chain of logs").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from replay.logformat import RunLog, Table

DONE_REASON = "extracted"  # a plan for the rest lists earlier extractions so (mission.replan)


@dataclass(frozen=True)
class PassSpan:
    """One pass of a log: from ``t0`` to the next pass (or the end)."""

    number: int
    kind: str
    t0: float
    weeds: tuple[str, ...]  # the weeds it planned to visit


def _plan_ids(log: RunLog) -> list[str]:
    weeds = (log.plan or {}).get("weeds", [])
    return [str(w.get("id")) if isinstance(w, dict) else "" for w in weeds]


def planned_ids(log: RunLog) -> set[str]:
    """The weeds the log's plan covers (not listed unreachable, for any reason)."""
    unreachable = {
        str(u.get("id")) for u in (log.plan or {}).get("unreachable", []) if isinstance(u, dict)
    }
    return set(_plan_ids(log)) - unreachable


def _ids(log: RunLog, tab: Table) -> np.ndarray:
    """Weed ids of a trigger or status table: the plan's id at ``weed_index`` (what travelled
    on CAN), else the logged ``weed_id``."""
    ids = _plan_ids(log)
    out = np.empty(len(tab), dtype=object)
    for k in range(len(tab)):
        i = int(tab["weed_index"][k])
        out[k] = ids[i] if 0 <= i < len(ids) else str(tab["weed_id"][k])
    return out


def reported_extracted(log: RunLog) -> dict[str, float]:
    """Weed id -> log time of the first status that reports it extracted."""
    st = log.tool_status
    if not len(st):
        return {}
    out: dict[str, float] = {}
    ids = _ids(log, st)
    for k in np.flatnonzero(st["result"] == "extracted"):
        out.setdefault(str(ids[k]), float(st.t[k]))
    return out


def passes_of(log: RunLog) -> list[PassSpan]:
    """The log's passes in time order (one ``plan`` pass when it logged none)."""
    p = log.passes
    if not len(p):
        return [PassSpan(1, "plan", -math.inf, tuple(sorted(planned_ids(log))))]
    order = np.argsort(p.t, kind="stable")
    spans = [
        PassSpan(int(p["pass"][k]), str(p["kind"][k]), float(p.t[k]), tuple(p["weeds"][k]))
        for k in order
    ]
    return [
        PassSpan(s.number, s.kind, -math.inf if j == 0 else s.t0, s.weeds)
        for j, s in enumerate(spans)
    ]


def _pass_index(spans: list[PassSpan], t: np.ndarray) -> np.ndarray:
    starts = np.array([s.t0 for s in spans])
    return np.maximum(np.searchsorted(starts, t, side="right") - 1, 0)


def _rate(n: int, d: int) -> float | None:
    return n / d if d else None


def chain_result(logs: list[RunLog]) -> dict[str, Any]:
    """The mission's result over ``logs`` (in the order driven): the JSON ``mission`` object
    of ``mission analyze`` (keys in docs/analysis.md)."""
    planned: set[str] = set()
    for log in logs:
        planned |= planned_ids(log)
    extracted_at: dict[str, tuple[int, float]] = {}  # first extraction: (log, t)
    extractions: dict[str, set[tuple[int, int]]] = {}  # distinct (log, CAN seq) extracting
    after = 0
    runs, passes = [], []
    for k, log in enumerate(logs):
        spans = passes_of(log)
        tr, st = log.triggers, log.tool_status
        first = np.flatnonzero(tr["attempt"] == 1) if len(tr) else np.zeros(0, dtype=int)
        t_ids = _ids(log, tr)
        s_ids = _ids(log, st)
        ext_rows = np.flatnonzero(st["result"] == "extracted") if len(st) else first[:0]
        # the events of this log in time order; a status after a trigger at the same time
        events = sorted(
            [(float(tr.t[r]), 0, str(t_ids[r]), int(tr["can_seq"][r])) for r in first]
            + [(float(st.t[r]), 1, str(s_ids[r]), int(st["can_seq"][r])) for r in ext_rows]
        )
        n_pass = len(spans)
        p_idx = _pass_index(spans, np.array([e[0] for e in events], dtype=float))
        trig_pass = [set() for _ in range(n_pass)]
        new_pass = [set() for _ in range(n_pass)]
        for (t, kind, wid, seq), j in zip(events, p_idx, strict=True):
            if kind == 0:
                if wid in extracted_at:
                    after += 1
                trig_pass[j].add(wid)
            else:
                extractions.setdefault(wid, set()).add((k, seq))
                if wid not in extracted_at:
                    extracted_at[wid] = (k, t)
                    new_pass[j].add(wid)
        run_planned = planned_ids(log)
        run_new = set().union(*new_pass) & planned
        done = sum(1 for w, (kk, _) in extracted_at.items() if kk <= k and w in planned)
        for j, span in enumerate(spans):
            upto = sum(len(new_pass[i] & planned) for i in range(j + 1))
            before = sum(1 for w, (kk, _) in extracted_at.items() if kk < k and w in planned)
            passes.append(
                {
                    "log": log.path,
                    "pass": span.number,
                    "kind": span.kind,
                    "weeds": len(span.weeds),
                    "triggered": len(trig_pass[j]),
                    "extracted": len(new_pass[j] & planned),
                    "removal_after": _rate(before + upto, len(planned)),
                }
            )
        runs.append(
            {
                "log": log.path,
                "log_complete": log.complete,
                "continues": _continues(log),
                "weeds_planned": len(run_planned),
                "weeds_triggered": len(set().union(*trig_pass)),
                "weeds_extracted": len(run_new),
                "removal_after": _rate(done, len(planned)),
                "passes": n_pass,
            }
        )
    n_ext = len(planned & set(extracted_at))
    return {
        "logs": [log.path for log in logs],
        "weeds_planned": len(planned),
        "weeds_extracted": n_ext,
        "removal_rate": _rate(n_ext, len(planned)),
        "weeds_extracted_twice": sum(1 for v in extractions.values() if len(v) >= 2),
        "triggers_after_extracted": after,
        "extracted_not_planned": len(set(extracted_at) - planned),
        "runs": runs,
        "passes": passes,
    }


def _continues(log: RunLog) -> list[str]:
    """The logs this one says it continues (its metadata), by file name."""
    import json

    raw = log.metadata.get("continues")
    if not raw:
        return []
    try:
        names = json.loads(raw)
    except ValueError:
        return []
    return [Path(str(n)).name for n in names] if isinstance(names, list) else []
