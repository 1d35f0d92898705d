"""Closed-loop benchmark: each planner's plan driven by `mission run` in the simulator.

For every survey x planner (x obstacles, where the planner produces a valid plan with them)
x condition, the plan is made with `mission plan`, the simulated rover and tool are started
with `mission sim` and the mission is driven with `mission run`, all as separate processes on
loopback. The removal rate is the simulator's ground truth (weeds the simulated tool really
extracted, from its STOPPED line) over the plan's reachable weeds; `mission run` never sees
it. Field time is the run's, on the vehicle clock, from the start to the last waypoint.

Conditions: *RTK*: GNSS noise 2 cm (1 sigma, correlated over 2 s), a perfect link; *lossy*:
the same plus 10 % MAVLink loss each way (link/lossy.py between run and sim) and a tool that
ignores 5 % of the trigger frames.

    python benchmarks/loop_bench.py [--speedup 25] [--quick] [--no-write]
        [--only example:behavioral:lossy] [--keep DIR] [--hogs N] [--no-lockstep]

``--hogs N`` runs everything beside N CPU-bound processes (issue 15: the loop must hold under
load). The simulator runs in lockstep with `mission run` from time 0 (``--wait-for-companion``,
docs/sim.md), so the speed-up is a ceiling and a seeded case over a clean link gives the same
result however busy the machine (over the lossy link the same removal, not the same run to the
step: the proxy's drops depend on how many datagrams wall-time keepalives add);
``--no-lockstep`` measures the free-running simulator instead.

prints a Markdown section and writes it into docs/benchmarks.md (section ``loop_bench``).
"""

from __future__ import annotations

import argparse
import contextlib
import fnmatch
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from link.lossy import LinkProfile, LossyProxy  # noqa: E402
from mission.bench import machine_info, replace_section  # noqa: E402
from mission.geo import EnuFrame, Origin  # noqa: E402
from mission.planfile import load_plan  # noqa: E402
from mission.simproc import cpu_hogs, running_sim, sim_argv  # noqa: E402

PLANNERS = ("behavioral", "optimized", "graph", "lawnmower")
EXAMPLE = ROOT / "examples" / "pasture"


@dataclass(frozen=True)
class Survey:
    name: str
    csv: Path
    field: Path | None = None
    obstacles: Path | None = None
    key: str = ""  # short name for --only (example, thesis)


def thesis_like(out: Path, n: int = 60, size_m: float = 24.0, seed: int = 7) -> Survey:
    """A small thesis-style dataset: 20 % uniform, 80 % in 4 Gaussian clusters of distinct
    means and spreads, in a size x size m square (the thesis's layout, scaled down)."""
    rng = np.random.default_rng(seed)
    n_uniform = n // 5
    pts = [rng.uniform(0, size_m, (n_uniform, 2))]
    centres = rng.uniform(0.2 * size_m, 0.8 * size_m, (4, 2))
    spreads = rng.uniform(0.04, 0.10, 4) * size_m
    sizes = np.full(4, (n - n_uniform) // 4)
    sizes[: (n - n_uniform) % 4] += 1
    for c, sd, k in zip(centres, spreads, sizes, strict=True):
        pts.append(np.clip(rng.normal(c, sd, (k, 2)), 0, size_m))
    xy = np.vstack(pts)
    frame = EnuFrame(Origin(45.815, 15.9819, 0.0))
    lat, lon, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])
    csv = out / "thesis_like.csv"
    csv.write_text(
        "id,lat,lon,sigma\n"
        + "".join(f"T{i + 1:03d},{lat[i]:.9f},{lon[i]:.9f},0.02\n" for i in range(len(xy)))
    )
    return Survey(f"thesis-like {n} weeds, {size_m:g} m square", csv, key="thesis")


