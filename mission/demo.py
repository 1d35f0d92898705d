"""`make demo`: the bundled example survey taken through every stage that exists.

Each stage is the real `mission` command run in-process, so the demo shows what a user gets.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from mission.cli import main as mission
from mission.simproc import running_sim, sim_argv

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "pasture"


def stage(title: str, argv: list[str]) -> None:
    print(f"\n== {title}\n$ mission {' '.join(argv)}", flush=True)
    t0 = time.perf_counter()
    code = mission(argv)
    if code != 0:
        print(f"demo: stage '{title}' failed with exit code {code}", file=sys.stderr)
        raise SystemExit(code)
    print(f"   ({time.perf_counter() - t0:.1f} s)")


@contextlib.contextmanager
def simulator(plan: Path, speedup: float) -> Iterator[dict[str, str]]:
    """`mission sim` as a subprocess on free loopback ports; always stopped on the way out."""
    # lockstep from time 0: the simulator waits for `mission run`, however busy the machine
    argv = sim_argv(
        plan, speedup, "--exit-when-done", "--wait-for-companion", "--duration", "20000"
    )
    print(
        f"\n== start the simulated rover and tool\n$ {' '.join(['mission', *argv[3:]])}", flush=True
    )
    try:
        with running_sim(argv) as sim:
            print("   READY " + " ".join(f"{k}={v}" for k, v in sim.addresses.items()))
            yield sim.addresses
    except RuntimeError as exc:
        raise SystemExit(f"demo: {exc}") from None
    if sim.stopped:  # filled in once running_sim has stopped the child
        print(f"   simulator: STOPPED {json.dumps(_brief(sim.stopped))}")


def _brief(stopped: dict) -> dict:
    """The simulator's STOPPED summary without its per-weed lists (the run log has those)."""
    brief = dict(stopped)
    tool = brief.get("tool")
    if isinstance(tool, dict):
        brief["tool"] = {k: v for k, v in tool.items() if not isinstance(v, list)}
    return brief


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="demo", help="output folder (default: ./demo)")
    ap.add_argument(
        "--speedup",
        type=float,
        default=25.0,
        help="simulated seconds per wall second for the closed loop (default 25)",
    )
    ap.add_argument(
        "--min-removal",
        type=float,
        default=99.5,
        metavar="PCT",
        help="fail (exit 1) when the run extracts fewer than PCT %% of the reachable weeds "
        "(default 99.5)",
    )
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    survey = EXAMPLE / "survey.csv"
    plan = out / "plan.json"

    stage(
        "plan the example survey",
        [
            "plan",
            str(survey),
            "--field",
            str(EXAMPLE / "field.geojson"),
            "-o",
            str(plan),
            "--plot",
            str(out / "plan.png"),
            "--geojson",
            str(out / "plan.geojson"),
        ],
    )
    stage("validate the plan independently", ["validate", "--plan", str(plan)])
    stage(
        "export for QGroundControl",
        [
            "export",
            "--plan",
            str(plan),
            "--format",
            "qgc",
            "-o",
            str(out / "mission.plan"),
        ],
    )
    stage(
        "export as QGC WPL 110 waypoints",
        [
            "export",
            "--plan",
            str(plan),
            "--format",
            "waypoints",
            "-o",
            str(out / "mission.waypoints"),
        ],
    )

    # The closed loop: the simulated rover and tool in their own process, `mission run` here.
    log = out / "run.mcap"
    log.unlink(missing_ok=True)  # the demo's own earlier log: a run log is never overwritten
    with simulator(plan, args.speedup) as sim:
        stage(
            f"drive the mission in the simulator ({args.speedup:g}x)",
            [
                "run",
                sim["mavlink"],
                "--plan",
                str(plan),
                "--can",
                sim["can"],
                "--log",
                str(log),
                "--min-removal",
                f"{args.min_removal:g}",
            ],
        )
    if (Path(__file__).parent / "commands" / "analyze.py").exists():
        stage("analyse the run", ["analyze", str(log), "--report", str(out / "report")])

    print(f"\ndemo: done. Outputs in {out}/:")
    for f in sorted(out.iterdir()):
        print(f"  {f.name:24s} {f.stat().st_size:>10,d} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
