"""`make demo`: the bundled example survey taken through every stage that exists.

Each stage is the real `mission` command run in-process, so the demo shows what a user gets.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mission.cli import main as mission

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "pasture"


def stage(title: str, argv: list[str]) -> None:
    print(f"\n== {title}\n$ mission {' '.join(argv)}", flush=True)
    t0 = time.perf_counter()
    code = mission(argv)
    if code != 0:
        print(f"demo: stage '{title}' failed with exit code {code}", file=sys.stderr)
        raise SystemExit(code)
    print(f"   ({time.perf_counter() - t0:.1f} s)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="demo", help="output folder (default: ./demo)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    survey = EXAMPLE / "survey.csv"
    plan = out / "plan.json"

    stage("plan the example survey", [
        "plan", str(survey), "--field", str(EXAMPLE / "field.geojson"),
        "-o", str(plan), "--plot", str(out / "plan.png"), "--geojson", str(out / "plan.geojson"),
    ])
    stage("validate the plan independently", ["validate", "--plan", str(plan)])
    stage("export for QGroundControl", ["export", "--plan", str(plan), "--format", "qgc", "-o", str(out / "mission.plan")])
    stage("export as QGC WPL 110 waypoints", [
        "export", "--plan", str(plan), "--format", "waypoints", "-o", str(out / "mission.waypoints"),
    ])

    print(f"\ndemo: done. Outputs in {out}/:")
    for f in sorted(out.iterdir()):
        print(f"  {f.name:24s} {f.stat().st_size:>10,d} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