def plan(survey: Survey, planner: str, obstacles: bool, out: Path) -> tuple[Path | None, str]:
    path = out / f"{survey.csv.stem}-{planner}{'-obst' if obstacles else ''}.json"
    argv = [
        sys.executable,
        "-m",
        "mission",
        "plan",
        str(survey.csv),
        "--planner",
        planner,
        "-o",
        str(path),
        "-q",
    ]
    if survey.field is not None:
        argv += ["--field", str(survey.field)]
    if obstacles and survey.obstacles is not None:
        argv += ["--obstacles", str(survey.obstacles)]
    r = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=600)
    if r.returncode != 0 or not path.exists():
        why = (r.stderr.strip().splitlines() or ["failed"])[-1]
        return None, why[:90]
    return path, ""


def drive(plan_path: Path, lossy: bool, speedup: float, log: Path, lockstep: bool = True) -> dict:
    """One closed-loop run; the run's JSON summary plus the simulator's truth."""
    extra = ["--duration", "30000", "--seed", "1"]
    extra += ["--wait-for-companion"] if lockstep else ["--no-lockstep"]
    if lossy:
        extra += ["--tool-ignore-fraction", "0.05"]
    result: dict = {}
    with running_sim(sim_argv(plan_path, speedup, *extra), cwd=ROOT) as sim:
        addr = sim.addresses
        mav = addr["mavlink"]
        with contextlib.ExitStack() as stack:
            if lossy:
                port = int(mav.rsplit(":", 1)[1])
                profile = LinkProfile(loss=0.10)
                proxy = stack.enter_context(
                    LossyProxy(
                        ("127.0.0.1", port), up=profile, down=profile, seed=1, lifetime_s=3600
                    )
                )
                mav = proxy.address
            t0 = time.monotonic()
            r = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "mission",
                    "run",
                    mav,
                    "--plan",
                    str(plan_path),
                    "--can",
                    addr["can"],
                    "--log",
                    str(log),
                    "--json",
                    "--retries",
                    "30",
                ],
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=3600,
            )
            result["wall_s"] = time.monotonic() - t0
            result["code"] = r.returncode
            lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
            result["run"] = json.loads(lines[-1]) if lines else {}
            if r.returncode != 0:
                result["error"] = (r.stderr.strip().splitlines() or ["?"])[-1][:100]
    result["truth"] = sim.stopped
    log.with_suffix(".truth.json").write_text(json.dumps(sim.stopped, indent=1))
    return result


