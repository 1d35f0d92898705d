"""Drone surveys (issue 20): plan with sigma = 0.3 m fixes, drive the loop with the camera.

For each survey (its ids and positions are the TRUE weeds):

1. the drone fixes are the true positions moved by a seeded isotropic Gaussian of sigma per
   axis (sigma 0.3 m), written with ``sigma`` = 0.3;
2. ``mission plan`` the drone survey (area targets swept) and, for comparison, the same
   survey at RTK accuracy (the true positions, sigma 0.02 m); a lawnmower over the whole
   field is estimated from the field's geometry (:func:`mow_estimate`);
3. ``mission sim --truth`` (the true positions; camera: detects 98 % of the weeds in view on
   a pass, 2 cm noise) with ``mission run`` in lockstep, then ``mission analyze --truth``.

Prints a Markdown table. Usage:
    python benchmarks/drone_bench.py [--speedup 25] [--surveys pasture,thesis_500_case1]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
PY = sys.executable
SIGMA = 0.3


def mission(*argv: str, timeout: float = 3600) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [PY, "-m", "mission", *argv], capture_output=True, text=True, timeout=timeout, env=env
    )


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _write(path: Path, rows: list[tuple], header: tuple) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh).writerows([header, *rows])


def drone_fixes(truth: Path, out: Path, seed: int) -> None:
    """The drone's survey: each true weed moved by N(0, SIGMA) per axis (metres)."""
    rows = _rows(truth)
    lat = np.array([float(r["lat"]) for r in rows])
    lon = np.array([float(r["lon"]) for r in rows])
    rng = np.random.default_rng(seed)
    dn, de = rng.normal(0, SIGMA, (2, len(rows)))
    m_lat = 111_132.9  # metres per degree of latitude near 45 deg (0.1 % is 0.3 mm here)
    m_lon = m_lat * np.cos(np.radians(lat))
    _write(
        out,
        [
            (r["id"], f"{a + n / m_lat:.9f}", f"{o + e / mo:.9f}", SIGMA)
            for r, a, o, n, e, mo in zip(rows, lat, lon, dn, de, m_lon, strict=True)
        ],
        ("id", "lat", "lon", "sigma"),
    )


def rtk(truth: Path, out: Path) -> None:
    _write(
        out,
        [(r["id"], r["lat"], r["lon"], 0.02) for r in _rows(truth)],
        ("id", "lat", "lon", "sigma"),
    )


def mow_estimate(field: Path, robot_v=(0.8, 0.4), radius: float = 2.0, swath: float = 0.5) -> float:
    """Field time of a lawnmower over the whole field, from geometry: rows one swath
    (2 x (tool half-width - tracking margin)) apart along the field's long axis, each driven
    over its chord at v_straight, one half-turn of radius R at v_curved between rows (a
    lower bound: the row skipping's turns are at least that long). Not the lawnmower planner
    on a grid of weeds: on the thesis field that plan took over 20 min under load and failed
    validation (curvature), on the pasture it missed grid points at the irregular edge."""
    import shapely
    from shapely import affinity

    g = json.loads(field.read_text())
    feat = g["features"][0] if "features" in g else g
    ring = np.array(feat["geometry"]["coordinates"][0], dtype=float)
    lat0 = ring[:, 1].min()
    m_lat = 111_132.9
    m_lon = m_lat * math.cos(math.radians(lat0))
    poly = shapely.Polygon(
        np.column_stack([(ring[:, 0] - ring[:, 0].min()) * m_lon, (ring[:, 1] - lat0) * m_lat])
    )
    rect = np.array(poly.minimum_rotated_rectangle.exterior.coords)
    e = np.diff(rect, axis=0)
    k = int(np.argmax(np.hypot(e[:, 0], e[:, 1])))
    poly = affinity.rotate(poly, -math.atan2(e[k, 1], e[k, 0]), origin=(0, 0), use_radians=True)
    x0, y0, x1, y1 = poly.bounds
    rows = [
        poly.intersection(shapely.LineString([(x0 - 1, y), (x1 + 1, y)])).length
        for y in np.arange(y0 + swath / 2, y1, swath)
    ]
    rows = [r for r in rows if r > 0]
    return sum(rows) / robot_v[0] + (len(rows) - 1) * math.pi * radius / robot_v[1]


def plan(survey: Path, field: Path, out: Path, *extra: str, estimate: bool = False) -> dict:
    """The plan's metrics (an existing ``out`` is reused). ``estimate``: a baseline whose
    plan may fail validation (the whole-field lawnmower misses a few grid points at an
    irregular field edge); its metrics are kept, marked ``valid`` False."""
    bad = out.with_suffix(".invalid.json")
    if not out.exists() and estimate and bad.exists():
        bad.replace(out)
    if not out.exists():
        flags = ["--write-invalid"] if estimate else []
        r = mission(
            "plan", str(survey), "--field", str(field), "-o", str(out), "-q", *flags, *extra
        )
        bad = out.with_suffix(".invalid.json")
        if r.returncode != 0 and estimate and bad.exists():
            bad.replace(out)
        elif r.returncode != 0:
            raise RuntimeError(f"plan {survey}: {r.stderr[-2000:]}")
    doc = json.loads(out.read_text())
    return {**doc["metrics"], "valid": doc["validation"]["ok"]}


