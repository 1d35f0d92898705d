"""`mission sim --robots K --fleet DIR`: K simulated rovers, one per plan of a fleet
(`mission plan --robots K --out-dir DIR`), and the closest approach between them.

Each rover is an ordinary `mission sim` process on robot-k.json with system id k, its own
tool and its own ports (link/sim/fleet.py: port + 10 x (k - 1); port 0 = any free one). This
process starts them, prints one ``READY robot=k …`` line per rover, forwards SIGTERM/SIGINT,
and once all have stopped prints their ``STOPPED robot=k {json}`` lines and one
``FLEET {json}`` line: the closest approach of the rovers' true antenna tracks on the
simulated clock, computed by the same exact check as the plans' (planner/fleet/separation.py).
docs/sim.md, "A fleet".
"""

from __future__ import annotations

import argparse
import contextlib
import json
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mission.errors import InputError, MissionError

READY_WALL_S = 60.0  # a rover that has not said READY by then failed to start
# Options each rover gets its own value of, or that make no sense for several rovers.
_OWN = {"robots", "fleet", "plan", "mavlink", "mavlink_out", "can", "system_id", "track", "seed"}
_REFUSED = ("origin", "start_lat", "start_lon", "start_heading")


def fleet_plans(directory: str, k: int) -> tuple[list[Path], dict]:
    """DIR/robot-1.json … robot-K.json and fleet.json, checked to be a fleet of K."""
    from mission.jsonio import parse_json

    d = Path(directory)
    record_path = d / "fleet.json"
    try:
        text = record_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the fleet record: {exc}", file=str(record_path)) from None
    record = parse_json(text, str(record_path))
    if not isinstance(record, dict) or record.get("format") != "weed-mission-fleet":
        raise InputError("not a fleet record (format weed-mission-fleet)", file=str(record_path))
    if record.get("robots") != k:
        raise InputError(
            f"the fleet has {record.get('robots')} robots, --robots asks for {k}",
            file=str(record_path),
            column="robots",
        )
    plans = [d / f"robot-{i + 1}.json" for i in range(k)]
    for p in plans:
        if not p.is_file():
            raise InputError(
                "missing: the fleet's plans are robot-1.json … robot-K.json", file=str(p)
            )
    return plans, record


def child_options(args: argparse.Namespace, parser: argparse.ArgumentParser) -> list[str]:
    """The options every rover shares, as given (those that differ from their default)."""
    out: list[str] = []
    for action in parser._actions:
        if not action.option_strings or action.dest in _OWN or action.dest == "help":
            continue
        value = getattr(args, action.dest, None)
        if value == action.default or value is None:
            continue
        opt = action.option_strings[-1]
        if isinstance(action, argparse._StoreTrueAction):
            out.append(opt)
        elif isinstance(action, argparse._AppendAction):
            for v in value:
                out += [opt, str(v)]
        else:
            out += [opt, str(value)]
    return out


def _readline(p: subprocess.Popen, timeout: float) -> str:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if p.poll() is not None:
            return p.stdout.readline()
        r, _, _ = select.select([p.stdout], [], [], min(0.5, max(end - time.monotonic(), 0)))
        if r:
            return p.stdout.readline()
    return ""


