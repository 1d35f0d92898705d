"""The reference thesis's published tables, with their known defects corrected explicitly.

The CSVs in mission/data/ (installed with the package) are verbatim copies of the thesis's tables. The corrections
below are the ones documented in the reference README; each is applied here, in code, so the raw
figures stay visible and every change is reviewable.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

REFERENCE_DIR = Path(__file__).resolve().parent / "data"


@dataclass(frozen=True)
class ThesisRow:
    points: int
    case: int
    compute_s: float
    field_time_s: float
    route_m: float | None  # None where the published figure is a known typo
    energy: float
    turns: int | None = None


def _read(name: str) -> list[dict[str, str]]:
    with open(REFERENCE_DIR / name, newline="") as fh:
        return list(csv.DictReader(fh))


def behavioral_table() -> dict[tuple[int, int], ThesisRow]:
    """Chapter 6 Table 2 (preferred for the behavioral planner; consistent with its formula)."""
    rows = {}
    for r in _read("thesis_behavioral_table.csv"):
        key = (int(r["points"]), int(r["case"]))
        rows[key] = ThesisRow(
            points=key[0],
            case=key[1],
            compute_s=float(r["compute_s"]),
            field_time_s=float(r["field_time_s"]),
            route_m=float(r["route_m"]),
            energy=float(r["energy"]),
            turns=int(r["turns"]),
        )
    return rows


def comparison_table() -> dict[str, dict[tuple[int, int], ThesisRow]]:
    """Chapter 9 Table 1 by approach: 'behavioral', 'graph_search', 'lawnmower'.

    Corrections: 2000/case 1 graph-search route 655.67 m is a typo (its energy fits ~8655.67 m):
    reported as None so callers compare with our own graph planner instead; 2000/case 2
    behavioral field time 2226.38 s -> 22226.38 s; behavioral rows take chapter 6's values
    where the two tables disagree.
    """
    ch6 = behavioral_table()
    out: dict[str, dict[tuple[int, int], ThesisRow]] = {
        "behavioral": {},
        "graph_search": {},
        "lawnmower": {},
    }
    for r in _read("thesis_comparison_table.csv"):
        key = (int(r["points"]), int(r["case"]))
        for approach in out:
            route: float | None = float(r[f"route_m_{approach}"])
            if approach == "graph_search" and key == (2000, 1):
                route = None  # published 655.67 m: typo
            out[approach][key] = ThesisRow(
                points=key[0],
                case=key[1],
                compute_s=float(r[f"compute_s_{approach}"]),
                field_time_s=float(r[f"field_time_s_{approach}"]),
                route_m=route,
                energy=float(r[f"energy_{approach}"]),
            )
        out["behavioral"][key] = ch6[key]  # chapter 6 wins where they disagree
    return out


def obstacles_table() -> dict[int, ThesisRow]:
    """Chapter 7 Table 2 (behavioral planner with obstacles), by obstacle set."""
    rows = {}
    for r in _read("thesis_obstacles_table.csv"):
        s = int(r["set"])
        rows[s] = ThesisRow(
            points=2000,
            case=s,
            compute_s=float(r["compute_s"]),
            field_time_s=float(r["field_time_s"]),
            route_m=float(r["route_m"]),
            energy=float(r["energy"]),
            turns=int(r["turns"]),
        )
    return rows