def loop(plan_path: Path, truth: Path, log: Path, speedup: float, seed: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    sim = subprocess.Popen(
        [PY, "-m", "mission", "sim", "--plan", str(plan_path), "--truth", str(truth),
         "--mavlink", "udpin:127.0.0.1:0", "--can", "slcan-server:127.0.0.1:0",
         "--speedup", str(speedup), "--duration", "200000", "--exit-when-done",
         "--seed", str(seed)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )  # fmt: skip
    try:
        line = sim.stdout.readline()
        if not line.startswith("READY"):
            raise RuntimeError(f"sim: {line} {sim.stderr.read()[-2000:]}")
        f = dict(x.split("=", 1) for x in line.split()[1:])
        w0 = time.monotonic()
        run = mission(
            "run", f["mavlink"], "--plan", str(plan_path), "--can", f["can"], "--log", str(log),
            "--timeout", "10", "--json", timeout=6 * 3600,
        )  # fmt: skip
        wall = time.monotonic() - w0
        out, _ = sim.communicate(timeout=60)
    finally:
        if sim.poll() is None:
            sim.terminate()
            sim.wait(30)
    stopped = json.loads([ln for ln in out.splitlines() if ln.startswith("STOPPED ")][-1][8:])
    summary = json.loads(run.stdout[run.stdout.index("{") :]) if "{" in run.stdout else {}
    a = mission("analyze", str(log), "--json", "--truth", str(truth))
    camera = json.loads(a.stdout).get("camera", {}) if a.returncode == 0 else {}
    return {"sim": stopped, "run": summary, "camera": camera, "wall_s": wall, "rc": run.returncode}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speedup", type=float, default=25.0)
    ap.add_argument("--surveys", default="pasture,thesis_500_case1")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--work", default=None, help="keep the files here")
    args = ap.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix="drone_bench_"))
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.surveys.split(","):
        if name == "pasture":
            truth, field = (
                ROOT / "examples/pasture/survey.csv",
                ROOT / "examples/pasture/field.geojson",
            )
        else:
            ds = work / "datasets"
            if not (ds / f"{name}.csv").exists():
                mission("datasets", str(ds))
            truth, field = ds / f"{name}.csv", ds / "field.geojson"
        d = work / name
        d.mkdir(exist_ok=True)
        drone_fixes(truth, d / "drone.csv", args.seed)
        rtk(truth, d / "rtk.csv")
        m_drone = plan(d / "drone.csv", field, d / "drone_plan.json")
        if (d / "result.json").exists():
            res = json.loads((d / "result.json").read_text())
        else:
            res = loop(d / "drone_plan.json", truth, d / "run.mcap", args.speedup, args.seed)
            (d / "result.json").write_text(json.dumps(res, indent=1))
        m_rtk = plan(d / "rtk.csv", field, d / "rtk_plan.json")
        mow_s = mow_estimate(field)
        n = int(m_drone["weeds"])
        ext = len(res["sim"].get("tool", {}).get("extracted_weeds", []))
        cam = res["camera"]
        ref = cam.get("refinement_error_m", {})
        fix = cam.get("fix_error_m", {})
        passes = res["run"].get("passes", [])
        by_pass = " + ".join(f"{p['extracted']} ({p['kind']})" for p in passes) or "?"
        from drone_trace import trace

        lost = trace(str(d / "run.mcap"), str(truth), str(d / "result.json"))["causes"]
        rows.append(
            f"| {name} ({n} weeds) | {ext} / {n} | **{100 * ext / n:.1f}** | {by_pass} | "
            f"{', '.join(f'{k} {v}' for k, v in sorted(lost.items())) or '-'} | "
            f"{100 * cam.get('detection_rate', float('nan')):.1f} | "
            f"{ref.get('mean', float('nan')):.3f} / {ref.get('p95', float('nan')):.3f} | "
            f"{fix.get('mean', float('nan')):.3f} | "
            f"{res['run'].get('field_time_s', float('nan')):.0f} | {m_drone['field_time_s']:.0f} | "
            f"{m_rtk['field_time_s']:.0f} | {mow_s:.0f} | "
            f"{m_drone['areas']['passes']} | {res['wall_s']:.0f} |"
        )
        print(rows[-1], flush=True)
    print()
    print(
        "| survey | extracted (tool) | removal % | extracted per pass | lost (cause) | "
        "detected % | refined error mean / p95 m | "
        "drone fix error mean m | field time s (loop) | plan field time s: drone | RTK | "
        "lawnmower, whole field | area passes | wall s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
