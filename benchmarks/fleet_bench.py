"""Fleet benchmark (issue 19): makespan of K robots against one, and a simulated fleet run.

*Plans*: on the 10 000-weed thesis sets (planner/datasets.py, cases 1-4) the single robot's
plan (planner/pipeline.run_planner) and the fleet's for K = 2 and 4 (planner.fleet), the same
planner; the makespan ratio, the planned closest approach and every check of the fleet.
Targets: K = 2 <= 0.55 x, K = 4 <= 0.30 x.

*Loop*: the example survey (examples/pasture, field and obstacles) planned for 2 robots with
`mission plan --robots 2`, driven with `mission sim --robots 2` and one `mission run` per
robot (lockstep from time 0), every log analysed with `mission analyze`; removal = the sum
of the extracted weeds over the sum of the planned reachable ones (the simulators' truth
gives the same count), and the simulator's closest approach. Targets: >= 99.5 % removal,
no approach closer than the separation (3 m).

    python benchmarks/fleet_bench.py [--planner behavioral] [--cases 1,2,3,4] [--no-loop]
        [--no-plans] [--speedup 20] [--keep DIR] [--no-write]

prints Markdown and writes it into docs/benchmarks.md (section ``fleet_bench``).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.bench import machine_info, replace_section  # noqa: E402

EXAMPLE = ROOT / "examples" / "pasture"
PY = sys.executable


def _cpu() -> float:
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def plan_rows(planner: str, cases: list[int], n: int = 10_000) -> list[str]:
    from planner.datasets import thesis_problem
    from planner.fleet import plan_fleet
    from planner.params import PlanParams
    from planner.pipeline import run_planner

    params = PlanParams()
    rows = [
        "| case | weeds | single field time h | K | makespan h | × single | robots' field time h "
        "| closest approach m | seams timed | all valid, none lost | CPU s | wall s |",
        "|---:|---:|---:|---:|---:|---:|---|---:|---|---|---:|---:|",
    ]
    for case in cases:
        problem = thesis_problem(n, case, params)
        single = run_planner(problem, params, planner)
        t1 = single.metrics.field_time_s
        print(f"case {case}: single {t1 / 3600:.2f} h", file=sys.stderr, flush=True)
        for k in (2, 4):
            c0, w0 = _cpu(), time.perf_counter()
            fleet = plan_fleet(problem, params, k, planner=planner)
            cpu, wall = _cpu() - c0, time.perf_counter() - w0
            ratio = fleet.makespan_s / t1
            target = 0.55 if k == 2 else 0.30
            closest = fleet.separation.closest.distance_m if fleet.separation.closest else None
            times = ", ".join(f"{r.field_time_s / 3600:.2f}" for r in fleet.robots)
            rows.append(
                f"| {case} | {len(problem.weeds)} | {t1 / 3600:.2f} | {k} | "
                f"{fleet.makespan_s / 3600:.2f} | **{ratio:.3f}** "
                f"({'≤' if ratio <= target else '>'} {target}) | {times} | "
                f"{closest:.2f} | {'yes' if fleet.timing_ok else 'NO'} | "
                f"{'yes' if fleet.plans_ok and not fleet.lost else 'NO'} | {cpu:.0f} | {wall:.0f} |"
            )
            print(rows[-1], file=sys.stderr, flush=True)
    return rows


def loop_rows(planner: str, speedup: float, keep: Path | None) -> list[str]:
    tmp = Path(tempfile.mkdtemp(prefix="fleet-bench-")) if keep is None else keep
    tmp.mkdir(parents=True, exist_ok=True)
    out = tmp / "fleet"
    plan = subprocess.run(
        [PY, "-m", "mission", "plan", str(EXAMPLE / "survey.csv"), "--field",
         str(EXAMPLE / "field.geojson"), "--obstacles", str(EXAMPLE / "obstacles.geojson"),
         "--planner", planner, "--robots", "2", "--out-dir", str(out), "-q"],
        capture_output=True, text=True, timeout=1800, cwd=ROOT,
    )  # fmt: skip
    if plan.returncode != 0:
        raise SystemExit(f"mission plan --robots 2 failed: {plan.stderr}")
    record = json.loads((out / "fleet.json").read_text())
    c0, w0 = _cpu(), time.perf_counter()
    sim = subprocess.Popen(
        [PY, "-m", "mission", "sim", "--robots", "2", "--fleet", str(out), "--mavlink",
         "udpin:127.0.0.1:0", "--can", "slcan-server:127.0.0.1:0", "--speedup", str(speedup),
         "--wait-for-companion", "--exit-when-done", "--duration", "20000"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    runs = []
    try:
        ready = [sim.stdout.readline() for _ in range(2)]
        for k, line in enumerate(ready, start=1):
            fields = dict(f.split("=", 1) for f in line.split()[1:])
            runs.append(
                subprocess.Popen(
                    [
                        PY,
                        "-m",
                        "mission",
                        "run",
                        fields["mavlink"],
                        "--plan",
                        str(out / f"robot-{k}.json"),
                        "--can",
                        fields["can"],
                        "--log",
                        str(tmp / f"run-{k}.mcap"),
                        "--timeout",
                        "10",
                        "--json",
                    ],
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    text=True,
                    cwd=ROOT,
                )  # fmt: skip
            )
        for r in runs:
            r.communicate(timeout=7200)
        sim_out, _ = sim.communicate(timeout=300)
    finally:
        for p in [*runs, sim]:
            if p.poll() is None:
                p.terminate()
                p.wait(30)
    cpu, wall = _cpu() - c0, time.perf_counter() - w0
    fleet = json.loads(next(ln for ln in sim_out.splitlines() if ln.startswith("FLEET "))[6:])
    stopped = [
        json.loads(ln.split(" ", 2)[2]) for ln in sim_out.splitlines() if ln.startswith("STOPPED ")
    ]
    planned = extracted = 0
    per_robot = []
    for k in (1, 2):
        a = subprocess.run(
            [PY, "-m", "mission", "analyze", str(tmp / f"run-{k}.mcap"), "--json"],
            capture_output=True, text=True, timeout=600, cwd=ROOT,
        )  # fmt: skip
        res = json.loads(a.stdout)
        res = res[0] if isinstance(res, list) else res
        planned += res["weeds_planned"] - res.get("weeds_unreachable", 0)
        extracted += res["weeds_extracted"]
        per_robot.append(f"{res['weeds_extracted']}/{res['weeds_planned']}")
    truth = sum(len(s["tool"]["extracted_weeds"]) for s in stopped)
    ca = fleet["closest_approach"]
    removal = 100.0 * extracted / planned
    return [
        "| survey | planner | robots | weeds extracted (analyze, per robot) | removal | simulator "
        "truth | planned makespan min | sim time per robot s | closest approach m (separation) "
        "| CPU s | wall s |",
        "|---|---|---:|---|---:|---:|---:|---|---:|---:|---:|",
        f"| example (pasture, obstacles) | {planner} | 2 | {' + '.join(per_robot)} | "
        f"**{removal:.1f} %** | {truth} | {record['makespan_s'] / 60:.1f} | "
        f"{', '.join(str(round(s['sim_time_s'])) for s in stopped)} | "
        f"**{ca['closest']['distance_m']:.2f}** ({ca['separation_m']:g}, "
        f"{'ok' if ca['ok'] else 'TOO CLOSE'}) | {cpu:.0f} | {wall:.0f} |",
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="behavioral")
    ap.add_argument("--cases", default="1,2,3,4")
    ap.add_argument("--no-plans", action="store_true")
    ap.add_argument("--no-loop", action="store_true")
    ap.add_argument("--speedup", type=float, default=20.0)
    ap.add_argument("--keep", type=Path)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    parts = [
        "## Fleet (issue 19): `benchmarks/fleet_bench.py`",
        "",
        f"Machine: {machine_info()}; shared with other jobs (wall times are not speeds: "
        "CPU s is user + sys of this process and its children).",
        "",
    ]
    if not args.no_plans:
        parts += [
            f"**Makespan**, 10 000-weed thesis sets, planner `{args.planner}` for the single "
            "robot and every robot's share (targets: K = 2 ≤ 0.55 ×, K = 4 ≤ 0.30 ×):",
            "",
            *plan_rows(args.planner, [int(c) for c in args.cases.split(",")]),
            "",
        ]
    if not args.no_loop:
        parts += [
            "**Simulated fleet run** (targets ≥ 99.5 % removal, no approach closer than the "
            "separation):",
            "",
            *loop_rows(args.planner, args.speedup, args.keep),
            "",
        ]
    body = "\n".join(parts)
    print(body)
    if not args.no_write:
        replace_section(ROOT / "docs" / "benchmarks.md", "fleet_bench", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
