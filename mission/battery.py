"""`mission plan … --max-run-min M [--depot X,Y] --out-dir DIR`: runs that fit a battery.

The split itself is pure (:mod:`planner.split`); this module holds the options, their checks
(exit 2 before any planning where it can), the plan document of each part (built and
certified exactly as `mission plan` builds and certifies one plan) and the index, and writes
``DIR/part-1.json`` … ``DIR/part-K.json`` and ``DIR/parts.json`` all or none
(:func:`mission.atomic.write_files`). The index's shape is in docs/plan-format.md.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from mission import __version__
from mission.errors import EXIT_FAILURE, InputError
from planner.params import PlanParams
from planner.pipeline import PlanOutcome
from planner.plandoc import PlanDocument
from planner.types import Problem

INDEX_FORMAT = "weed-mission-parts"
INDEX_VERSION = 1
INDEX_NAME = "parts.json"
_PART_FILE = re.compile(r"part-(\d+)\.json")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The battery options of `mission plan` (docs/run.md, "Runs that fit a battery")."""
    g = p.add_argument_group("runs that fit a battery (docs/run.md)")
    g.add_argument(
        "--max-run-min",
        type=float,
        default=None,
        metavar="M",
        help="split the mission into parts of at most M minutes of field time, each ending "
        "at the depot; writes DIR/part-1.json … and DIR/parts.json (needs --out-dir)",
    )
    g.add_argument(
        "--depot",
        metavar="X,Y",
        default=None,
        help="where every part ends (the gate or service point), ENU metres; default: the "
        "start position",
    )
    g.add_argument(
        "--out-dir",
        metavar="DIR",
        default=None,
        help="folder for several plan files: the parts and parts.json (--max-run-min), or "
        "the robots' plans and fleet.json (--robots)",
    )


