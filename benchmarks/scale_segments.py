"""A field-scale plan driven in segments against `mission sim` (issue 18).

    .venv/bin/python benchmarks/scale_segments.py --plan /tmp/weed-scale-bench/plan_behavioral_100000.json

A 100 000-weed plan is some hundreds of mission segments and days of simulated driving, so
this runs the *first* ``--segments`` of them (default 3): `mission sim` with a mission memory
of ``--capacity`` items (default 700, what ArduPilot Rover holds on a board without an SD
card; `mission sim --capacity`), lockstep, and `mission run --segments N`, which uploads
segment 1, drives, uploads each next segment during the tail of the one before, and holds at
the hand-over to segment N + 1. Reported: the segment count of the whole plan, uploads and
hand-overs done, weeds the simulated tool extracted (its ground truth) against the weeds
the planned path covers over the distance the rover drove, wall, CPU and peak RSS of
`mission run` (whose start loads, certifies and cuts the whole plan).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from mission.bench import machine_info, replace_section  # noqa: E402
from mission.simproc import running_sim, sim_argv  # noqa: E402

FIRST_UPLOAD = "uploaded and verified"  # mission run's line once segment 1 is on board


def run_child(cmd: list[str], timeout_s: float) -> tuple[int, float, float, float, str, str, dict]:
    """(exit status, wall s, CPU s, peak RSS MB, stdout, stderr, first upload) of ``cmd``,
    bounded. ``first upload``: wall s, CPU s and peak RSS MB of the child when it printed
    that segment 1 was on board (its stderr is read as it comes, /proc for the usage)."""
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    first: dict = {}
    err_lines: list[str] = []
    with tempfile.TemporaryFile("w+") as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            cmd, stdout=out, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT
        )

        def read_err() -> None:
            assert proc.stderr is not None
            for line in proc.stderr:  # ends when the child closes it (exits)
                if FIRST_UPLOAD in line and not first:
                    cpu, rss = proc_usage(proc.pid)
                    first.update(wall_s=time.perf_counter() - t0, cpu_s=cpu, rss_mb=rss)
                err_lines.append(line)

        reader = threading.Thread(target=read_err, daemon=True)
        reader.start()
        killer = threading.Timer(timeout_s, proc.kill)
        killer.start()
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            killer.cancel()
        wall = time.perf_counter() - t0
        reader.join(30.0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        return (
            proc.returncode,
            wall,
            usage.ru_utime + usage.ru_stime,
            usage.ru_maxrss / 1024.0,
            out.read(),
            "".join(err_lines),
            first,
        )


def proc_usage(pid: int) -> tuple[float, float]:
    """(CPU s so far, peak RSS MB) of a live child, from /proc (Linux): the simulator is
    stopped by running_sim, whose wait would not give its own usage."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return float("nan"), float("nan")
    tick = os.sysconf("SC_CLK_TCK")
    cpu = (int(stat[11]) + int(stat[12])) / tick  # utime, stime (fields 14, 15)
    hwm = [ln.split()[1] for ln in status.splitlines() if ln.startswith("VmHWM:")]
    return cpu, (int(hwm[0]) / 1024.0 if hwm else float("nan"))


def covered_by_driven(plan_file: Path, driven_m: float) -> tuple[int, int]:
    """(weeds the plan's path covers in its first ``driven_m`` metres, reachable weeds)."""
    from mission.planfile import load_plan, plan_problem
    from planner.geometry import within_reach

    doc = load_plan(plan_file)
    poses = doc.path.poses
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))])
    upto = poses[: int(np.searchsorted(s, driven_m, side="right")), :2]
    problem, unreachable = plan_problem(doc)
    skip = {u.weed_index for u in unreachable}
    idx = np.array([i for i in range(len(problem.weeds)) if i not in skip], dtype=np.intp)
    if len(upto) == 0:
        return 0, len(idx)
    hit, _ = within_reach(problem.weeds.xy[idx], problem.weeds.radius[idx], upto)
    return int(hit.sum()), len(idx)


def _fig(v: float | None, fmt: str = ".0f") -> str:
    return "–" if v is None else format(v, fmt)


