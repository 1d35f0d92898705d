"""Benchmark runner: planners on the thesis datasets, set beside the thesis's published rows.

Used by `mission bench` and benchmarks/plan_bench.py. Every figure in a table is measured in the
run that prints it; ratios to our own planners come from the same run.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from planner.params import PlanParams
from planner.pipeline import PlanOutcome, run_planner


@dataclass(frozen=True)
class BenchCase:
    """One benchmark dataset: a thesis dataset (points, case 1-4) or an obstacle set (1-5)."""

    kind: str  # "thesis" | "obstacles"
    points: int
    case: int

    def problem(self, params: PlanParams):
        from planner.datasets import obstacle_problem, thesis_problem

        if self.kind == "obstacles":
            return obstacle_problem(self.case, params)
        return thesis_problem(self.points, self.case, params)


@dataclass(frozen=True)
class BenchRow:
    planner: str
    points: int
    case: int
    metrics: dict
    valid: bool
    violations: str
    kind: str = "thesis"

    @property
    def key(self) -> tuple[str, int, int]:
        return (self.kind, self.points, self.case)

    @property
    def dataset(self) -> str:
        return (
            f"obstacle set {self.case}"
            if self.kind == "obstacles"
            else f"{self.points} / case {self.case}"
        )


def machine_info() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numpy

    try:
        commit = (
            subprocess.run(
                ["git", "rev-parse", "--short", "HEAD"],
                capture_output=True,
                text=True,
                timeout=5,
                check=False,
            ).stdout.strip()
            or "unknown"
        )
    except (OSError, subprocess.TimeoutExpired):
        commit = "unknown"
    return (
        f"{cpu}, {os.cpu_count()} logical cores, Python {platform.python_version()}, "
        f"numpy {numpy.__version__}, {platform.system()} {platform.release()}, "
        f"commit {commit}, {datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')}"
    )


def run_bench(
    planners: Sequence[str],
    datasets: Iterable[tuple[int, int] | BenchCase],
    params: PlanParams,
    *,
    progress: bool = True,
    on_row: Callable[[BenchRow], None] | None = None,
) -> list[BenchRow]:
    """Run each planner on each dataset ((points, case) pairs are thesis datasets); one
    progress bar for the whole run."""
    from tqdm import tqdm

    cases = [d if isinstance(d, BenchCase) else BenchCase("thesis", *d) for d in datasets]
    jobs = [(p, d) for d in cases for p in planners]
    rows: list[BenchRow] = []
    bar = tqdm(
        jobs, desc="bench", unit="plan", disable=not progress, file=sys.stderr, dynamic_ncols=True
    )
    for planner, d in bar:
        bar.set_postfix_str(f"{planner} {d.kind} {d.points}/{d.case}")
        outcome: PlanOutcome = run_planner(d.problem(params), params, planner)
        row = BenchRow(
            planner,
            d.points,
            d.case,
            outcome.metrics.as_dict(),
            outcome.validation.ok,
            "" if outcome.validation.ok else outcome.validation.summary().splitlines()[0],
            kind=d.kind,
        )
        rows.append(row)
        if on_row:
            on_row(row)
    return rows


def _separator(head: str) -> str:
    return "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"


def _ratio(value: float | None, ref: float | None) -> str:
    if value is None or ref is None or ref == 0:
        return "—"
    return f"{value / ref:.2f}"


def behavioral_vs_thesis_table(rows: Sequence[BenchRow]) -> str:
    """Issue-2 benchmark: our behavioral planner beside chapter 6 Table 2, with the targets."""
    from mission.reference import behavioral_table

    ref = behavioral_table()
    head = (
        "| points | case | compute s (thesis) | ratio | route m (thesis) | ratio | straight m | curved m "
        "| turns ≥15° | turns ≥120° (thesis) | field time s (thesis) | energy (thesis model) | coverage "
        "| valid | targets met |"
    )
    lines = [head, _separator(head)]
    for r in rows:
        if r.planner != "behavioral":
            continue
        t = ref[(r.points, r.case)]
        m = r.metrics
        c_ratio = m["compute_time_s"] / t.compute_s
        r_ratio = m["route_length_m"] / t.route_m
        met = []
        met.append("compute ✓" if c_ratio <= 0.2 else "compute ✗")
        met.append("route ✓" if r_ratio <= 1.15 else "route ✗")
        met.append("coverage ✓" if m["coverage"] >= 1.0 else "coverage ✗")
        lines.append(
            f"| {r.points} | {r.case} | {m['compute_time_s']:.3f} ({t.compute_s:.3f}) | {c_ratio:.3f} "
            f"| {m['route_length_m']:.0f} ({t.route_m:.0f}) | {r_ratio:.2f} | {m['straight_length_m']:.0f} "
            f"| {m['curved_length_m']:.0f} | {m['turns']} | {m['turns_thesis']} ({t.turns}) "
            f"| {m['field_time_s']:.0f} ({t.field_time_s:.0f}) "
            f"| {m['energy']:.0f} ({m['energy_thesis']:.0f} vs {t.energy:.0f}) | {100 * m['coverage']:.2f} % "
            f"| {'yes' if r.valid else 'NO: ' + r.violations} | {', '.join(met)} |"
        )
    return "\n".join(lines)


def comparison_table(rows: Sequence[BenchRow]) -> str:
    """Issue-4 benchmark: every planner, with ratios to the thesis's row for the same approach
    (graph -> graph search, lawnmower -> lawnmower, behavioral/optimized -> graph search) and
    to our own graph and behavioral on the same data in this run."""
    from mission.reference import comparison_table as thesis
    from mission.reference import obstacles_table

    ref = thesis()
    ref_obstacles = obstacles_table()
    ours = {(r.planner, r.key): r for r in rows}
    thesis_of = {
        "behavioral": "behavioral",
        "behavioral-thesis": "behavioral",
        "graph": "graph_search",
        "lawnmower": "lawnmower",
        "optimized": "graph_search",
    }
    head = (
        "| planner | dataset | route m | straight m | curved m | turns ≥15° / ≥120° | field time s | energy "
        "| energy (thesis model) | compute s | coverage | valid | route / thesis | energy_thesis / thesis "
        "| route / our graph | energy / our graph | turns / our graph | route / our behavioral "
        "| optimized targets |"
    )
    lines = [head, _separator(head)]
    for r in rows:
        m = r.metrics
        if r.kind == "obstacles":  # chapter 7 Table 2: the thesis's behavioral with obstacles
            t = ref_obstacles[r.case]
        else:
            t = ref[thesis_of.get(r.planner, "graph_search")][(r.points, r.case)]
        g = ours.get(("graph", r.key))
        b = ours.get(("behavioral", r.key))
        lines.append(
            f"| {r.planner} | {r.dataset} | {m['route_length_m']:.0f} | {m['straight_length_m']:.0f} "
            f"| {m['curved_length_m']:.0f} | {m['turns']} / {m['turns_thesis']} "
            f"| {m['field_time_s']:.0f} | {m['energy']:.0f} "
            f"| {m['energy_thesis']:.0f} | {m['compute_time_s']:.2f} | {100 * m['coverage']:.2f} % "
            f"| {'yes' if r.valid else 'NO'} | {_ratio(m['route_length_m'], t.route_m)} "
            f"| {_ratio(m['energy_thesis'], t.energy)} "
            f"| {_ratio(m['route_length_m'], g.metrics['route_length_m'] if g else None)} "
            f"| {_ratio(m['energy'], g.metrics['energy'] if g else None)} "
            f"| {_ratio(m['turns'], g.metrics['turns'] if g else None)} "
            f"| {_ratio(m['route_length_m'], b.metrics['route_length_m'] if b else None)} "
            f"| {_optimized_targets(r, ref, g) if r.planner == 'optimized' else ''} |"
        )
    cells = [
        _optimized_targets(r, ref, ours.get(("graph", r.key))).split()
        for r in rows
        if r.planner == "optimized" and r.kind == "thesis"
    ]
    if cells:
        names = cells[0][0::2]
        met = [sum(c[2 * i + 1] == "✓" for c in cells) for i in range(len(names))]
        lines += [
            "",
            "`optimized` targets met on the thesis datasets of this run: "
            + ", ".join(f"{n} {k}/{len(cells)}" for n, k in zip(names, met, strict=True))
            + ".",
        ]
    return "\n".join(lines)


def _optimized_targets(r: BenchRow, ref: dict, g: BenchRow | None) -> str:
    """Issue targets for `optimized` on a thesis dataset, each marked met (✓) or missed (✗).

    route <= 0.8 x thesis graph search (our graph where the thesis figure is a typo);
    energy_thesis <= 0.8 x thesis graph-search energy; energy and turns <= 0.8 x our graph;
    100 % coverage; compute <= the thesis's behavioral compute time.
    """
    if r.kind != "thesis":
        return "—"
    m = r.metrics
    gs = ref["graph_search"][(r.points, r.case)]
    beh = ref["behavioral"][(r.points, r.case)]
    route_ref = (
        gs.route_m if gs.route_m is not None else (g.metrics["route_length_m"] if g else None)
    )
    checks = [
        ("route", route_ref is not None and m["route_length_m"] <= 0.8 * route_ref),
        ("E_thesis", m["energy_thesis"] <= 0.8 * gs.energy),
        ("energy", g is not None and m["energy"] <= 0.8 * g.metrics["energy"]),
        ("turns", g is not None and m["turns"] <= 0.8 * g.metrics["turns"]),
        ("coverage", m["coverage"] >= 1.0),
        ("compute", m["compute_time_s"] <= beh.compute_s),
    ]
    return " ".join(f"{name} {'✓' if ok else '✗'}" for name, ok in checks)


def replace_section(doc: Path, name: str, body: str) -> None:
    """Replace the text between <!-- BEGIN name --> and <!-- END name --> (append if absent)."""
    from mission.atomic import atomic_write_text

    begin, end = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    text = doc.read_text(encoding="utf-8") if doc.exists() else "# Benchmarks\n"
    block = f"{begin}\n{body.rstrip()}\n{end}"
    if begin in text and end in text:
        pre, rest = text.split(begin, 1)
        _, post = rest.split(end, 1)
        text = pre + block + post
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    atomic_write_text(doc, text)