def row(
    survey: Survey,
    planner: str,
    obstacles: bool,
    cond: str,
    plan_path: Path | None,
    why: str,
    res: dict | None,
) -> str:
    head = f"| {survey.name} | {'yes' if obstacles else 'no'} | {planner} | {cond} "
    if plan_path is None or res is None:
        return head + f"| no valid plan: {why} | | | | | | |"
    p = load_plan(plan_path)
    unreachable = p.unreachable_ids()
    planned = {i for i, w in enumerate(p.weeds) if w.id not in unreachable}
    reachable = len(planned)
    truth = res["truth"].get("tool", {})
    if "extracted_weeds" in truth:  # distinct planned weeds, not actuations
        extracted = len(planned & set(truth["extracted_weeds"]))
    else:
        extracted = min(int(truth.get("extracted", 0)), reachable)
    rate = 100.0 * extracted / reachable if reachable else math.nan
    run = res.get("run", {})
    ft = run.get("field_time_s", math.nan)
    plan_ft = p.metrics.get("field_time_s", math.nan)
    note = "" if res.get("code") == 0 else f" (run failed: {res.get('error', '')})"
    return (
        head + f"| {extracted} / {reachable} | **{rate:.1f}**{note} | {ft:.0f} | "
        f"{plan_ft:.0f} | {run.get('resends', 0)} | {run.get('late_triggers', '')} | "
        f"{res.get('wall_s', math.nan):.0f} |"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--speedup", type=float, default=25.0)
    ap.add_argument("--quick", action="store_true", help="the small dataset only")
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="PATTERN",
        help="run only the cases matching SURVEY[-obst]:PLANNER:CONDITION, shell-style "
        "(e.g. example:behavioral:lossy, 'thesis:*:RTK'); repeatable; implies --no-write",
    )
    ap.add_argument("--keep", type=Path, help="keep plans and MCAP logs in this directory")
    ap.add_argument(
        "--section",
        default="loop_bench",
        help="section of docs/benchmarks.md to write (default loop_bench)",
    )
    ap.add_argument(
        "--hogs", type=int, default=0, metavar="N", help="run beside N CPU-bound processes"
    )
    ap.add_argument(
        "--no-lockstep", action="store_true", help="the simulator runs free (no lockstep)"
    )
    args = ap.parse_args(argv)
    planners = [p for p in args.planners.split(",") if p]
    rows: list[str] = []
    loads: list[float] = []

    def wanted(survey: Survey, obstacles: bool, planner: str, cond: str) -> bool:
        name = f"{survey.key}{'-obst' if obstacles else ''}:{planner}:{cond}".lower()
        return not args.only or any(fnmatch.fnmatchcase(name, p.lower()) for p in args.only)

    with contextlib.ExitStack() as keep:
        keep.enter_context(cpu_hogs(args.hogs))
        if args.keep is not None:
            args.keep.mkdir(parents=True, exist_ok=True)
            out = args.keep
        else:
            out = Path(keep.enter_context(tempfile.TemporaryDirectory(prefix="loop_bench_")))
        surveys = [thesis_like(out)]
        if not args.quick:
            surveys.insert(
                0,
                Survey(
                    "example (pasture, 148 weeds)",
                    EXAMPLE / "survey.csv",
                    EXAMPLE / "field.geojson",
                    EXAMPLE / "obstacles.geojson",
                    "example",
                ),
            )
        for survey in surveys:
            for obstacles in [False, True] if survey.obstacles else [False]:
                for planner in planners:
                    conds = [
                        (c, lossy)
                        for c, lossy in (("RTK", False), ("lossy", True))
                        # the link conditions do not depend on the obstacles
                        if not (lossy and obstacles) and wanted(survey, obstacles, planner, c)
                    ]
                    if not conds:
                        continue
                    path, why = plan(survey, planner, obstacles, out)
                    for cond, lossy in conds:
                        res = None
                        if path is not None:
                            log = out / f"{path.stem}-{cond}.mcap"
                            res = drive(path, lossy, args.speedup, log, not args.no_lockstep)
                        loads.append(os.getloadavg()[0])
                        r = row(survey, planner, obstacles, cond, path, why, res)
                        print(r, file=sys.stderr, flush=True)
                        rows.append(r)
    cmd = "python benchmarks/loop_bench.py" + "".join(
        f" {a}" for a in (argv if argv is not None else sys.argv[1:])
    )
    body = "\n".join(
        [
            "## Closed loop: `mission run` against the simulator, per planner",
            "",
            f"Command: `{cmd}` (speed-up {args.speedup:g}"
            + (", a ceiling: lockstep" if not args.no_lockstep else ", free-running")
            + (f"; beside {args.hogs} CPU-bound hog processes" if args.hogs else "")
            + ")",
            "",
            f"Measured on: {machine_info()}; load average (1 min) after the runs "
            f"{min(loads, default=math.nan):.1f} .. {max(loads, default=math.nan):.1f}",
            "",
            "Removal = weeds the simulated tool extracted (its ground truth) / reachable weeds of "
            "the plan. *RTK*: GNSS 2 cm 1-sigma, correlated over 2 s; *lossy*: plus 10 % MAVLink "
            "loss each way and a tool that ignores 5 % of trigger frames. Field time: vehicle "
            "clock, start to last waypoint (plan: the plan's own estimate). Targets: >= 99.5 % "
            "(RTK), >= 99 % (lossy). Thesis, real robot: 92.4 % without obstacles, 83.2 % with, "
            "78.5 % for the graph-search path.",
            "",
            "| survey | obstacles | planner | condition | extracted | removal % | field time s "
            "| plan field time s | re-sends | late triggers | wall s |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
            *rows,
        ]
    )
    print(body)
    if not args.no_write and not args.only:
        replace_section(ROOT / "docs" / "benchmarks.md", args.section, body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
