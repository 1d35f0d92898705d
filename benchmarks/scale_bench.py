"""Field scale (issue 18): `mission plan`, `mission validate` and `mission export --format poses`
on 10 000 ... 200 000 clustered weeds on 10 ha, each in its own process.

    .venv/bin/python benchmarks/scale_bench.py                       # all sizes, updates the docs
    .venv/bin/python benchmarks/scale_bench.py --sizes 10000 --no-docs

The surveys are :func:`planner.datasets.generate_scale` (seed 18: 40 clustered patches and 20 %
uniform weeds on a 316 m square), written as lat/lon CSV around 45.8 N 15.96 E, so reading
includes the WGS84 conversion. Each command runs as a child process; its wall time is measured
here, its CPU time (user + system) and peak RSS come from the child's own resource usage
(``os.wait4``), and ``mission plan --timings`` reports each stage. Targets at 100 000 weeds on
2 cores: plan end to end <= 60 s wall (behavioral), peak RSS <= 1 GB, plan file <= 100 MB,
`mission validate` <= 30 s.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mission.bench import machine_info, replace_section  # noqa: E402
from mission.geo import EnuFrame, Origin  # noqa: E402
from planner.datasets import SCALE_SEED, SCALE_SIDE_M, generate_scale  # noqa: E402

SIZES = (10_000, 20_000, 50_000, 100_000, 200_000)
ORIGIN = Origin(45.8, 15.96, 120.0)
PLOT = ROOT / "docs" / "bench-plots" / "scale.png"
RESULTS = ROOT / "docs" / "bench-plots" / "scale.json"
_TIMING = re.compile(r"^timing: (\S+) ([\d.]+) s wall, ([\d.]+) s cpu$")


@dataclass
class Run:
    """One child process: wall (measured here), CPU and peak RSS (its rusage), exit status."""

    wall_s: float
    cpu_s: float
    rss_mb: float
    status: int
    stderr: str = ""


@dataclass
class Row:
    weeds: int
    planner: str
    plan: Run
    stages: dict[str, tuple[float, float]] = field(default_factory=dict)  # stage: (wall, cpu)
    plan_mb: float = 0.0
    samples: int = 0
    pieces: int = 0
    waypoints: int = 0
    route_m: float = 0.0
    valid: bool = False
    validate: Run | None = None
    export: Run | None = None
    export_mb: float = 0.0
    load: str = ""


def write_survey(n: int, seed: int, out: Path) -> None:
    """The n-weed survey of ``seed`` as a lat/lon CSV (10 decimals: 10 µm)."""
    xy = generate_scale(n, seed)
    lat, lon, _ = EnuFrame(ORIGIN).to_geodetic(xy[:, 0], xy[:, 1])
    rows = [f"W{i + 1},{a:.10f},{b:.10f}\n" for i, (a, b) in enumerate(zip(lat, lon, strict=True))]
    out.write_text("id,lat,lon\n" + "".join(rows))


def run_child(cmd: list[str], timeout_s: float) -> Run:
    """Run ``cmd``; wall time here, CPU and peak RSS from wait4 (the child's own usage)."""
    import tempfile
    import threading

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, env=env)
        killer = threading.Timer(timeout_s, proc.kill)  # bounded: a stuck child is killed
        killer.start()
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            killer.cancel()
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
        err.seek(0)
        text = err.read()
    return Run(
        wall,
        usage.ru_utime + usage.ru_stime,
        usage.ru_maxrss / 1024.0,
        proc.returncode,
        text[-4000:],
    )


def stages_of(stderr: str) -> dict[str, tuple[float, float]]:
    out = {}
    for line in stderr.splitlines():
        m = _TIMING.match(line.strip())
        if m:
            out[m.group(1)] = (float(m.group(2)), float(m.group(3)))
    return out


def bench_one(n: int, planner: str, seed: int, work: Path, export: bool, timeout_s: float) -> Row:
    survey = work / f"survey_{n}.csv"
    if not survey.exists():
        write_survey(n, seed, survey)
    plan = work / f"plan_{planner}_{n}.json"
    py = sys.executable
    load0 = os.getloadavg()[0]
    res = run_child(
        [py, "-m", "mission", "plan", str(survey), "--planner", planner, "-o", str(plan)]
        + ["-q", "--timings"],
        timeout_s,
    )
    row = Row(weeds=n, planner=planner, plan=res, stages=stages_of(res.stderr))
    if res.status != 0 or not plan.exists():
        print(f"  plan failed ({res.status}): {res.stderr[-500:]}", file=sys.stderr)
        return row
    row.plan_mb = plan.stat().st_size / 1e6
    doc = json.loads(plan.read_text())
    pieces = doc["path"].get("pieces")
    row.pieces = len(pieces) if pieces is not None else 0
    row.samples = (
        int(sum(p[5] for p in pieces)) if pieces is not None else len(doc["path"]["poses"])
    )
    row.waypoints = len(doc["waypoints"])
    row.route_m = float(doc["metrics"]["route_length_m"])
    del doc
    row.validate = run_child([py, "-m", "mission", "validate", "--plan", str(plan)], timeout_s)
    row.valid = row.validate.status == 0
    if export:
        csv = work / f"path_{planner}_{n}.csv"
        row.export = run_child(
            [py, "-m", "mission", "export", "--plan", str(plan), "--format", "poses"]
            + ["-o", str(csv)],
            timeout_s,
        )
        row.export_mb = csv.stat().st_size / 1e6 if csv.exists() else 0.0
        csv.unlink(missing_ok=True)
    row.load = f"{load0:.1f} .. {os.getloadavg()[0]:.1f}"
    return row


