"""Passes over the field in one run: the plan's, then clean-up passes for what is left.

At the end of a pass the weeds the plan covers that the tool has not reported extracted (it
answered ``missed``, ``no_ack``, ``fault`` or ``rejected``, or they were never triggered) get
another pass, planned from where the rover stopped (:func:`mission.replan.plan_rest`) and
checked like any plan before it is uploaded (:func:`mission.certify.certify`): ``mission run
--revisit N`` allows N such passes (default 1). A weed reported extracted is never part of
one. Each pass is a ``/mission/pass`` message in the log; the triggers after it belong to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mission.run.weeds import WeedBook
from planner.plandoc import PlanDocument
from planner.types import Pose


@dataclass
class PassRecord:
    """One pass of the run, as the summary reports it."""

    number: int
    kind: str  # "plan" | "resume" | "revisit" (replay.logformat.topics.PASS_KINDS)
    weeds: int  # weeds it planned to bring under the tool
    extracted: int = 0  # of those, reported extracted during the pass

    def as_dict(self) -> dict[str, object]:
        return {
            "pass": self.number,
            "kind": self.kind,
            "weeds": self.weeds,
            "extracted": self.extracted,
        }


@dataclass
class Passes:
    """How many revisit passes are left, and what each pass did."""

    revisits: int = 1
    records: list[PassRecord] = field(default_factory=list)

    def begin(self, kind: str, weeds: int) -> PassRecord:
        rec = PassRecord(len(self.records) + 1, kind, weeds)
        self.records.append(rec)
        return rec

    @property
    def revisits_left(self) -> int:
        return self.revisits - sum(r.kind == "revisit" for r in self.records)


def left_over(book: WeedBook) -> list[int]:
    """Indices of the weeds the current plan covers that are not reported extracted."""
    return [
        i for i, wid in enumerate(book.ids) if wid not in book.unreachable and book.may_trigger(i)
    ]


def revisit_plan(
    plan: PlanDocument,
    book: WeedBook,
    pose: tuple[float, float, float],
    *,
    ardupilot: bool,
    acceptance_radius_m: float | None,
) -> tuple[PlanDocument, str | None]:
    """The clean-up pass's plan from the tool pose ``pose``, and None or why it may not be
    driven (it fails the plan check). MissionError when no plan can start there."""
    from mission.certify import certify
    from mission.replan import plan_rest

    done = book.extracted | book.extracted_before
    rest = plan_rest(plan, done, Pose(*pose), detail="reported extracted earlier in this mission")
    cert = certify(rest, ardupilot=ardupilot, acceptance_radius_m=acceptance_radius_m)
    if not cert.ok:
        return rest, cert.summary().splitlines()[0]
    return rest, None


__all__ = ["PassRecord", "Passes", "left_over", "revisit_plan"]