def run_fleet_sim(args: argparse.Namespace) -> int:
    from link.sim.fleet import robot_device
    from mission.planfile import load_plan
    from planner.fleet.separation import DEFAULT_SEPARATION_M, Track, check_tracks
    from planner.fleet.separation import footprint_radius as disk

    k = args.robots
    if k < 1:
        raise InputError(f"--robots must be at least 1, got {k}")
    if not args.fleet:
        raise InputError("--robots needs --fleet DIR (the output of mission plan --robots K)")
    if args.plan:
        raise InputError("--plan is for one rover; a fleet's plans come from --fleet DIR")
    for name in _REFUSED:
        if getattr(args, name, None) is not None:
            raise InputError(
                f"--{name.replace('_', '-')} is for one rover (each plan has its start)"
            )
    plans, record = fleet_plans(args.fleet, k)
    docs = [load_plan(str(p)) for p in plans]
    separation = float((record.get("separation") or {}).get("separation_m", DEFAULT_SEPARATION_M))
    radius = max(disk(d.robot.robot) for d in docs)
    shared = child_options(args, args.sim_parser)
    mavlink = args.mavlink or ["udpin:127.0.0.1:14550"]
    try:
        devices = [
            (
                [robot_device(m, i + 1) for m in mavlink],
                [robot_device(m, i + 1) for m in args.mavlink_out],
                robot_device(args.can, i + 1) if args.can else None,
            )
            for i in range(k)
        ]
    except ValueError as exc:
        raise InputError(str(exc)) from None

    with tempfile.TemporaryDirectory(prefix="mission-fleet-sim-") as tmp:
        tracks = [Path(tmp) / f"track-{i + 1}.json" for i in range(k)]
        procs: list[subprocess.Popen] = []
        stop = {"asked": False}

        def _stop(_signum, _frame) -> None:
            stop["asked"] = True
            for p in procs:
                if p.poll() is None:
                    with contextlib.suppress(ProcessLookupError):
                        p.send_signal(signal.SIGTERM)

        old = {s: signal.signal(s, _stop) for s in (signal.SIGTERM, signal.SIGINT)}
        try:
            for i, (mav, out, can) in enumerate(devices):
                argv = [sys.executable, "-m", "mission", "sim", "--plan", str(plans[i])]
                for m in mav:
                    argv += ["--mavlink", m]
                for m in out:
                    argv += ["--mavlink-out", m]
                if can:
                    argv += ["--can", can]
                argv += ["--system-id", str(i + 1), "--seed", str(args.seed + i)]
                argv += ["--track", str(tracks[i]), *shared]
                procs.append(
                    subprocess.Popen(
                        argv, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True
                    )
                )
            ready = []
            for i, p in enumerate(procs):
                line = _readline(p, READY_WALL_S)
                if not line.startswith("READY"):
                    raise MissionError(f"rover {i + 1} did not start (exit {p.poll()}): {line!r}")
                ready.append(f"READY robot={i + 1} sysid={i + 1} {line[len('READY ') :].strip()}")
            print("\n".join(ready), flush=True)  # one write: every rover is listening
            while any(p.poll() is None for p in procs):
                time.sleep(0.2)
        finally:
            for p in procs:
                if p.poll() is None:
                    with contextlib.suppress(ProcessLookupError):
                        p.send_signal(signal.SIGTERM)
            outs = []
            for p in procs:
                try:
                    out, _ = p.communicate(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    out, _ = p.communicate(timeout=5)
                outs.append(out or "")
            for s, h in old.items():
                signal.signal(s, h)
        summaries = []
        for i, out in enumerate(outs):
            line = [ln for ln in out.splitlines() if ln.startswith("STOPPED ")]
            if line:
                print(f"STOPPED robot={i + 1} {line[-1][len('STOPPED ') :]}", flush=True)
                summaries.append(json.loads(line[-1][len("STOPPED ") :]))
        loaded = []
        for t in tracks:
            if t.is_file():
                d = json.loads(t.read_text(encoding="utf-8"))
                if d["t"]:
                    loaded.append(Track(d["t"], d["xy"]))
        fleet = {"robots": k, "exit_codes": [p.returncode for p in procs]}
        if len(loaded) == k:
            report = check_tracks(loaded, separation, radius)
            fleet["closest_approach"] = report.as_dict()
            print(f"fleet: {report.summary()}", file=sys.stderr)
        print("FLEET " + json.dumps(fleet), flush=True)
    failed = [i + 1 for i, p in enumerate(procs) if p.returncode not in (0, -signal.SIGTERM)]
    if failed:
        raise MissionError(f"rovers {failed} ended with an error")
    return 0