def rows_from_log(text: str) -> list[Row]:
    """The rows a run printed to stderr as each size finished (its table lines), for
    ``--from-log``: the docs and the plot of a run that was stopped before the largest size."""
    rows = []
    for line in text.splitlines():
        c = [x.strip() for x in line.strip().strip("|").split("|")]
        if len(c) != 16 or not c[0].isdigit() or "–" in c[5]:
            continue  # not a row, or a size whose plan did not finish
        names = ("read", "plan", "build", "certify", "write")
        stages = {  # the table's stage column is CPU time
            k: (float("nan"), float(v)) for k, v in zip(names, c[5].split(" / "), strict=True)
        }
        samples, pieces = c[8].replace("(", "").replace(")", "").split()
        val_wall, val_cpu = c[11].replace("(", "").replace(")", "").split()
        exp = c[13].replace("(", "").replace(")", "").split()
        row = Row(
            weeds=int(c[0]),
            planner=c[1],
            plan=Run(float(c[2]), float(c[3]), float(c[4]), 0),
            stages=stages,
            plan_mb=float(c[7]),
            samples=int(samples),
            pieces=int(pieces),
            waypoints=int(c[9]),
            route_m=float(c[10]) * 1000,
            valid=c[14] == "yes",
            validate=Run(float(val_wall), float(val_cpu), float(c[12]), 0),
            export=Run(float(exp[0]), float("nan"), float("nan"), 0) if len(exp) == 2 else None,
            export_mb=float(exp[1]) if len(exp) == 2 else 0.0,
            load=c[15],
        )
        rows.append(row)
    return rows


def load_note(rows: list[Row]) -> str:
    """What the load averages of the rows say about their wall times (a shared machine)."""
    loads = [float(x) for r in rows for x in r.load.split(" .. ") if x]
    if not loads:
        return ""
    cores = os.cpu_count() or 1
    top = max(loads)
    if top <= cores:
        return (
            f" Load average during the runs {min(loads):.1f} … {top:.1f} on {cores} cores: "
            "the wall times are those of a machine this benchmark had (nearly) to itself."
        )
    return (
        f" **The machine was shared**: load average {min(loads):.1f} … {top:.1f} on {cores} "
        "cores (other work beside this benchmark), so the wall times include waiting for a "
        "core and say little about the targets; CPU time and peak RSS are each process's own, "
        "though CPU time grows too when other processes contend for the cores."
    )


def table(rows: list[Row]) -> str:
    head = (
        "| weeds | planner | plan wall s | plan CPU s | peak RSS MB | read / plan / build / "
        "certify / write CPU s | start-up CPU s | plan file MB | samples (pieces) | waypoints "
        "| route km | validate wall s (CPU) | validate RSS MB | poses CSV s (MB) | valid | "
        "load |\n|" + "---|" * 16
    )
    lines = [head]
    for r in rows:
        st = r.stages
        inner = sum(c for _, c in st.values())
        stage_txt = " / ".join(
            f"{st[k][1]:.1f}" if k in st else "–"
            for k in ("read", "plan", "build", "certify", "write")
        )
        v = r.validate
        e = r.export
        lines.append(
            f"| {r.weeds} | {r.planner} | {r.plan.wall_s:.1f} | {r.plan.cpu_s:.1f} | "
            f"{r.plan.rss_mb:.0f} | {stage_txt} | {r.plan.cpu_s - inner:.1f} | "
            f"{r.plan_mb:.1f} | {r.samples} ({r.pieces}) | {r.waypoints} | "
            f"{r.route_m / 1000:.1f} | "
            + (f"{v.wall_s:.1f} ({v.cpu_s:.1f}) | {v.rss_mb:.0f}" if v else "– | –")
            + " | "
            + (f"{e.wall_s:.1f} ({r.export_mb:.0f})" if e else "–")
            + f" | {'yes' if r.valid else 'NO'} | {r.load} |"
        )
    return "\n".join(lines)


