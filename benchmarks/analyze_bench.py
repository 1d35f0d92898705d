"""`mission analyze --json` on a synthetic one-hour run: 36 000 fixes at 10 Hz, 2 000 weeds.

    .venv/bin/python benchmarks/analyze_bench.py            # prints the section, updates docs/benchmarks.md
    .venv/bin/python benchmarks/analyze_bench.py --no-docs

Target (benchmark, not a test): <= 3 s for the whole command, smoothing included (the
report's plots not counted). The log is written with replay.logformat.RunLogWriter, as
`mission run` writes one: a lawnmower path (26 rows of 98.7 m, 2 m U-turns, 54 000 samples)
driven on the plan's speed profile with 2 cm GNSS noise, telemetry and tool estimates at 10 Hz,
a trigger and two status answers per weed, 2 % of the weeds scripted to fail.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # the synthetic-run fixture, tests/_synthetic.py

import numpy as np  # noqa: E402
from _synthetic import lawnmower, synthetic_plan, write_synthetic_run  # noqa: E402

from mission.bench import machine_info, replace_section  # noqa: E402
from replay.analysis import analyze, json_ready  # noqa: E402
from replay.logformat import read_run_log  # noqa: E402
from replay.trajectory import rts_smooth  # noqa: E402

TARGET_S = 3.0
ROWS, ROW_M, WEEDS = 26, 98.7, 2000


def build_log(path: Path) -> None:
    rng = np.random.default_rng(1)
    row = rng.integers(0, ROWS, WEEDS)
    along = rng.uniform(1.0, ROW_M - 1.0, WEEDS)
    x = np.where(row % 2 == 0, along, ROW_M - along)
    y = row * 4.0 + rng.uniform(-0.2, 0.2, WEEDS)
    plan = synthetic_plan(lawnmower(ROWS, ROW_M), np.column_stack([x, y]))
    fails = rng.choice(WEEDS, WEEDS // 50, replace=False)
    kinds = ("fault", "no_ack", "missed", "skip")
    outcomes = {f"w{i}": kinds[k % 4] for k, i in enumerate(fails)}
    write_synthetic_run(path, plan, noise_m=0.02, outcomes=outcomes, seed=2)


def best_of(n: int, fn) -> float:
    best = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def fresh_import_s(module: str, repeat: int) -> float:
    """Wall time a fresh interpreter spends importing ``module`` (minus a bare start)."""

    def run(code: str) -> None:
        subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=60)

    return max(
        best_of(repeat, lambda: run(f"import {module}")) - best_of(repeat, lambda: run("")), 0.0
    )


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeat", type=int, default=3, help="runs per timing; the best is kept")
    ap.add_argument("--no-docs", action="store_true", help="do not update docs/benchmarks.md")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        log_path = Path(tmp) / "hour.mcap"
        t0 = time.perf_counter()
        build_log(log_path)
        t_build = time.perf_counter() - t0
        size_mb = log_path.stat().st_size / 1e6

        cmd = [sys.executable, "-m", "mission", "analyze", str(log_path), "--json"]
        out: dict = {}

        def cli() -> None:
            res = subprocess.run(
                cmd, cwd=ROOT, capture_output=True, text=True, check=True, timeout=120
            )
            out.update(json.loads(res.stdout))

        t_cli = best_of(args.repeat, cli)
        log = read_run_log(log_path)
        t_read = best_of(args.repeat, lambda: read_run_log(log_path))
        t_smooth = best_of(args.repeat, lambda: json.dumps(json_ready(analyze(log).summary)))
        t_raw = best_of(args.repeat, lambda: analyze(log, smooth=False))
        fix_t = log.fixes.t
        fix_xy = np.column_stack([log.fixes["lat"], log.fixes["lon"]]) * 1e5  # ~metres: timing
        t_rts = best_of(args.repeat, lambda: rts_smooth(fix_t, fix_xy, 0.02))
        t_import_filterpy = fresh_import_s("filterpy.kalman", args.repeat)

    ok = t_cli <= TARGET_S
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    body = (
        "## Run analysis: one hour at 10 Hz (`mission analyze --json`)\n\n"
        "Command: `python benchmarks/analyze_bench.py`\n\n"
        f"Measured on: {machine_info()}; load average {load} during the run\n\n"
        f"Synthetic log ({size_mb:.1f} MB MCAP, written in {t_build:.1f} s): {out['samples']} fixes,"
        f" {out['weeds_planned']} weeds, a {out['route_length_planned_m']:.0f} m lawnmower path of "
        f"54 000 samples, {out['duration_s']:.0f} s of run. Best of {args.repeat}.\n\n"
        "| stage | time s |\n|---|---|\n"
        f"| `mission analyze LOG --json`, whole process (interpreter start, imports, read, smoothing, "
        f"analysis, JSON) | **{t_cli:.2f}** (target ≤ {TARGET_S:.0f}: {'met' if ok else 'NOT met'}) |\n"
        f"| read + decode the log (`read_run_log`) | {t_read:.2f} |\n"
        f"| analysis with RTS smoothing (+ JSON) | {t_smooth:.2f} |\n"
        f"| analysis without smoothing | {t_raw:.2f} |\n"
        f"| of the smoothed analysis: the RTS smoother alone (`rts_smooth`, {len(fix_t)} fixes) "
        f"| {t_rts:.2f} |\n"
        f"| of the whole process: importing filterpy (fresh interpreter) | {t_import_filterpy:.2f} |\n\n"
        f"Result: removal rate {100 * out['removal_rate']:.1f} %, cross-track RMS "
        f"{100 * out['cross_track_rmse_m']:.2f} cm, ATE RMSE {100 * out['ate_rmse_m']:.2f} cm "
        f"(2 cm fix noise, smoothed), start offset recovered {out['time_offset_s'] - 1000.0:+.4f} s.\n"
    )
    print(body)
    if not args.no_docs:
        replace_section(ROOT / "docs" / "benchmarks.md", "analyze_bench", body)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
