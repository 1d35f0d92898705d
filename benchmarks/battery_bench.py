"""Battery split of the example survey, driven part by part against the simulator.

`mission plan examples/pasture/survey.csv --field … --obstacles … --max-run-min M --out-dir`
splits the mission; each part is driven by `mission run` against its own `mission sim`
(started on the part file, so at the part's start pose: the start, then the depot pose the
previous part ended in), in lockstep, and its log analysed with `mission analyze --json`.
The result is the union over the parts: weeds extracted (the analysis of the logs, checked
against the simulator's ground truth) over the planned ones, and whether any weed was
extracted in two parts.

    python benchmarks/battery_bench.py [--max-run-min 10] [--planner behavioral]
        [--speedup 25] [--keep DIR] [--no-write]

prints a Markdown section and writes it into docs/benchmarks.md (section ``battery_bench``).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.bench import machine_info, replace_section  # noqa: E402
from mission.cli import main as mission  # noqa: E402
from mission.simproc import drive_plan  # noqa: E402

EXAMPLE = ROOT / "examples" / "pasture"


def _quiet(argv: list[str]) -> tuple[int, str]:
    """`mission ARGV` in-process, its stdout captured."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = mission(argv)
    return code, buf.getvalue()


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run(args: argparse.Namespace, work: Path) -> str:
    inputs = [
        str(EXAMPLE / "survey.csv"),
        "--field", str(EXAMPLE / "field.geojson"),
        "--obstacles", str(EXAMPLE / "obstacles.geojson"),
        "--planner", args.planner,
        # point weeds only: the example's R008 (sigma 0.2 m) would be an area target, and a
        # plan with area targets is not split (docs/run.md, "Runs that fit a battery")
        "--set", "robot.area_confidence=0",
    ]  # fmt: skip
    out = work / "parts"
    code, _ = _quiet(
        ["plan", *inputs, "--max-run-min", f"{args.max_run_min:g}", "--out-dir", str(out), "-q"]
    )
    if code != 0:
        raise SystemExit(f"battery_bench: mission plan failed ({code})")
    index = json.loads((out / "parts.json").read_text())
    rows, extracted, twice = [], {}, 0
    wall0, cpu0 = time.perf_counter(), _children_cpu_s()
    for entry in index["parts"]:
        log = work / f"run-{entry['part']}.mcap"
        log.unlink(missing_ok=True)  # a run log is never overwritten: an earlier --keep run
        t0 = time.perf_counter()
        done = drive_plan(out / entry["file"], log, speedup=args.speedup, timeout_s=3600)
        wall = time.perf_counter() - t0
        if done.returncode != 0:
            print(done.stderr, file=sys.stderr)
        code, text = _quiet(["analyze", str(log), "--json"])
        a = json.loads(text) if code == 0 else {}
        missed = {m["id"] for m in a.get("missed", [])}
        mine = set(entry["weeds"]) - missed if a else set()
        for w in mine:
            twice += w in extracted
            extracted[w] = entry["part"]
        truth = (done.stopped.get("tool") or {}).get("extracted")
        rows.append(
            f"| {entry['part']} | {len(entry['weeds'])} | {len(mine)} | {truth} | "
            f"{entry['field_time_s'] / 60:.2f} | {(a.get('field_time_s') or 0) / 60:.2f} | "
            f"{entry['route_length_m']:.0f} | {done.returncode} | {wall:.0f} |"
        )
        print(rows[-1], flush=True)
    wall_all, cpu_all = time.perf_counter() - wall0, _children_cpu_s() - cpu0
    planned = index["totals"]["weeds"]
    o, t, u = index["overhead"], index["totals"], index["unsplit"]
    load = os.getloadavg()[0]
    lines = [
        "## Runs that fit a battery: the example split and driven part by part",
        "",
        f"Command: `python benchmarks/battery_bench.py --max-run-min {args.max_run_min:g} "
        f"--planner {args.planner} --speedup {args.speedup:g}`",
        "",
        f"Measured on: {machine_info()}; the machine shared with other jobs (load average "
        f"{load:.1f} after the runs); wall {wall_all:.0f} s, CPU (user+sys of the simulator "
        f"and run processes) {cpu_all:.0f} s",
        "",
        f"The example survey (148 weeds, field and obstacles, {args.planner}, point weeds "
        "only: `--set robot.area_confidence=0`, as a plan with area targets is not split) "
        "split into "
        f"{t['parts']} parts of at most {args.max_run_min:g} min of field time, depot = the "
        f"start position. Split: {t['field_time_s'] / 60:.1f} min and "
        f"{t['route_length_m']:.0f} m against {u['field_time_s'] / 60:.1f} min and "
        f"{u['route_length_m']:.0f} m unsplit ({o['field_time_ratio']:.3f} × the field time, "
        f"{o['route_length_ratio']:.3f} × the length: the transits to and from the depot). "
        "Each part driven by `mission run` against its own `mission sim` (lockstep, RTK "
        "noise), its log analysed by `mission analyze`: extracted = the part's planned weeds "
        "the analysis does not list missed; truth = the simulator's count.",
        "",
        "| part | weeds | extracted | truth | plan min | run min | plan m | exit | wall s |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"Over all parts: **{len(extracted)} / {planned}** planned weeds extracted "
        f"(**{100 * len(extracted) / max(planned, 1):.1f} %**, target ≥ 99.5 %), "
        f"{twice} extracted in two parts (target 0); "
        f"{len(index['unreachable'])} unreachable weed(s) listed in part 1.",
    ]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-run-min", type=float, default=10.0)
    ap.add_argument("--planner", default="behavioral")
    ap.add_argument("--speedup", type=float, default=25.0)
    ap.add_argument("--keep", metavar="DIR", help="keep the parts and logs in DIR")
    ap.add_argument("--no-write", action="store_true", help="do not update docs/benchmarks.md")
    args = ap.parse_args()
    if args.keep:
        work = Path(args.keep)
        work.mkdir(parents=True, exist_ok=True)
        body = run(args, work)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            body = run(args, Path(tmp))
    print(body)
    if not args.no_write:
        replace_section(ROOT / "docs" / "benchmarks.md", "battery_bench", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