def plot(rows: list[Row], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for planner in sorted({r.planner for r in rows}):
        rs = sorted((r for r in rows if r.planner == planner), key=lambda r: r.weeds)
        n = [r.weeds / 1000 for r in rs]
        # CPU, not wall: on a shared machine wall time is mostly waiting for a core
        axes[0].plot(n, [r.plan.cpu_s for r in rs], "o-", label=f"{planner}: plan, CPU")
        axes[0].plot(
            n, [r.validate.cpu_s if r.validate else None for r in rs], "s-", label="validate, CPU"
        )
        axes[1].plot(n, [r.plan.rss_mb for r in rs], "o-", label=f"{planner}: plan")
        axes[1].plot(
            n, [r.validate.rss_mb if r.validate else None for r in rs], "s-", label="validate"
        )
        axes[2].plot(n, [r.plan_mb for r in rs], "o-", label=f"{planner}: plan.json")
    axes[0].axhline(60, color="grey", lw=0.8, ls=":")
    axes[1].axhline(1024, color="grey", lw=0.8, ls=":")
    axes[2].axhline(100, color="grey", lw=0.8, ls=":")
    for ax, title, unit in zip(
        axes,
        ("CPU time (user + system)", "peak RSS", "plan file"),
        ("s", "MB", "MB"),
        strict=True,
    ):
        ax.set_title(title)
        ax.set_xlabel("weeds (thousands)")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("mission plan / validate at field scale (10 ha, clustered; dotted: the targets)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--planner", default="behavioral", help="comma-separated planners")
    ap.add_argument("--seed", type=int, default=SCALE_SEED)
    ap.add_argument("--work", default="/tmp/weed-scale-bench", help="surveys and plans go here")
    ap.add_argument("--no-export", action="store_true", help="skip `mission export --format poses`")
    ap.add_argument("--timeout", type=float, default=3600.0, help="per command, s")
    ap.add_argument("--no-docs", action="store_true", help="do not update docs/benchmarks.md")
    ap.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="sizes measured at once (on a shared machine, more of its CPU: wall times then "
        "include this benchmark's own contention; CPU time and RSS are each process's own)",
    )
    ap.add_argument(
        "--from-log",
        metavar="FILE",
        help="no measuring: the table and plot from the rows an earlier run printed to stderr",
    )
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    from concurrent.futures import ThreadPoolExecutor

    cases = [(p, int(n)) for p in args.planner.split(",") for n in args.sizes.split(",")]

    def one(case: tuple[str, int]) -> Row:
        planner, n = case
        print(f"{planner} {n} ...", file=sys.stderr, flush=True)
        row = bench_one(n, planner, args.seed, work, not args.no_export, args.timeout)
        print(table([row]).splitlines()[-1], file=sys.stderr, flush=True)
        return row

    if args.from_log:
        rows = rows_from_log(Path(args.from_log).read_text())
    else:
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            rows = list(pool.map(one, cases))
    body = (
        "## Field scale: 10 000 … 200 000 weeds on 10 ha (issue 18)\n\n"
        "Command: `python benchmarks/scale_bench.py"
        + ("" if args.sizes == ",".join(map(str, SIZES)) else f" --sizes {args.sizes}")
        + ("" if args.planner == "behavioral" else f" --planner {args.planner}")
        + (f" --jobs {args.jobs}" if args.jobs > 1 else "")
        + (" --no-export" if args.no_export else "")
        + "`\n\n"
        f"Measured on: {machine_info()}\n\n"
        f"Surveys: `planner.datasets.generate_scale(n, seed={args.seed})`, "
        f"{SCALE_SIDE_M:g} m square (10 ha), 40 patches + 20 % uniform, lat/lon CSV; default "
        "field and start. Each command is its own process: wall measured around it, CPU "
        "(user + system) and peak RSS from its rusage; the CPU time of each stage from "
        "`mission plan --timings` (start-up = CPU − stages: interpreter, imports). Targets at "
        "100 000 weeds: plan ≤ 60 s wall, RSS ≤ 1 GB, file ≤ 100 MB, validate ≤ 30 s."
        + (
            f" {args.jobs} sizes were measured at once (`--jobs {args.jobs}`)."
            if args.jobs > 1
            else ""
        )
        + load_note(rows)
        + "\n\n"
        + table(rows)
        + "\n"
    )
    print(body)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    if not args.no_docs:
        RESULTS.write_text(json.dumps([asdict(r) for r in rows], indent=1) + "\n")
        plot(rows, PLOT)
        replace_section(
            ROOT / "docs" / "benchmarks.md",
            "scale_bench",
            body + "\n![growth with the number of weeds](bench-plots/scale.png)\n",
        )
    return 0 if all(r.valid for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
