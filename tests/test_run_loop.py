"""`mission run` against the simulated rover and tool: the whole loop, end to end.

Each test starts `mission sim` (and `mission run`) as subprocesses on loopback, with a small
plan and a high speed-up, and stops every process it started. Ground truth (which weeds the
simulated tool really extracted) comes from the simulator's STOPPED line, never from the run.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mission.cli import main as mission
from mission.geo import EnuFrame, Origin
from mission.planfile import load_plan
from replay.logformat import read_run_log

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
# A run's wall-time bound: a safety net, not a target. In lockstep the simulator waits for
# `mission run`, so on a loaded machine a run takes longer instead of going wrong.
RUN_WALL_S = 400


def _make_plan(tmp: Path, n: int = 6, *, spacing: float = 2.5, name: str = "plan.json") -> Path:
    """Weeds in a gentle zig-zag along one row: a short plan that still turns a little."""
    frame = EnuFrame(Origin(45.8, 15.96, 0.0))
    x = 2.0 + spacing * np.arange(n)
    y = 0.15 * np.sin(np.arange(n))
    lat, lon, _ = frame.to_geodetic(x, y)
    survey = tmp / "survey.csv"
    survey.write_text(
        "id,lat,lon,sigma\n" + "".join(f"W{i},{lat[i]:.9f},{lon[i]:.9f},0.02\n" for i in range(n))
    )
    plan = tmp / name
    assert mission(["plan", str(survey), "--planner", "graph", "-o", str(plan)]) == 0
    return plan


class Proc:
    """A subprocess that is always stopped: SIGINT, then SIGKILL after a grace period."""

    def __init__(self, argv: list[str], **kw) -> None:
        self.p = subprocess.Popen(
            argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw
        )
        self.out = ""
        self.err = ""

    def readline(self, timeout: float) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            r, _, _ = select.select([self.p.stdout], [], [], max(end - time.monotonic(), 0))
            if r:
                return self.p.stdout.readline()
        return ""

    def stop(self, sig: int = signal.SIGINT, grace: float = 15.0) -> int:
        if self.p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.p.send_signal(sig)
        try:
            out, err = self.p.communicate(timeout=grace)
        except subprocess.TimeoutExpired:
            self.p.kill()
            out, err = self.p.communicate(timeout=5)
        self.out += out or ""
        self.err += err or ""
        return self.p.returncode

    def wait(self, timeout: float) -> int:
        try:
            out, err = self.p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            return self.stop(grace=10)
        self.out += out or ""
        self.err += err or ""
        return self.p.returncode


@contextlib.contextmanager
def simulator(plan: Path, *extra: str, speedup: float = 20.0):
    """`mission sim` on free loopback ports; yields (proc, mavlink address, can address)."""
    sim = Proc(
        [
            PY,
            "-m",
            "mission",
            "sim",
            "--plan",
            str(plan),
            "--mavlink",
            "udpin:127.0.0.1:0",
            "--can",
            "slcan-server:127.0.0.1:0",
            "--speedup",
            str(speedup),
            "--duration",
            "3000",
            *extra,
        ]
    )
    try:
        line = sim.readline(120.0)  # a safety net: start-up on a loaded machine
        assert line.startswith("READY"), (line, sim.stop())
        fields = dict(f.split("=", 1) for f in line.split()[1:])
        yield sim, fields["mavlink"], fields["can"]
    finally:
        sim.stop(signal.SIGTERM)


def truth(sim: Proc) -> dict:
    """The simulator's STOPPED summary (call after it stopped)."""
    line = [ln for ln in sim.out.splitlines() if ln.startswith("STOPPED ")]
    assert line, sim.out + sim.err
    return json.loads(line[-1].removeprefix("STOPPED "))


def run_argv(mav: str, can: str, plan: Path, log: Path, *extra: str) -> list[str]:
    return [
        PY,
        "-m",
        "mission",
        "run",
        mav,
        "--plan",
        str(plan),
        "--can",
        can,
        "--log",
        str(log),
        "--timeout",
        "10",
        *extra,
    ]


def drive_to_end(
    plan: Path,
    log: Path,
    *sim_extra: str,
    run_extra: tuple[str, ...] = (),
    speedup: float = 20.0,
    wall_s: float = RUN_WALL_S,
) -> tuple[int, Proc, Proc]:
    """`mission run` over the whole plan against `mission sim --exit-when-done`: the run's
    exit code, the run and the simulator (both stopped; the simulator's truth readable)."""
    with simulator(plan, "--exit-when-done", *sim_extra, speedup=speedup) as (sim, mav, can):
        run = Proc(run_argv(mav, can, plan, log, *run_extra))
        code = run.wait(wall_s)
        sim.wait(30)
    return code, run, sim