def check_arguments(args: argparse.Namespace) -> bool:
    """Refuse a bad combination before planning; True when the mission is to be split."""
    if args.max_run_min is None:
        if args.depot is not None:
            raise InputError("--depot needs --max-run-min M", column="--depot")
        if args.out_dir is not None and getattr(args, "robots", None) is None:
            raise InputError("--out-dir needs --max-run-min M or --robots K", column="--out-dir")
        return False
    if getattr(args, "robots", None) is not None:
        raise InputError(
            "--max-run-min and --robots together are not supported: split the mission per "
            "robot first, then each robot's plan by battery",
            column="--max-run-min",
        )
    m = args.max_run_min
    if not (math.isfinite(m) and m > 0):
        raise InputError(
            f"--max-run-min must be a positive number of minutes, got {m:g}", column="--max-run-min"
        )
    if args.out_dir is None:
        raise InputError(
            "--max-run-min writes several plan files: give --out-dir DIR", column="--out-dir"
        )
    for option, value in (
        ("--plot", args.plot),
        ("--geojson", args.geojson),
        ("--write-invalid", args.write_invalid),
    ):
        if value:
            raise InputError(f"{option} is not available with --max-run-min", column=option)
    out = FsPath(args.out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out-dir {out} exists and is not a folder", column="--out-dir")
    from mission.atomic import check_output

    check_output(out / INDEX_NAME)
    if args.depot is not None:
        parse_depot(args.depot)
    return True


def parse_depot(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = (float(v) for v in parts)
    except ValueError:
        raise InputError(
            f"--depot expects X,Y (two numbers, ENU metres), got {text!r}", column="--depot"
        ) from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"--depot values must be finite, got {text!r}", column="--depot")
    return x, y


def check_before_planning(args: argparse.Namespace, problem: Problem, params: PlanParams) -> None:
    """The depot (in the field, out of the keep-out, reachable) and a bound no weed's round
    trip can fit, refused before the planner runs (exit 2)."""
    from planner.split import SplitError, check_bound, check_depot

    depot = parse_depot(args.depot) if args.depot is not None else None
    depot = depot or (float(problem.start.x), float(problem.start.y))
    try:
        check_depot(problem, params, depot)
        check_bound(problem, params, depot, 60.0 * args.max_run_min)
    except SplitError as exc:
        raise InputError(str(exc), column=exc.option) from None


def write_parts(
    args: argparse.Namespace,
    problem: Problem,
    params: PlanParams,
    outcome: PlanOutcome,
    plan: PlanDocument,
    make_doc: Callable[[PlanOutcome, Problem, np.ndarray], PlanDocument],
) -> int:
    """Split the certified mission ``plan``, certify every part, write them and the index.

    ``make_doc(outcome, problem, weeds)`` builds a part's plan document (``weeds``: the
    part's weed indices in the mission, for their lat/lon), as `mission plan` builds one.
    Exit 2 for a split that cannot be done, 1 when a part fails its check (nothing written).
    """
    from mission.atomic import write_files
    from mission.certify import certify
    from mission.commands.plan import with_acceptance_radius, with_verdict
    from mission.planfile import dumps_plan
    from planner.split import SplitError, split_mission

    depot = parse_depot(args.depot) if args.depot is not None else None
    try:
        split = split_mission(
            problem, params, outcome, max_run_s=60.0 * args.max_run_min, depot=depot
        )
    except SplitError as exc:
        raise InputError(str(exc), column=exc.option) from None
    radius = plan.acceptance_radius_m
    out = FsPath(args.out_dir)
    docs: list[PlanDocument] = []
    ids = problem.weeds.ids
    id_index = {w: i for i, w in enumerate(ids)}
    for part in split.parts:
        mine = np.array([id_index[w] for w in part.problem.weeds.ids], dtype=np.intp)
        doc = with_acceptance_radius(make_doc(part.outcome, part.problem, mine), radius)
        cert = certify(doc)
        if not part.outcome.validation.ok or not cert.ok:
            print(
                f"mission plan: part {part.number} of {len(split.parts)} failed validation; "
                f"nothing written.\n{cert.summary()}",
                file=sys.stderr,
            )
            return EXIT_FAILURE
        docs.append(with_verdict(doc, cert.path))  # the verdict on the path as the file holds it
    index = index_document(split, docs, plan, [part_name(p.number) for p in split.parts])
    outputs: list[tuple[FsPath, bytes | str]] = [
        (out / part_name(p.number), dumps_plan(d)) for p, d in zip(split.parts, docs, strict=True)
    ]
    outputs.append((out / INDEX_NAME, json.dumps(index, indent=1) + "\n"))
    write_files(outputs)
    stale = _stale_parts(out, len(split.parts))
    for f in stale:
        f.unlink(missing_ok=True)
    if not args.quiet:
        print(summary_text(index, out, stale))
    return 0


def part_name(number: int) -> str:
    return f"part-{number}.json"


def _stale_parts(out: FsPath, k: int) -> list[FsPath]:
    """Part files of an earlier, longer split in ``out`` (part-N.json, N > k)."""
    found = []
    for f in out.glob("part-*.json"):
        m = _PART_FILE.fullmatch(f.name)
        if m and int(m.group(1)) > k and f.is_file():
            found.append(f)
    return sorted(found)


def _pose(p: Any) -> dict[str, float]:
    return {"x": float(p.x), "y": float(p.y), "yaw": float(p.yaw)}


def index_document(
    split, docs: list[PlanDocument], plan: PlanDocument, files: list[str]
) -> dict[str, Any]:
    """``parts.json``: per part its file, weeds, field time and length, start and end pose;
    the depot, M, and the split against the unsplit mission (docs/plan-format.md)."""
    from mission.geo import EnuFrame, Origin

    o = plan.origin
    frame = EnuFrame(Origin(o.lat, o.lon, o.alt))
    lat, lon, _ = frame.to_geodetic(np.array([split.depot[0]]), np.array([split.depot[1]]))
    parts = []
    for part, doc, name in zip(split.parts, docs, files, strict=True):
        m = part.outcome.metrics
        parts.append(
            {
                "part": part.number,
                "file": name,
                "weeds": [doc.weeds[i].id for i in range(len(doc.weeds))
                          if doc.weeds[i].id not in doc.unreachable_ids()],
                "field_time_s": round(m.field_time_s, 3),
                "route_length_m": round(m.route_length_m, 3),
                "start": _pose(doc.start),
                "end": _pose(part.end),
            }
        )  # fmt: skip
    unsplit_t, unsplit_l = split.unsplit.field_time_s, split.unsplit.route_length_m
    total_t, total_l = split.field_time_s, split.route_length_m
    return {
        "format": INDEX_FORMAT,
        "version": INDEX_VERSION,
        "generator": f"weed-mission {__version__}",
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "planner": plan.planner,
        "survey": plan.survey.to_dict() if plan.survey is not None else {},
        "origin": plan.origin.to_dict(),
        "max_run_min": split.max_run_s / 60.0,
        "cut_to_min": None if split.cut_to_s is None else round(split.cut_to_s / 60.0, 4),
        "depot": {
            "x": split.depot[0],
            "y": split.depot[1],
            "lat": round(float(lat[0]), 9),
            "lon": round(float(lon[0]), 9),
        },
        "start": _pose(plan.start),
        "parts": parts,
        "unreachable": [u.to_dict() for u in plan.unreachable],
        "totals": {
            "parts": len(parts),
            "weeds": sum(len(p["weeds"]) for p in parts),
            "field_time_s": round(total_t, 3),
            "route_length_m": round(total_l, 3),
        },
        "unsplit": {"field_time_s": round(unsplit_t, 3), "route_length_m": round(unsplit_l, 3)},
        "overhead": {
            "field_time_s": round(total_t - unsplit_t, 3),
            "route_length_m": round(total_l - unsplit_l, 3),
            "field_time_ratio": round(total_t / unsplit_t, 4) if unsplit_t > 0 else None,
            "route_length_ratio": round(total_l / unsplit_l, 4) if unsplit_l > 0 else None,
        },
    }


def _count(n: int, what: str) -> str:
    return f"{n} {what}" if n == 1 else f"{n} {what}s"


def summary_text(index: dict[str, Any], out: FsPath, stale: list[FsPath]) -> str:
    o = index["overhead"]
    lines = [
        f"parts: {out / INDEX_NAME}  ({_count(index['totals']['parts'], 'part')} of at most "
        f"{index['max_run_min']:g} min, depot {index['depot']['x']:.2f}, "
        f"{index['depot']['y']:.2f})",
    ]
    for p in index["parts"]:
        lines.append(
            f"  {p['file']}: {_count(len(p['weeds']), 'weed')}, {p['field_time_s'] / 60:.1f} min, "
            f"{p['route_length_m']:.1f} m"
        )
    if o["field_time_ratio"] is not None:
        lines.append(
            f"  split {index['totals']['field_time_s'] / 60:.1f} min, "
            f"{index['totals']['route_length_m']:.1f} m: {o['field_time_ratio']:.3f} x the "
            f"unsplit field time, {o['route_length_ratio']:.3f} x its length"
        )
    if index["unreachable"]:
        lines.append(f"  unreachable: {len(index['unreachable'])} (listed in part 1)")
    for f in stale:
        lines.append(f"  removed {f.name} (from an earlier split)")
    return "\n".join(lines)