def _docs_body(r: dict, args: argparse.Namespace, machine: str) -> str:
    """The latest run at this plan size, for its block in docs/benchmarks.md."""
    return (
        f"Latest run at {r['weeds']} weeds: `python benchmarks/scale_segments.py --plan PLAN "
        f"--segments {args.segments} --capacity {args.capacity} --speedup {args.speedup:g}`; "
        f"{machine}; load average (1 min) at the end {r['load']:.1f}. The plan: "
        f"{r['waypoints']} waypoints, {r['segments_total']} segments of ≤ {args.capacity} "
        f"items, {r['plan_field_time_h']:.1f} h of planned field time.\n\n"
        "| run end | exit | uploads | driven m | sim s | covered (path over the driven "
        "distance) | triggered | extracted (tool) | late triggers | `mission run` CPU s / "
        "peak RSS MB / wall s | first upload on board: wall s / CPU s | simulator READY: "
        "wall s / CPU s / RSS MB | simulator CPU s in all |\n|" + "---|" * 13 + "\n"
        f"| {r['end']} | {r['exit']} | {r['uploads']} | {r['driven_m']:.1f} | "
        f"{_fig(r['sim_time_s'])} | {r['covered']} | {r['triggered']} | {r['extracted']} | "
        f"{r['late_triggers']} | {r['run_cpu_s']:.0f} / {r['run_rss_mb']:.0f} / "
        f"{r['run_wall_s']:.0f} | {_fig(r['first_upload_wall_s'])} / "
        f"{_fig(r['first_upload_cpu_s'])} | {r['sim_ready_s']:.0f} / "
        f"{r['sim_ready_cpu_s']:.1f} / {r['sim_ready_rss_mb']:.0f} | {r['sim_cpu_s']:.0f} |\n"
    )


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--plan", required=True, help="a plan file (e.g. from scale_bench.py)")
    ap.add_argument("--segments", type=int, default=3, help="segments to drive (default 3)")
    ap.add_argument("--capacity", type=int, default=700, help="vehicle mission items (700)")
    ap.add_argument("--speedup", type=float, default=50.0, help="simulator speed-up ceiling")
    ap.add_argument("--timeout", type=float, default=5400.0, help="wall s for the run")
    ap.add_argument("--log", default="/tmp/weed-scale-bench/segments.mcap")
    ap.add_argument("--no-docs", action="store_true")
    args = ap.parse_args()
    plan = Path(args.plan)
    log = Path(args.log)
    log.parent.mkdir(parents=True, exist_ok=True)
    log.unlink(missing_ok=True)
    extra = ["--capacity", str(args.capacity), "--seed", "1", "--wait-for-companion"]
    extra += ["--duration", "1000000"]
    t0 = time.perf_counter()
    with running_sim(sim_argv(plan, args.speedup, *extra), cwd=ROOT, ready_timeout_s=1800) as sim:
        sim_ready_s = time.perf_counter() - t0
        sim_ready_cpu, sim_ready_rss = proc_usage(sim.proc.pid)
        cmd = [sys.executable, "-m", "mission", "run", sim.addresses["mavlink"]]
        cmd += ["--plan", str(plan), "--can", sim.addresses["can"], "--log", str(log)]
        cmd += ["--json", "--retries", "30", "--segments", str(args.segments)]
        code, wall, cpu, rss, out, err, first = run_child(cmd, args.timeout)
        sim_cpu, sim_rss = proc_usage(sim.proc.pid)
    truth = sim.stopped
    log.with_suffix(".run.err").write_text(err)  # beside the log, for a failed run's story
    log.with_suffix(".sim.err").write_text(sim.stderr)
    lines = [ln for ln in out.splitlines() if ln.startswith("{")]
    summary = json.loads(lines[-1]) if lines else {}
    driven = float(truth.get("odometer_m", 0.0))
    covered, reachable = covered_by_driven(plan, driven)
    extracted = int(truth.get("tool", {}).get("extracted", 0))
    doc_meta = json.loads(plan.read_text())
    result = {
        "exit": code,
        "end": summary.get("end", (err.strip().splitlines() or ["?"])[-1][:200]),
        "segments_total": summary.get("segments"),
        "uploads": summary.get("uploads"),
        "weeds": doc_meta["survey"]["weeds"],
        "waypoints": len(doc_meta["waypoints"]),
        "plan_field_time_h": doc_meta["metrics"]["field_time_s"] / 3600,
        "sim_time_s": truth.get("sim_time_s"),
        "driven_m": driven,
        "covered": covered,
        "reachable": reachable,
        "extracted": extracted,
        "triggered": summary.get("triggered"),
        "outcomes": summary.get("outcomes"),
        "late_triggers": summary.get("late_triggers"),
        "first_upload_wall_s": first.get("wall_s"),
        "first_upload_cpu_s": first.get("cpu_s"),
        "first_upload_rss_mb": first.get("rss_mb"),
        "run_wall_s": wall,
        "run_cpu_s": cpu,
        "run_rss_mb": rss,
        "sim_ready_s": sim_ready_s,
        "sim_ready_cpu_s": sim_ready_cpu,
        "sim_cpu_s": sim_cpu,
        "sim_rss_mb": sim_rss,
        "sim_ready_rss_mb": sim_ready_rss,
        "load": os.getloadavg()[0],
    }
    print(json.dumps(result, indent=1))
    body = _docs_body(result, args, machine_info())
    print(body)
    if not args.no_docs:
        # its own block inside the hand-written section (whose table keeps the other runs)
        replace_section(ROOT / "docs" / "benchmarks.md", f"scale_segments_{result['weeds']}", body)
    return 0 if code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