def _wait_event(log: Path, text: str, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if log.exists() and log.stat().st_size > 0:
            with contextlib.suppress(Exception):
                if any(text in e.text for e in read_run_log(log).events):
                    return True
        time.sleep(0.2)
    return False


def test_full_loop_extracts_the_weeds_and_logs_everything(tmp_path):
    plan = _make_plan(tmp_path)
    log = tmp_path / "run.mcap"
    code, run, sim = drive_to_end(plan, log)
    assert code == 0, run.err
    assert "mission complete" in run.out
    t = truth(sim)
    assert t["reason"] == "mission complete"
    assert t["tool"]["extracted"] >= 5  # 6 planned; RTK noise may cost one
    rl = read_run_log(log)
    assert not rl.warnings  # closed cleanly: summary and footer written
    assert rl.plan is not None and len(rl.plan["weeds"]) == 6
    assert len(rl.fixes) > 10 and len(rl.telemetry) > 10 and len(rl.estimates) > 10
    first = rl.triggers["attempt"] == 1
    # one trigger per weed, each acted on; one actuation may serve several weeds
    assert int(first.sum()) == len(t["tool"]["actuations"])
    assert 1 <= t["tool"]["extractions"] <= int(first.sum())
    assert len(set(rl.triggers["weed_index"][first].tolist())) == int(first.sum())
    extracted = rl.tool_status["result"] == "extracted"
    assert int(extracted.sum()) == t["tool"]["extracted"]  # the run heard what the tool did
    assert len(rl.can_frames) > len(rl.triggers)
    assert np.all(np.diff(rl.telemetry.t) >= 0)
    texts = [e.text for e in rl.events]
    assert any("mission started" in x for x in texts) and any("run ended" in x for x in texts)

    # The loop's own log, analysed end to end: what analysis reports is what the tool did.
    analyze = subprocess.run(
        [PY, "-m", "mission", "analyze", str(log), "--json", "--report", str(tmp_path / "report")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert analyze.returncode == 0, analyze.stderr
    result = json.loads(analyze.stdout)
    result = result[0] if isinstance(result, list) else result
    assert result["weeds_planned"] == 6
    assert result["weeds_extracted"] == t["tool"]["extracted"]
    assert result["removal_rate"] == pytest.approx(t["tool"]["extracted"] / 6)
    assert result["cross_track_rmse_m"] < 0.1  # RTK noise and pure-pursuit tracking
    assert (tmp_path / "report" / "report.md").exists()


def test_mavlink_loss_and_segments(tmp_path):
    """10 % loss each way, and a vehicle that holds only 16 items: still driven to the end."""
    from link.lossy import LinkProfile, LossyProxy

    plan = _make_plan(tmp_path, n=8)
    log = tmp_path / "run.mcap"
    # (no --exit-when-done: the simulator would take the end of a segment for the end)
    with simulator(plan, "--capacity", "16", speedup=10) as (sim, mav, can):
        port = int(mav.rsplit(":", 1)[1])
        lossy = LinkProfile(loss=0.10)
        # the proxy outlives the run's own wall bound: on a loaded machine the run is slower
        with LossyProxy(
            ("127.0.0.1", port), up=lossy, down=lossy, seed=3, lifetime_s=RUN_WALL_S + 30
        ) as proxy:
            run = Proc(run_argv(proxy.address, can, plan, log, "--retries", "30"))
            code = run.wait(RUN_WALL_S)
    assert code == 0, run.err
    assert "mission complete" in run.out
    t = truth(sim)
    assert proxy.stats.up.lost > 0 and proxy.stats.down.lost > 0
    rl = read_run_log(log)
    seg_events = [e.text for e in rl.events if "active (waypoints" in e.text]
    assert len(seg_events) >= 2  # at least two segment handovers while driving
    # The handovers keep the rover on its legs, so it reaches every weed: all are triggered
    # and extracted despite the loss (RTK noise may cost one), and the run heard exactly
    # what the tool did.
    first = rl.triggers["attempt"] == 1
    triggered = set(rl.triggers["weed_index"][first].tolist())
    reachable = len(load_plan(plan).weeds) - len(load_plan(plan).unreachable)
    assert len(triggered) >= reachable - 1
    assert t["tool"]["extracted"] >= reachable - 1
    print(f"loss test: extracted {t['tool']['extracted']} of {reachable}")
    acked = set(rl.tool_status["weed_index"][rl.tool_status["result"] == "extracted"].tolist())
    assert len(acked) == t["tool"]["extracted"] and acked <= triggered


def test_segments_option_drives_the_first_segments_and_holds(tmp_path):
    """`mission run --segments 1` on a plan of several segments (a vehicle of 16 items): it
    uploads the second segment during the first, takes it up, then holds and ends, exit 0."""
    from mission.run.segments import plan_segments

    plan = _make_plan(tmp_path, n=8)
    assert len(plan_segments(load_plan(plan), 16, ardupilot=True)) >= 3
    log = tmp_path / "run.mcap"
    with simulator(plan, "--capacity", "16", speedup=10) as (sim, mav, can):
        run = Proc(run_argv(mav, can, plan, log, "--segments", "1", "--json"))
        code = run.wait(RUN_WALL_S)
    assert code == 0, run.err
    summary = json.loads([ln for ln in run.out.splitlines() if ln.startswith("{")][-1])
    assert summary["end"].startswith("stopped after 1 of ") and summary["ok"]
    assert summary["uploads"] == 2 and summary["segments"] >= 3
    rl = read_run_log(log)
    assert [e.text for e in rl.events if "active (waypoints" in e.text]  # one hand-over
    assert any("vehicle set to HOLD" in e.text for e in rl.events)
    t = truth(sim)
    assert 0 < t["reached"] < len(load_plan(plan).waypoints)  # partway: the run was cut


def test_gnss_dropout_pauses_triggering_and_resumes(tmp_path):
    plan = _make_plan(tmp_path, n=8)
    log = tmp_path / "run.mcap"
    code, run, sim = drive_to_end(plan, log, "--gnss-dropout", "0.15/1.5", "--seed", "2")
    assert code == 0, run.err
    rl = read_run_log(log)
    paused = [e.t for e in rl.events if e.text.startswith("triggering paused")]
    resumed = [e.t for e in rl.events if e.text.startswith("triggering resumed")]
    assert paused and resumed
    assert truth(sim)["tool"]["extracted"] >= 1  # triggering came back after the dropouts
    # no trigger left while a pause was on
    sent = rl.triggers.t[rl.triggers["attempt"] == 1]
    for a in paused:
        b = min([r for r in resumed if r >= a], default=np.inf)
        assert not np.any((sent > a) & (sent < b)), (a, b)


def test_tool_that_ignores_triggers_gets_resends(tmp_path):
    plan = _make_plan(tmp_path, n=8)
    log = tmp_path / "run.mcap"
    code, run, sim = drive_to_end(
        plan, log, "--tool-ignore-fraction", "0.3", "--seed", "5", speedup=10
    )
    assert code == 0, run.err
    rl = read_run_log(log)
    assert np.any(rl.triggers["attempt"] > 1)
    t = truth(sim)
    assert t["tool"]["dropped"] > 0
    assert t["tool"]["extracted"] >= 6  # the re-sends recover most ignored triggers


def test_tool_fault_stops_the_vehicle(tmp_path):
    plan = _make_plan(tmp_path, n=6)
    log = tmp_path / "run.mcap"
    with simulator(plan, "--tool-fault-after", "2") as (sim, mav, can):
        run = Proc(run_argv(mav, can, plan, log))
        code = run.wait(RUN_WALL_S)
    assert code == 1
    assert "FAULT" in run.err
    rl = read_run_log(log)
    assert any("vehicle set to HOLD" in e.text for e in rl.events)
    assert "fault" in set(rl.tool_status["result"].tolist())


def test_kill_9_leaves_a_readable_log(tmp_path):
    plan = _make_plan(tmp_path, n=8)
    log = tmp_path / "run.mcap"
    with simulator(plan, speedup=4) as (sim, mav, can):
        run = Proc(run_argv(mav, can, plan, log))
        try:
            assert _wait_event(log, "mission started", 60), run.stop()
            time.sleep(1.5)  # a few flush intervals of driving
            os.kill(run.p.pid, signal.SIGKILL)
        finally:
            run.stop()
    rl = read_run_log(log)
    assert rl.warnings  # no footer: read up to the last intact chunk
    assert rl.plan is not None and len(rl.telemetry) > 0 and len(rl.fixes) > 0
    assert any("mission started" in e.text for e in rl.events)


def test_second_run_against_a_busy_vehicle_fails_and_ctrl_c_holds(tmp_path):
    # Weeds 15 m apart at 1 x: the first run's mission lasts over 120 s of vehicle time, so
    # at least that long in wall time (lockstep only ever slows the simulator), longer than
    # the second run may take to be refused (60 s): however busy the machine, the first run
    # is still driving when the test presses Ctrl-C.
    plan = _make_plan(tmp_path, n=8, spacing=15.0)
    log1, log2 = tmp_path / "run1.mcap", tmp_path / "run2.mcap"
    with simulator(plan, speedup=1) as (sim, mav, can):
        first = Proc(run_argv(mav, can, plan, log1))
        try:
            assert _wait_event(log1, "mission started", 60), first.stop()
            second = Proc(run_argv(mav, can, plan, log2))
            code2 = second.wait(60)
            ended = first.p.poll()
        finally:
            code1 = first.stop(signal.SIGINT)
    assert ended is None, ("the first run ended before Ctrl-C", first.err[-3000:])
    assert code2 == 1
    assert "armed" in second.err and "another" in second.err
    assert not log2.exists()  # refused before anything was logged
    assert code1 == 130, (first.out[-2000:], first.err[-3000:])  # interrupted
    rl = read_run_log(log1)
    assert not rl.warnings  # Ctrl-C closed the log cleanly
    assert any("vehicle set to HOLD" in e.text for e in rl.events)
