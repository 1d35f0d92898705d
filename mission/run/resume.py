"""``mission run --resume LOG …``: continue an interrupted mission by the state of its weeds.

The earlier logs (also one cut by ``kill -9``: the reader takes it up to its last intact
record) say which weeds the tool reported extracted (:func:`replay.chain.reported_extracted`);
those are done. The rest (never triggered, ``missed``, ``fault``, ``no_ack``, ``rejected``) is
planned from the vehicle's pose with the plan's planner, obstacles and field
(:func:`mission.replan.plan_rest`), checked like any plan ``mission run`` drives
(:func:`mission.commands.upload.check_plan`), and driven. The new log names the logs it
continues (metadata ``continues``, and the first ``/mission/pass`` message).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mission.errors import InputError
from mission.replan import remaining_ids
from planner.plandoc import PlanDocument


@dataclass(frozen=True)
class PriorRuns:
    """What the earlier logs of this mission say is done."""

    logs: tuple[str, ...]
    extracted: frozenset[str]  # weed ids (of the plan) reported extracted
    remaining: tuple[str, ...]  # the plan's covered weeds not reported extracted

    def describe(self) -> str:
        return (
            f"{len(self.extracted)} weeds reported extracted in {', '.join(self.logs)}, "
            f"{len(self.remaining)} to go"
        )


def read_prior_runs(paths: Sequence[str], plan: PlanDocument, new_log: str) -> PriorRuns:
    """Read the logs an interrupted mission left; InputError (exit 2) for one that is not a
    readable run log of this mission's weeds."""
    from replay.chain import reported_extracted
    from replay.logformat import RunLogError, read_run_log

    ids = {w.id for w in plan.weeds}
    extracted: set[str] = set()
    for p in paths:
        if Path(p).resolve() == Path(new_log).resolve():
            raise InputError("--resume names the new run's own --log", file=p)
        try:
            log = read_run_log(p, require_trajectory=False)
        except RunLogError as exc:
            raise InputError(str(exc).removeprefix(f"{p}: "), file=p) from None
        assert log.plan is not None
        logged = {w.get("id") for w in log.plan.get("weeds", []) if isinstance(w, dict)}
        if not logged & ids:
            raise InputError(
                "its plan has none of the weeds of --plan: the log of another mission", file=p
            )
        for w in log.warnings:
            print(f"mission run: warning: {p}: {w}", file=sys.stderr)
        got = reported_extracted(log)
        unknown = sorted(set(got) - ids)
        if unknown:
            print(
                f"mission run: warning: {p}: {len(unknown)} extracted weeds are not in the plan "
                f"(e.g. {unknown[0]}); ignored",
                file=sys.stderr,
            )
        extracted |= set(got) & ids
    return PriorRuns(
        tuple(str(p) for p in paths),
        frozenset(extracted),
        tuple(remaining_ids(plan, extracted)),
    )


def resume_plan(
    loop: Any,
    prior: PriorRuns,
    *,
    where: str,
    force: bool,
    acceptance_radius_m: float | None,
    mission_items: Callable[..., list],
) -> tuple[PlanDocument, Any]:
    """Plan the rest from the vehicle's pose (after ``loop.preflight()``), check it as
    ``mission run`` checks a plan (refused unless ``force``), and hand it to the loop.
    Returns the plan and the certificate."""
    from mission.commands.upload import check_plan
    from mission.replan import plan_rest
    from planner.types import Pose

    x, y, yaw = loop.estimator.predict_pose(loop.now())
    rest = plan_rest(
        loop.plan,
        prior.extracted,
        Pose(float(x), float(y), float(yaw)),
        detail=f"reported extracted in {', '.join(prior.logs)}",
    )
    ardupilot = loop.target.is_ardupilot
    cert = check_plan(
        rest,
        f"the plan for the rest of {where}",
        force=force,
        ardupilot=ardupilot,
        items=mission_items(rest, ardupilot=ardupilot),
        acceptance_radius_m=acceptance_radius_m,
        action="driving",
    )
    loop.set_plan(rest, prior.extracted)
    loop.continues = prior.logs
    print(
        f"mission run: resuming: {prior.describe()}; planned from ({x:.2f}, {y:.2f})",
        file=sys.stderr,
    )
    return rest, cert
