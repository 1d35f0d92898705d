"""Interrupted missions on the example survey: Ctrl-C part-way then `--resume`, and a tool that
misses weeds at random finished by revisit passes (docs/run.md, "Interrupted missions").

Everything runs as separate processes on loopback, as `make demo` does: `mission plan` on
examples/pasture, `mission sim` (lockstep from time 0, seeded), `mission run`, and
`mission analyze` over the logs for the chain result (replay/chain.py). Ground truth is the
simulator's STOPPED line (distinct weeds its tool really extracted).

Cases:

* *interrupt*: `mission run --revisit 0` is stopped with SIGTERM (what Ctrl-C does, and a
  background job cannot be sent SIGINT) once ``--at`` (40 %) of the
  reachable weeds have been triggered, then `mission run --resume run-1.mcap` finishes the
  field on the same simulator (the rover taken over armed in HOLD);
* *misses*: a tool that misses ``--miss`` (10 %) of the weeds it had under it, at random, and
  one run with ``--revisit 1`` (and, for comparison, ``--revisit 0``).

    python benchmarks/resume_bench.py [--planner behavioral] [--speedup 25] [--no-write]
        [--keep DIR] [--cases interrupt,misses0,misses1]

prints a Markdown section and writes it into docs/benchmarks.md (section ``resume_bench``).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.bench import machine_info, replace_section  # noqa: E402
from mission.simproc import running_sim, sim_argv  # noqa: E402
from replay.logformat import read_run_log  # noqa: E402

EXAMPLE = ROOT / "examples" / "pasture"
PY = sys.executable
RUN_WALL_S = 1800.0  # a safety net per run, not a target


def _mission(*argv: str, timeout: float = 600.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PY, "-m", "mission", *argv], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def _run_argv(sim, plan: Path, log: Path, *extra: str) -> list[str]:
    a = sim.addresses
    return [
        PY, "-m", "mission", "run", a["mavlink"], "--plan", str(plan), "--can", a["can"],
        "--log", str(log), "--timeout", "10", "--json", *extra,
    ]  # fmt: skip


def _triggered(log: Path) -> int:
    try:
        rl = read_run_log(log)
    except Exception:  # noqa: BLE001 - not readable yet
        return 0
    return int((rl.triggers["attempt"] == 1).sum()) if len(rl.triggers) else 0


def _chain(*logs: Path) -> dict:
    out = _mission("analyze", *map(str, logs), "--json")
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    return json.loads(out.stdout)["mission"]


def _summary(stdout: str) -> dict:
    lines = [ln for ln in stdout.splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if lines else {}


def interrupt_case(plan: Path, reachable: int, d: Path, speedup: float, at: float) -> dict:
    log1, log2 = d / "interrupt-1.mcap", d / "interrupt-2.mcap"
    extra = ("--wait-for-companion", "--seed", "1", "--duration", "20000")
    with running_sim(sim_argv(plan, speedup, *extra), cwd=ROOT) as sim:
        first = subprocess.Popen(
            _run_argv(sim, plan, log1, "--revisit", "0"),
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        end = time.monotonic() + RUN_WALL_S
        while _triggered(log1) < at * reachable and time.monotonic() < end:
            if first.poll() is not None:
                break
            time.sleep(0.5)
        first.send_signal(signal.SIGTERM)
        out1, _ = first.communicate(timeout=120)
        second = subprocess.run(
            _run_argv(sim, plan, log2, "--resume", str(log1)),
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=RUN_WALL_S,
        )
    if second.returncode != 0:
        raise RuntimeError(second.stderr)
    m = _chain(log1, log2)
    s1, s2 = _summary(out1), _summary(second.stdout)
    return {
        "case": f"stopped (SIGTERM) at {100 * at:.0f} %, then --resume",
        "truth": len(sim.stopped.get("tool", {}).get("extracted_weeds", [])),
        "m": m,
        "field_s": [s1.get("field_time_s"), s2.get("field_time_s")],
    }


def misses_case(plan: Path, d: Path, speedup: float, miss: float, revisit: int) -> dict:
    log = d / f"misses-revisit{revisit}.mcap"
    extra = ("--wait-for-companion", "--seed", "3", "--exit-when-done")
    extra += ("--tool-miss-fraction", f"{miss:g}", "--duration", "20000")
    with running_sim(sim_argv(plan, speedup, *extra), cwd=ROOT) as sim:
        run = subprocess.run(
            _run_argv(sim, plan, log, "--revisit", str(revisit)),
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=RUN_WALL_S,
        )
    if run.returncode != 0:
        raise RuntimeError(run.stderr)
    s = _summary(run.stdout)
    return {
        "case": f"tool misses {100 * miss:.0f} %, --revisit {revisit}",
        "truth": len(sim.stopped.get("tool", {}).get("extracted_weeds", [])),
        "m": _chain(log),
        "field_s": [s.get("field_time_s")],
        "random_misses": sim.stopped.get("tool", {}).get("random_misses"),
    }


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="behavioral")
    ap.add_argument("--speedup", type=float, default=25.0)
    ap.add_argument("--at", type=float, default=0.4, help="interrupt at this fraction")
    ap.add_argument("--miss", type=float, default=0.1, help="the tool's random miss rate")
    ap.add_argument(
        "--cases", default="interrupt,misses0,misses1", help="comma-separated, in this order"
    )
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--keep", type=Path, help="keep the plans and logs in DIR")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        d = args.keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        plan = d / "plan.json"
        out = _mission(
            "plan", str(EXAMPLE / "survey.csv"), "--field", str(EXAMPLE / "field.geojson"),
            "--planner", args.planner, "-o", str(plan), "-q",
        )  # fmt: skip
        if out.returncode != 0:
            raise SystemExit(out.stderr)
        doc = json.loads(plan.read_text(encoding="utf-8"))
        reachable = len(doc["weeds"]) - len(doc.get("unreachable", []))
        t0 = time.monotonic()
        cases = {
            "interrupt": lambda: interrupt_case(plan, reachable, d, args.speedup, args.at),
            "misses0": lambda: misses_case(plan, d, args.speedup, args.miss, 0),
            "misses1": lambda: misses_case(plan, d, args.speedup, args.miss, 1),
        }
        rows = [cases[c.strip()]() for c in args.cases.split(",") if c.strip()]
        wall = time.monotonic() - t0
    lines = [
        "## Interrupted missions and revisit passes (`benchmarks/resume_bench.py`)",
        "",
        f"examples/pasture, {args.planner} planner, {reachable} reachable weeds; `mission sim` "
        f"in lockstep (speed-up ceiling {args.speedup:g}), RTK noise; {wall:.0f} s of wall for "
        f"all cases on a shared machine ({machine_info()}).",
        "",
        "| case | removal (chain) | after each pass | extracted twice | triggers after "
        "extracted | truth: weeds extracted | field time (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        m = r["m"]
        passes = " → ".join(f"{p['kind']} {_pct(p['removal_after'])}" for p in m["passes"])
        field = " + ".join(f"{f:.0f}" for f in r["field_s"] if f is not None)
        lines.append(
            f"| {r['case']} | {_pct(m['removal_rate'])} ({m['weeds_extracted']}/"
            f"{m['weeds_planned']}) | {passes} | {m['weeds_extracted_twice']} | "
            f"{m['triggers_after_extracted']} | {r['truth']} | {field} |"
        )
    body = "\n".join(lines) + "\n"
    print(body)
    if not args.no_write:
        replace_section(ROOT / "docs" / "benchmarks.md", "resume_bench", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
